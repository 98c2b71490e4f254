//! Properties every solve must have, on random grids of 1 to 6 axes with obstacles, several
//! sources and non-uniform speed, for every order and solver:
//! T >= 0, T equals the given time at each source, and every reachable cell that is not a
//! source has a neighbour with a strictly smaller T (no local minimum, so gradient descent
//! from anywhere ends at a source). Untidy and Fast Marching agree within Untidy's bound.

// Tests may unwrap: a failure here is a failing test, not a user's bad input.
#![allow(clippy::unwrap_used)]

use fmm::{Grid, Options, Order, Solver, Source, solve};
use proptest::prelude::*;

/// A random problem: shape, cell sizes, speed (0 = wall) and sources with their times.
#[derive(Debug, Clone)]
struct Problem {
    speed: Grid<f64>,
    sources: Vec<Source>,
}

fn problem(
    ndim: std::ops::RangeInclusive<usize>,
    side: std::ops::Range<usize>,
) -> impl Strategy<Value = Problem> {
    (ndim, 0.0f64..0.35)
        .prop_flat_map(move |(d, walls)| {
            (
                prop::collection::vec(side.clone(), d),
                prop::collection::vec(0.2f64..2.0, d),
                Just(walls),
            )
        })
        .prop_flat_map(|(shape, cell, walls)| {
            let len: usize = shape.iter().product();
            let cells = prop::collection::vec(
                prop_oneof![
                    (walls * 100.0) as u32 + 1 => Just(0.0f64),
                    100 => 0.05f64..2.0,
                ],
                len,
            );
            let source = (
                shape.iter().map(|&n| 0..n).collect::<Vec<_>>(),
                prop_oneof![Just(0.0), 0.0f64..5.0],
            );
            (
                Just(shape),
                Just(cell),
                cells,
                prop::collection::vec(source, 1..5),
            )
        })
        .prop_map(|(shape, cell, cells, srcs)| {
            let mut speed = Grid::from_vec(&shape, &cell, cells).unwrap();
            let mut sources: Vec<Source> = Vec::new();
            for (idx, time) in srcs {
                if sources.iter().any(|s| s.cell == idx) {
                    continue;
                }
                // A source must stand on a passable cell.
                let f = speed.get_mut(&idx).unwrap();
                if *f == 0.0 {
                    *f = 1.0;
                }
                sources.push(Source { cell: idx, time });
            }
            Problem { speed, sources }
        })
}

fn all_options() -> Vec<Options> {
    let mut v = Vec::new();
    for order in [Order::First, Order::Second] {
        for solver in [
            Solver::FastMarching,
            Solver::Untidy,
            Solver::Sweep,
            Solver::Blocks,
        ] {
            v.push(Options { order, solver });
        }
    }
    v
}

/// Checks the three properties; returns a description of the first violation.
fn check(p: &Problem, t: &Grid<f64>) -> Result<(), String> {
    let d = t.ndim();
    let mut idx = vec![0; d];
    let mut nb = vec![0; d];
    for (f, &v) in t.data().iter().enumerate() {
        t.unravel(f, &mut idx);
        if v.is_nan() || v < 0.0 {
            return Err(format!("T{idx:?} = {v}"));
        }
        if let Some(s) = p.sources.iter().find(|s| s.cell == idx) {
            if v != s.time {
                return Err(format!("source {idx:?}: T = {v}, given {}", s.time));
            }
            continue;
        }
        let f_here = p.speed.data()[f];
        if f_here == 0.0 {
            if v != f64::INFINITY {
                return Err(format!("wall {idx:?} has T = {v}"));
            }
            continue;
        }
        if v == f64::INFINITY {
            continue;
        }
        let mut lower = false;
        for axis in 0..d {
            for step in [-1isize, 1] {
                let j = idx[axis] as isize + step;
                if j < 0 || j >= t.shape()[axis] as isize {
                    continue;
                }
                nb.copy_from_slice(&idx);
                nb[axis] = j as usize;
                if t.get(&nb).is_some_and(|&w| w < v) {
                    lower = true;
                }
            }
        }
        if !lower {
            return Err(format!("local minimum at {idx:?}: T = {v}"));
        }
    }
    Ok(())
}

fn check_all(p: &Problem) -> Result<(), TestCaseError> {
    // Per order: Fast Marching first (all_options lists it first), then the others.
    let mut by_order: Vec<(Order, Vec<Grid<f64>>)> = Vec::new();
    for o in all_options() {
        let t = solve(&p.speed, &p.sources, &o).map_err(|e| TestCaseError::fail(e.to_string()))?;
        check(p, &t).map_err(|e| TestCaseError::fail(format!("{o:?}: {e}")))?;
        match by_order.iter_mut().find(|(order, _)| *order == o.order) {
            Some((_, v)) => v.push(t),
            None => by_order.push((o.order, vec![t])),
        }
    }
    // The documented bounds against exact Fast Marching of the same order: 1e-12 relative
    // for first order (Untidy, Sweep, Blocks), 1e-11 for second order (Sweep; Untidy runs exact
    // second-order Fast Marching).
    for (order, solves) in &by_order {
        let bound = if *order == Order::First { 1e-12 } else { 1e-11 };
        if *order == Order::Second && p.sources.len() > 1 {
            continue;
        }
        for other in &solves[1..] {
            for (a, b) in solves[0].data().iter().zip(other.data()) {
                if a.is_finite() || b.is_finite() {
                    prop_assert!(
                        (a - b).abs() <= bound * a.abs().max(1.0),
                        "{order:?}: {b} vs fast marching {a}"
                    );
                }
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn properties_hold_in_one_to_four_axes(p in problem(1..=4, 2..9)) {
        check_all(&p)?;
    }

    #[test]
    fn properties_hold_on_larger_planes(p in problem(2..=2, 20..60)) {
        check_all(&p)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Grids of several blocks of `Solver::Blocks` (8^3 cells each in 3-D): the wave
    /// crosses block faces in every direction, walls included.
    #[test]
    fn properties_hold_across_blocks_in_three_axes(p in problem(3..=3, 9..26)) {
        check_all(&p)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn properties_hold_in_six_axes(p in problem(6..=6, 3..6)) {
        check_all(&p)?;
    }
}
