//! Unit tests of the public API on small grids: exact values, errors, and the accuracy of
//! each order against the Euclidean distance.

use super::*;

fn ones(shape: &[usize]) -> Grid<f64> {
    Grid::new(shape, &[1.0], 1.0).unwrap()
}

fn opts(order: Order, solver: Solver) -> Options {
    Options { order, solver }
}

/// Max and mean |T - r| over cells at least `skip` cells from the centre source (cell 1,
/// speed 1), for a cubic grid of side `n` in `D` axes.
fn point_source_error(d: usize, n: usize, o: Options, skip: f64) -> (f64, f64) {
    let shape = vec![n; d];
    let c = vec![n / 2; d];
    let t = solve(&ones(&shape), &[Source::at(&c)], &o).unwrap();
    assert_eq!(t.get(&c), Some(&0.0));
    let (mut max, mut sum, mut count) = (0.0f64, 0.0, 0usize);
    let mut idx = vec![0; d];
    for (f, &v) in t.data().iter().enumerate() {
        t.unravel(f, &mut idx);
        let r = idx
            .iter()
            .zip(&c)
            .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        if r >= skip {
            let e = (v - r).abs();
            max = max.max(e);
            sum += e;
            count += 1;
        }
    }
    (max, sum / count as f64)
}

#[test]
fn one_dimension_is_exact() {
    let t = solve(
        &Grid::new(&[7], &[0.5], 2.0).unwrap(),
        &[Source::at(&[2])],
        &Options::default(),
    )
    .unwrap();
    assert_eq!(t.data(), &[0.5, 0.25, 0.0, 0.25, 0.5, 0.75, 1.0]);
}

#[test]
fn axis_cells_are_exact_and_diagonal_is_first_order() {
    let t = solve(&ones(&[5, 5]), &[Source::at(&[2, 2])], &Options::default()).unwrap();
    assert_eq!(t.get(&[2, 2]), Some(&0.0));
    assert_eq!(t.get(&[2, 4]), Some(&2.0));
    assert_eq!(t.get(&[0, 2]), Some(&2.0));
    // The first diagonal neighbour: both axis neighbours at 1, so 1 + sqrt(2)/2.
    let diag = *t.get(&[1, 1]).unwrap();
    assert!((diag - (1.0 + 0.5f64.sqrt())).abs() < 1e-14, "{diag}");
}

#[test]
fn anisotropic_cells_and_speed_scale_time() {
    let speed = Grid::new(&[3, 9], &[2.0, 0.5], 4.0).unwrap();
    let t = solve(&speed, &[Source::at(&[1, 4])], &Options::default()).unwrap();
    assert_eq!(t.get(&[0, 4]), Some(&0.5)); // 2 m at 4 m/s
    assert_eq!(t.get(&[1, 0]), Some(&0.5)); // 4 x 0.5 m at 4 m/s
}

#[test]
fn obstacles_block_and_walled_off_cells_stay_infinite() {
    // A wall across column 3 of a 5x7 grid, no gap: the right side is unreachable.
    let mut speed = ones(&[5, 7]);
    for r in 0..5 {
        *speed.get_mut(&[r, 3]).unwrap() = 0.0;
    }
    let t = solve(&speed, &[Source::at(&[2, 0])], &Options::default()).unwrap();
    assert_eq!(t.get(&[2, 3]), Some(&f64::INFINITY));
    assert_eq!(t.get(&[0, 6]), Some(&f64::INFINITY));
    assert_eq!(t.get(&[2, 2]), Some(&2.0));
    // Open a gap at the top: the wave goes around.
    *speed.get_mut(&[0, 3]).unwrap() = 1.0;
    let t = solve(&speed, &[Source::at(&[2, 0])], &Options::default()).unwrap();
    let far = *t.get(&[4, 6]).unwrap();
    assert!(far.is_finite() && far > 2.0 + 4.0, "{far}");
}

#[test]
fn several_sources_take_the_earliest_and_keep_their_times() {
    let sources = [
        Source {
            cell: vec![0],
            time: 0.0,
        },
        Source {
            cell: vec![9],
            time: 3.0,
        },
        Source {
            cell: vec![9],
            time: 2.0,
        },
        Source {
            cell: vec![1],
            time: 5.0,
        },
    ];
    let t = solve(&ones(&[10]), &sources, &Options::default()).unwrap();
    assert_eq!(
        t.data(),
        // Cell 1 keeps its late start, so in 1-D it holds the wave from cell 0 back.
        &[0.0, 5.0, 6.0, 7.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0]
    );
}

#[test]
fn bad_inputs_are_named() {
    let speed = ones(&[4, 4]);
    let o = Options::default();
    assert_eq!(solve(&speed, &[], &o), Err(SolveError::NoSource));
    assert_eq!(
        solve(&speed, &[Source::at(&[1])], &o),
        Err(SolveError::SourceAxes {
            cell: vec![1],
            got: 1,
            ndim: 2
        })
    );
    assert_eq!(
        solve(&speed, &[Source::at(&[1, 4])], &o),
        Err(SolveError::SourceOutside {
            cell: vec![1, 4],
            shape: vec![4, 4]
        })
    );
    let mut blocked = speed.clone();
    *blocked.get_mut(&[1, 1]).unwrap() = 0.0;
    assert_eq!(
        solve(&blocked, &[Source::at(&[1, 1])], &o),
        Err(SolveError::SourceBlocked { cell: vec![1, 1] })
    );
    let mut neg = speed.clone();
    *neg.get_mut(&[3, 2]).unwrap() = -0.5;
    assert_eq!(
        solve(&neg, &[Source::at(&[0, 0])], &o),
        Err(SolveError::NegativeSpeed {
            cell: vec![3, 2],
            value: -0.5
        })
    );
    let mut nan = speed.clone();
    *nan.get_mut(&[2, 0]).unwrap() = f64::NAN;
    assert_eq!(
        solve(&nan, &[Source::at(&[0, 0])], &o),
        Err(SolveError::NanSpeed { cell: vec![2, 0] })
    );
    let mut inf = speed.clone();
    *inf.get_mut(&[0, 1]).unwrap() = f64::INFINITY;
    assert_eq!(
        solve(&inf, &[Source::at(&[0, 0])], &o),
        Err(SolveError::InfiniteSpeed { cell: vec![0, 1] })
    );
    let nan_time = Source {
        cell: vec![0, 0],
        time: f64::NAN,
    };
    assert!(matches!(
        solve(&speed, &[nan_time], &o),
        Err(SolveError::SourceTime { .. })
    ));
}

#[test]
fn first_order_point_source_error_2d() {
    // The first-order error grows like log(r): 2.34 / 1.39 cells at 2000x2000 (the issue's
    // reference, which this solver reproduces to the digit), 1.86 / 1.08 at 501.
    let (max, mean) = point_source_error(2, 501, Options::default(), 0.0);
    assert!((max - 1.858).abs() < 0.01, "max {max}");
    assert!((mean - 1.082).abs() < 0.01, "mean {mean}");
}

#[test]
fn second_order_point_source_beats_the_reference_2d() {
    // Reference (scikit-fmm, 2000x2000): max 0.32, mean 0.17 from 3 cells out. Ours is
    // nearly independent of the grid size (0.191 / 0.104 at 2000x2000).
    let (max, mean) = point_source_error(2, 501, opts(Order::Second, Solver::FastMarching), 3.0);
    assert!(max <= 0.32 && max > 0.1, "max {max}");
    assert!(mean <= 0.17 && mean > 0.05, "mean {mean}");
}

#[test]
fn point_source_error_3d() {
    let (max1, mean1) = point_source_error(3, 61, Options::default(), 0.0);
    assert!(max1 > 1.0 && max1 < 2.5, "first max {max1}");
    assert!(mean1 > 0.5 && mean1 < 1.8, "first mean {mean1}");
    let (max2, mean2) = point_source_error(3, 61, opts(Order::Second, Solver::FastMarching), 3.0);
    assert!(max2 <= 0.32, "second max {max2}");
    assert!(mean2 <= 0.17, "second mean {mean2}");
}

/// Max error on [0, 1]^D with `n` cells per axis for the distance to a point outside the
/// grid, `x0 = (-0.5, 0.3, ...)`, given exactly on the cells of the first face: a smooth
/// solution, so the measured error shows the order of the scheme.
fn exterior_source_error(d: usize, n: usize, order: Order) -> f64 {
    let h = 1.0 / (n - 1) as f64;
    let x0: Vec<f64> = (0..d).map(|k| if k == 0 { -0.5 } else { 0.3 }).collect();
    let speed = Grid::new(&vec![n; d], &[h], 1.0).unwrap();
    let exact = |idx: &[usize]| -> f64 {
        idx.iter()
            .zip(&x0)
            .map(|(&i, &x)| (i as f64 * h - x).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut sources = Vec::new();
    let mut idx = vec![0; d];
    for f in 0..speed.len() {
        speed.unravel(f, &mut idx);
        if idx[0] == 0 {
            sources.push(Source {
                cell: idx.clone(),
                time: exact(&idx),
            });
        }
    }
    let t = solve(&speed, &sources, &opts(order, Solver::FastMarching)).unwrap();
    let mut max = 0.0f64;
    for f in 0..t.len() {
        t.unravel(f, &mut idx);
        max = max.max((t.data()[f] - exact(&idx)).abs());
    }
    max
}

#[test]
fn convergence_order_is_one_and_two() {
    for (d, sizes) in [(2, [41, 81, 161]), (3, [17, 33, 65])] {
        for (order, want) in [(Order::First, 1.0), (Order::Second, 2.0)] {
            let e: Vec<f64> = sizes
                .iter()
                .map(|&n| exterior_source_error(d, n, order))
                .collect();
            let rate = (e[1] / e[2]).log2();
            println!("{d}-D {order:?}: max errors {e:?}, rate {rate:.3}");
            assert!(
                (rate - want).abs() < 0.25,
                "{d}-D {order:?}: errors {e:?}, rate {rate}"
            );
        }
    }
}

#[test]
fn distance_fast_marching_from_mask() {
    let mut mask = Grid::new(&[5, 5], &[0.1], false).unwrap();
    *mask.get_mut(&[0, 0]).unwrap() = true;
    *mask.get_mut(&[4, 4]).unwrap() = true;
    let d = distance(&mask, DistanceMethod::FastMarching).unwrap();
    assert_eq!(d.get(&[0, 0]), Some(&0.0));
    assert_eq!(d.get(&[4, 4]), Some(&0.0));
    assert!((d.get(&[0, 3]).unwrap() - 0.3).abs() < 1e-12);
    assert!((d.get(&[4, 2]).unwrap() - 0.2).abs() < 1e-12);
    let empty = Grid::new(&[3, 3], &[1.0], false).unwrap();
    let d = distance(&empty, DistanceMethod::FastMarching).unwrap();
    assert!(d.data().iter().all(|v| *v == f64::INFINITY));
}

#[test]
fn exact_edt_is_euclidean_and_fast_marching_is_close() {
    let mut mask = Grid::new(&[30, 40], &[0.5, 0.25], false).unwrap();
    let feats = [[3, 5], [20, 33], [29, 0], [10, 20]];
    for f in &feats {
        *mask.get_mut(f).unwrap() = true;
    }
    let edt = distance(&mask, DistanceMethod::ExactEdt).unwrap();
    let fm = distance(&mask, DistanceMethod::FastMarching).unwrap();
    let mut idx = [0; 2];
    for k in 0..mask.len() {
        mask.unravel(k, &mut idx);
        let want = feats
            .iter()
            .map(|f| {
                let a = (idx[0] as f64 - f[0] as f64) * 0.5;
                let b = (idx[1] as f64 - f[1] as f64) * 0.25;
                (a * a + b * b).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!((edt.data()[k] - want).abs() < 1e-12, "{idx:?}");
        // First-order marching overestimates off-axis, by at most a few cells here.
        let e = fm.data()[k] - want;
        // (It may undershoot a little where the waves of two sources meet.)
        assert!((-0.15..1.0).contains(&e), "{idx:?} {e}");
    }
}

/// Deterministic pseudo-random numbers in [0, 1) for test maps (xorshift).
pub(crate) fn noise(seed: &mut u64) -> f64 {
    *seed ^= *seed << 13;
    *seed ^= *seed >> 7;
    *seed ^= *seed << 17;
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

/// A speed map with random obstacles (about `walls` of the cells) and speeds in [0.1, 1].
pub(crate) fn random_map(shape: &[usize], cell: &[f64], walls: f64, seed: u64) -> Grid<f64> {
    let mut s = seed.max(1);
    let mut g = Grid::new(shape, cell, 1.0).unwrap();
    for v in g.data_mut() {
        *v = if noise(&mut s) < walls {
            0.0
        } else {
            0.1 + 0.9 * noise(&mut s)
        };
    }
    g
}

/// Largest relative difference between two solves (infinities must match exactly).
fn max_rel_diff(a: &Grid<f64>, b: &Grid<f64>) -> f64 {
    a.data()
        .iter()
        .zip(b.data())
        .map(|(&x, &y)| {
            if x.is_infinite() || y.is_infinite() {
                assert_eq!(x, y);
                0.0
            } else {
                (x - y).abs() / x.abs().max(1.0)
            }
        })
        .fold(0.0, f64::max)
}

/// The maps the fast solvers are held to their bounds on: 1 to 6 axes, uneven cells, walls,
/// three sources at random times on free cells each.
fn bound_cases() -> Vec<(Vec<usize>, Grid<f64>, Vec<Source>)> {
    let cases: Vec<(Vec<usize>, Vec<f64>, f64)> = vec![
        (vec![300], vec![0.5], 0.0),
        (vec![120, 90], vec![1.0], 0.0),
        (vec![120, 90], vec![0.3, 1.7], 0.25),
        (vec![40, 30, 20], vec![1.0, 0.5, 2.0], 0.2),
        (vec![7, 6, 5, 6, 5, 4], vec![1.0], 0.1),
    ];
    let mut out = Vec::new();
    for (k, (shape, cell, walls)) in cases.into_iter().enumerate() {
        let speed = random_map(&shape, &cell, walls, 17 + k as u64);
        let mut sources: Vec<Source> = Vec::new();
        let mut seed = 99 + k as u64;
        while sources.len() < 3 {
            let idx: Vec<usize> = shape
                .iter()
                .map(|&n| ((noise(&mut seed) * n as f64) as usize).min(n - 1))
                .collect();
            if *speed.get(&idx).unwrap() > 0.0 {
                sources.push(Source {
                    cell: idx,
                    time: noise(&mut seed),
                });
            }
        }
        out.push((shape, speed, sources));
    }
    out
}

#[test]
fn untidy_and_sweep_match_fast_marching_within_their_bound() {
    for (k, (shape, speed, sources)) in bound_cases().into_iter().enumerate() {
        let fm = solve(&speed, &sources, &Options::default()).unwrap();
        for solver in [Solver::Untidy, Solver::Sweep, Solver::Blocks] {
            let un = solve(&speed, &sources, &opts(Order::First, solver)).unwrap();
            let diff = max_rel_diff(&fm, &un);
            assert!(diff <= 1e-12, "{solver:?} case {k} {shape:?}: {diff}");
            let reached = un.data().iter().filter(|v| v.is_finite()).count();
            assert!(reached > speed.len() / 3, "case {k}: {reached} reached");
        }
    }
}

#[test]
fn untidy_handles_extreme_speed_ratios_and_late_sources() {
    // Speeds from 1e-6 to 1 need more buckets than the ring holds; sources far apart in
    // time sit beyond the ring when the sweep starts.
    let mut speed = Grid::new(&[60, 50], &[1.0], 1.0).unwrap();
    for (k, v) in speed.data_mut().iter_mut().enumerate() {
        if k % 7 == 0 {
            *v = 1e-6;
        }
    }
    let sources = [
        Source {
            cell: vec![5, 5],
            time: 0.0,
        },
        Source {
            cell: vec![50, 40],
            time: 1e7,
        },
    ];
    let fm = solve(&speed, &sources, &Options::default()).unwrap();
    for solver in [Solver::Untidy, Solver::Sweep, Solver::Blocks] {
        let un = solve(&speed, &sources, &opts(Order::First, solver)).unwrap();
        assert!(max_rel_diff(&fm, &un) <= 1e-12, "{solver:?}");
        assert_eq!(un.get(&[50, 40]), Some(&1e7));
    }
}

#[test]
fn eight_axes_solve_in_both_orders() {
    let speed = ones(&[3; 8]);
    for order in [Order::First, Order::Second] {
        let t = solve(
            &speed,
            &[Source::at(&[1; 8])],
            &opts(order, Solver::FastMarching),
        )
        .unwrap();
        assert_eq!(t.get(&[1; 8]), Some(&0.0));
        assert_eq!(t.get(&[1, 1, 1, 1, 1, 1, 1, 2]), Some(&1.0));
        let corner = *t.get(&[0; 8]).unwrap();
        // The corner is sqrt(8) = 2.83 away; on so coarse a grid first order overshoots
        // to 4.37 (the one-ring start dominates in 8 axes).
        assert!(corner > 2.8 && corner < 4.5, "{order:?}: {corner}");
    }
}

#[test]
fn second_order_sweep_matches_second_order_fast_marching() {
    // The bound documented on `Solver::Sweep`: 1e-11 relative, walls and several sources
    // included.
    for (k, (shape, speed, sources)) in bound_cases().into_iter().enumerate() {
        let fm = solve(&speed, &sources, &opts(Order::Second, Solver::FastMarching)).unwrap();
        let sw = solve(&speed, &sources, &opts(Order::Second, Solver::Sweep)).unwrap();
        // Measured: at most 4.1e-13 on these maps.
        let diff = max_rel_diff(&fm, &sw);
        assert!(diff <= 1e-11, "case {k} {shape:?}: {diff:e}");
    }
    for n in [101usize, 401] {
        let c = n / 2;
        let speed = ones(&[n, n]);
        let fm = solve(
            &speed,
            &[Source::at(&[c, c])],
            &opts(Order::Second, Solver::FastMarching),
        )
        .unwrap();
        let sw = solve(
            &speed,
            &[Source::at(&[c, c])],
            &opts(Order::Second, Solver::Sweep),
        )
        .unwrap();
        // The same arithmetic in the same order along every ray: equal to the last bit.
        assert_eq!(fm, sw, "point source, {n}x{n}");
    }
}

#[test]
fn second_order_sweep_is_independent_of_tie_order() {
    // Two sources side by side at the same time, then a slow cell: the second-order time
    // there is (2h/3)/F, from the one-sided difference over both sources. Fast Marching
    // reaches it only if it happens to freeze the farther source first; the sweep's fixed
    // point does not depend on that order.
    let speed = Grid::from_vec(&[3], &[1.0], vec![1.0, 1.0, 0.05]).unwrap();
    let sources = [Source::at(&[0]), Source::at(&[1])];
    let sw = solve(&speed, &sources, &opts(Order::Second, Solver::Sweep)).unwrap();
    let want = (2.0 / 3.0) / 0.05;
    assert!((sw.data()[2] - want).abs() < 1e-12, "{}", sw.data()[2]);
    let fm = solve(&speed, &sources, &opts(Order::Second, Solver::FastMarching)).unwrap();
    let v = fm.data()[2];
    assert!((v - want).abs() < 1e-12 || (v - 20.0).abs() < 1e-12, "{v}");
}

/// A maze: walls across the first axis every `corridor` cells, each with a door at
/// alternating ends of the second axis (the wave winds through every corridor), and a
/// walled-off pocket in the last corridor that must stay unreachable.
fn maze(shape: &[usize], corridor: usize) -> Grid<f64> {
    let mut g = random_map(shape, &[1.0], 0.0, 7);
    let strides = g.strides().to_vec();
    let (n0, n1) = (shape[0], shape[1]);
    for (i, f) in g.data_mut().iter_mut().enumerate() {
        let (r, c) = (i / strides[0], (i / strides[1]) % n1);
        let wall = r % corridor == corridor - 1 && r + 1 < n0;
        let door_right = (r / corridor).is_multiple_of(2);
        let door = if door_right { c + 3 >= n1 } else { c < 3 };
        // A box round cell (n0 - 3, n1 / 2) on the first two axes (the last row stays
        // open, so the corridor goes on beneath it).
        let pocket_wall = (n0 - 5..=n0 - 2).contains(&r)
            && (n1 / 2 - 2..=n1 / 2 + 2).contains(&c)
            && (r == n0 - 5 || r == n0 - 2 || c == n1 / 2 - 2 || c == n1 / 2 + 2);
        if (wall && !door) || pocket_wall {
            *f = 0.0;
        }
    }
    g
}

#[test]
fn block_solver_matches_fast_marching_in_mazes() {
    // Blocks of 16^2 and 8^3 cells: the corridors cross many of them, backwards too.
    for shape in [vec![70usize, 50], vec![30, 27, 20]] {
        let speed = maze(&shape, 6);
        let sources = [Source::at(&vec![0; shape.len()])];
        let fm = solve(&speed, &sources, &Options::default()).unwrap();
        let bl = solve(&speed, &sources, &opts(Order::First, Solver::Blocks)).unwrap();
        let diff = max_rel_diff(&fm, &bl);
        assert!(diff <= 1e-12, "{shape:?}: {diff}");
        // The pocket's inside is unreachable, the far end of the maze is reached.
        let mut inside = vec![shape[0] - 3, shape[1] / 2];
        inside.resize(shape.len(), 0);
        assert_eq!(bl.get(&inside), Some(&f64::INFINITY), "{shape:?}");
        let mut far = vec![shape[0] - 1, 0];
        far.resize(shape.len(), 0);
        let t_far = *bl.get(&far).unwrap();
        assert!(
            t_far.is_finite() && t_far > 3.0 * shape[0] as f64,
            "{shape:?}: {t_far}"
        );
    }
}

/// Runs `f` on a rayon pool of `n` threads.
fn on_threads<R: Send>(n: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn block_solver_gives_the_same_times_on_any_number_of_threads() {
    // Grids of hundreds of blocks, so that two and three threads sweep blocks side by side,
    // wakes cross between them and some blocks wait for a busy neighbour.
    let cases = [
        (
            random_map(&[300, 260], &[1.0, 0.5], 0.2, 11),
            vec![vec![0, 0], vec![150, 130]],
        ),
        (maze(&[200, 150], 6), vec![vec![0, 0]]),
        (
            random_map(&[48, 40, 36], &[1.0; 3], 0.25, 5),
            vec![vec![47, 0, 20]],
        ),
        (maze(&[40, 36, 30], 5), vec![vec![0, 0, 0]]),
    ];
    for (mut speed, at) in cases {
        for c in &at {
            *speed.get_mut(c).unwrap() = 0.5;
        }
        let sources: Vec<Source> = at.iter().map(|c| Source::at(c)).collect();
        let o = opts(Order::First, Solver::Blocks);
        let fm = solve(&speed, &sources, &Options::default()).unwrap();
        let one = on_threads(1, || solve(&speed, &sources, &o)).unwrap();
        assert!(max_rel_diff(&fm, &one) <= 1e-12, "{:?}", speed.shape());
        for n in [2, 3] {
            for _ in 0..3 {
                let many = on_threads(n, || solve(&speed, &sources, &o)).unwrap();
                // Equal to the last bit but for rounding in the order of the updates
                // (measured: a few cells an ulp off in one run of several).
                let diff = max_rel_diff(&one, &many);
                assert!(diff <= 1e-15, "{:?} on {n} threads: {diff}", speed.shape());
                let reached = |g: &Grid<f64>| g.data().iter().filter(|t| t.is_finite()).count();
                assert_eq!(reached(&one), reached(&many), "{:?}", speed.shape());
            }
        }
    }
    assert!(crate::blocks::PEAK_ACTIVE.load(std::sync::atomic::Ordering::Relaxed) >= 2);
}

#[test]
fn block_solver_stops_early_keeping_the_times_below_the_targets() {
    let cases = [
        (
            random_map(&[300, 260], &[1.0, 0.5], 0.2, 3),
            vec![0, 0],
            vec![vec![60, 40]],
        ),
        (
            maze(&[200, 150], 6),
            vec![0, 0],
            vec![vec![70, 20], vec![30, 140]],
        ),
        (
            random_map(&[48, 40, 36], &[1.0; 3], 0.25, 9),
            vec![47, 0, 20],
            vec![vec![30, 10, 20]],
        ),
    ];
    let o = opts(Order::First, Solver::Blocks);
    for (mut speed, source, at) in cases {
        for c in at.iter().chain([&source]) {
            *speed.get_mut(c).unwrap() = 0.5;
        }
        let sources = [Source::at(&source)];
        let targets: Vec<usize> = at.iter().map(|c| speed.flat_index(c).unwrap()).collect();
        let full = on_threads(1, || solve(&speed, &sources, &o)).unwrap();
        let early = on_threads(1, || solve_until(&speed, &sources, &o, &targets)).unwrap();
        let level = targets.iter().map(|&i| full.data()[i]).fold(0.0, f64::max);
        assert!(level.is_finite());
        let mut kept = 0;
        for (a, b) in full.data().iter().zip(early.data()) {
            if *a <= level {
                assert_eq!(a.to_bits(), b.to_bits(), "{:?}", speed.shape());
                kept += 1;
            } else {
                assert!(
                    b >= a,
                    "{:?}: {b} below the whole solve's {a}",
                    speed.shape()
                );
            }
        }
        let unreached = early
            .data()
            .iter()
            .zip(full.data())
            .filter(|(e, f)| e.is_infinite() && f.is_finite())
            .count();
        assert!(
            kept > 0 && unreached > full.len() / 4,
            "{:?}: {kept} {unreached}",
            speed.shape()
        );
        // The targets' neighbours too (a descent's first step reads them).
        for &i in &targets {
            let idx = speed.index_of(i);
            for d in 0..idx.len() {
                let mut n = idx.clone();
                n[d] += 1;
                if let (Some(a), Some(b)) = (full.get(&n), early.get(&n)) {
                    assert_eq!(a.to_bits(), b.to_bits(), "{:?} {n:?}", speed.shape());
                }
            }
        }
        // Two threads stop alike, up to the rounding of their order.
        let two = on_threads(2, || solve_until(&speed, &sources, &o, &targets)).unwrap();
        for (a, b) in full.data().iter().zip(two.data()) {
            if *a <= level {
                assert!((a - b).abs() <= 1e-15 * a.max(1.0), "{a} {b}");
            }
        }
        // A target outside the grid (or none) solves the whole grid.
        let whole = on_threads(1, || solve_until(&speed, &sources, &o, &[usize::MAX])).unwrap();
        assert_eq!(whole, full);
    }
}

#[test]
fn auto_runs_the_solver_it_resolves_to() {
    assert_eq!(Solver::Auto.resolve(3, Order::First), Solver::Blocks);
    assert_eq!(Solver::Auto.resolve(2, Order::First), Solver::Blocks);
    assert_eq!(Solver::Auto.resolve(1, Order::First), Solver::Sweep);
    assert_eq!(Solver::Auto.resolve(3, Order::Second), Solver::Sweep);
    assert_eq!(Solver::Untidy.resolve(3, Order::First), Solver::Untidy);
    for (shape, order) in [
        (vec![30usize, 27, 20], Order::First),
        (vec![70, 50], Order::First),
        (vec![30, 27, 20], Order::Second),
    ] {
        let speed = maze(&shape, 6);
        let sources = [Source::at(&vec![0; shape.len()])];
        // One thread: two threads may round a few cells differently from run to run.
        let auto = on_threads(1, || solve(&speed, &sources, &opts(order, Solver::Auto))).unwrap();
        let picked = Solver::Auto.resolve(shape.len(), order);
        let direct = on_threads(1, || solve(&speed, &sources, &opts(order, picked))).unwrap();
        assert_eq!(auto, direct, "{shape:?} {order:?}");
    }
}
