//! The paper's claims, checked with numbers: stability (III-B: every path from a reachable
//! cell ends at the goal), safety (no path enters an obstacle cell, D strictly decreases),
//! and the behaviour of aoi and sat (III-A, Fig. 7).

// Tests fail by panicking.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path as FsPath, PathBuf};

use planner::path::distance_to_polyline;
use planner::task::Obstacle;
use planner::{
    Connect, Demonstration, Environment, LearningParams, Method, Path, PathParams, Plan, Space,
    Task, learn,
};

/// A small deterministic generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545F4914F6CDD1D)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// Checks one path against the plan it came from; returns a description of what is wrong.
fn path_faults(plan: &Plan, p: &Path, start: &[f64]) -> Option<String> {
    let space = plan.space();
    if p.first() != Some(start) && p.len() > 1 {
        return Some(format!("does not start at {start:?}"));
    }
    if p.last() != Some(plan.goal()) {
        return Some(format!("ends at {:?}, not at the goal", p.last()));
    }
    if let Some(k) = p.values().windows(2).position(|v| v[1] >= v[0]) {
        return Some(format!(
            "D does not decrease at point {k}: {:?}",
            &p.values()[k..k + 2]
        ));
    }
    let field = plan.field();
    let w_at = |idx: &[usize]| plan.w().get(idx).copied().unwrap_or(0.0);
    for (k, q) in p.points().enumerate() {
        let Some(c) = space.cell_index(q) else {
            return Some(format!("point {k} {q:?} is outside the grid"));
        };
        if w_at(&c) <= 0.0 {
            return Some(format!("point {k} {q:?} is in an obstacle cell"));
        }
        // The stored D is the value the descent used: recomputed here.
        if k + 1 < p.len() {
            let Some(v) = field.value(q) else {
                return Some(format!("point {k} {q:?} has no D"));
            };
            if (v - p.values()[k]).abs() > 1e-9 * v.max(1.0) {
                return Some(format!(
                    "point {k}: stored D {} but D there is {v}",
                    p.values()[k]
                ));
            }
        }
    }
    // Between consecutive points, every cell of the index box they span is free, so no
    // segment can cut an obstacle corner.
    for (k, (a, b)) in p.points().zip(p.points().skip(1)).enumerate() {
        let (Some(ca), Some(cb)) = (space.cell_index(a), space.cell_index(b)) else {
            return Some(format!("segment {k} leaves the grid"));
        };
        let lo: Vec<usize> = ca.iter().zip(&cb).map(|(x, y)| *x.min(y)).collect();
        let hi: Vec<usize> = ca.iter().zip(&cb).map(|(x, y)| *x.max(y)).collect();
        let mut idx = lo.clone();
        loop {
            if w_at(&idx) <= 0.0 {
                return Some(format!("segment {k} crosses obstacle cell {idx:?}"));
            }
            let mut axis = idx.len();
            loop {
                if axis == 0 {
                    break;
                }
                axis -= 1;
                if idx[axis] < hi[axis] {
                    idx[axis] += 1;
                    break;
                }
                idx[axis] = lo[axis];
            }
            if idx == lo {
                break;
            }
        }
    }
    None
}

/// Descends from the centre of every `every`-th cell that the goal can be reached from and
/// checks each path; returns (reachable starts, paths that failed and why).
fn lattice_check(plan: &Plan, every: usize, params: &PathParams) -> (usize, Vec<String>) {
    let space = plan.space();
    let shape = space.shape().to_vec();
    let n = shape.len();
    let mut idx = vec![0usize; n];
    let mut x = vec![0.0; n];
    let (mut tried, mut faults) = (0, Vec::new());
    loop {
        if plan.d().get(&idx).is_some_and(|d| d.is_finite()) {
            tried += 1;
            space.centre(&idx, &mut x);
            match plan.path_from(&x, params) {
                Ok(p) => {
                    if let Some(f) = path_faults(plan, &p, &x) {
                        faults.push(format!("from {x:?}: {f}"));
                    }
                }
                Err(e) => faults.push(format!("from {x:?}: {e}")),
            }
        }
        let mut a = n;
        loop {
            if a == 0 {
                return (tried, faults);
            }
            a -= 1;
            idx[a] += every;
            if idx[a] < shape[a] {
                break;
            }
            idx[a] = 0;
        }
    }
}

/// A random map: boxes and balls in a box with walls, a goal and 1 to 3 demonstrations of
/// random waypoints, all free and in the goal's component.
fn random_case(
    rng: &mut Rng,
    ndim: usize,
    cells: usize,
) -> (Environment, Vec<Demonstration>, Vec<f64>) {
    let names: Vec<String> = ["x", "y", "z"][..ndim]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let h = 1.0 / cells as f64;
    let space = Space::new(&names, &vec![0.0; ndim], &vec![1.0; ndim], &[h]).unwrap();
    loop {
        let mut obstacles = Vec::new();
        for _ in 0..(rng.next() % 6 + 2) {
            let lower: Vec<f64> = (0..ndim).map(|_| rng.uniform(0.0, 0.8)).collect();
            let upper: Vec<f64> = lower.iter().map(|l| l + rng.uniform(0.03, 0.3)).collect();
            obstacles.push(Obstacle::Box { lower, upper });
        }
        for _ in 0..(rng.next() % 4) {
            let centre: Vec<f64> = (0..ndim).map(|_| rng.uniform(0.0, 1.0)).collect();
            obstacles.push(Obstacle::Sphere {
                centre,
                radius: rng.uniform(0.03, 0.15),
            });
        }
        let radius = rng.uniform(0.0, 2.5 * h);
        let env =
            Environment::new(&space, &obstacles, !rng.next().is_multiple_of(4), radius).unwrap();
        let free_point = |rng: &mut Rng| -> Option<Vec<f64>> {
            (0..200).find_map(|_| {
                let p: Vec<f64> = (0..ndim).map(|_| rng.uniform(0.0, 1.0)).collect();
                (!env.is_blocked(&p)).then_some(p)
            })
        };
        let Some(goal) = free_point(rng) else {
            continue;
        };
        let plain = Plan::new(&space, env.w().clone(), &goal).unwrap();
        let reachable = |p: &[f64]| plain.field().value(p).is_some();
        let mut demos = Vec::new();
        for k in 0..(rng.next() % 3 + 1) {
            let mut pts = Vec::new();
            for _ in 0..(rng.next() % 5 + 2) {
                if let Some(p) = free_point(rng).filter(|p| reachable(p)) {
                    pts.extend(p);
                }
            }
            // End near the goal, as a demonstration of reaching it would.
            pts.extend(goal.iter().map(|g| g + rng.uniform(-h, h)));
            let demo =
                Demonstration::from_points(&PathBuf::from(format!("random-{k}.csv")), ndim, pts)
                    .unwrap();
            if demo.points().all(|p| !env.is_blocked(p) && reachable(p)) {
                demos.push(demo);
            }
        }
        if !demos.is_empty() {
            return (env, demos, goal);
        }
    }
}

#[test]
fn stability_on_random_maps_every_reachable_start_reaches_the_goal() {
    let mut rng = Rng(0x9E3779B97F4A7C15);
    let mut total = 0;
    for case in 0..16 {
        let (ndim, cells, every) = if case < 13 { (2, 48, 3) } else { (3, 16, 3) };
        let (env, demos, goal) = random_case(&mut rng, ndim, cells);
        let mut params = LearningParams {
            aoi: rng.uniform(0.02, 0.2),
            sat: rng.uniform(0.1, 1.0),
            smoothing: if rng.next().is_multiple_of(2) {
                0.0
            } else {
                rng.uniform(0.01, 0.05)
            },
            connect: if rng.next().is_multiple_of(3) {
                Connect::Straight
            } else {
                Connect::Fm2
            },
            method: Method::Paper,
            across: rng.uniform(0.05, 1.0),
            forget: 1.0,
        };
        let paper = learn(&env, &demos, &params, &mut |_| {}).unwrap();
        params.method = Method::Flow;
        // Demonstrations weighted down by forgetting keep the guarantee.
        if rng.next().is_multiple_of(2) {
            params.forget = rng.uniform(0.05, 1.0);
        }
        let flow = learn(&env, &demos, &params, &mut |_| {}).unwrap();
        assert!(flow.metric.is_some() && paper.metric.is_none());
        let h = 1.0 / cells as f64;
        let path = PathParams {
            step: rng.uniform(0.2, 1.5) * h,
            tolerance: h,
        };
        let plans = [
            Plan::learned(env.space(), &paper, &goal).unwrap(),
            Plan::learned(env.space(), &flow, &goal).unwrap(),
            Plan::new(env.space(), env.saturated(params.sat), &goal).unwrap(),
        ];
        for plan in plans {
            let (tried, faults) = lattice_check(&plan, every, &path);
            assert!(
                faults.is_empty(),
                "case {case} ({params:?}): {} of {tried} failed: {:#?}",
                faults.len(),
                &faults[..faults.len().min(5)]
            );
            total += tried;
        }
    }
    // Enough starts that "100 %" means something.
    assert!(total > 3000, "only {total} starts");
}

fn load(name: &str) -> Task {
    let path = FsPath::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/tasks")
        .join(name);
    Task::load(&path).unwrap()
}

/// Mean over the path's points of the distance to a demonstration.
fn mean_distance(p: &Path, demo: &Demonstration) -> f64 {
    p.points()
        .map(|q| distance_to_polyline(q, demo.points()))
        .sum::<f64>()
        / p.len() as f64
}

/// Learns `task` (with `aoi`/`sat` overridden when given) and returns the path from `start`.
fn learned_path(task: &Task, aoi: Option<f64>, sat: Option<f64>, start: &[f64]) -> Path {
    let env = Environment::from_task(task).unwrap();
    let mut params = task.learning.clone().unwrap();
    params.aoi = aoi.unwrap_or(params.aoi);
    params.sat = sat.unwrap_or(params.sat);
    let learned = learn(&env, &task.demonstrations, &params, &mut |_| {}).unwrap();
    let goal = planner::task_goal(task, &env).unwrap();
    let plan = Plan::learned(&task.space, &learned, &goal).unwrap();
    plan.path_from(start, &task.path).unwrap()
}

/// Offset of the path from the chord of the Fig. 7 arcs, towards the bulge, at the point
/// where it crosses the chord's perpendicular bisector (x + z = 0.5).
fn bulge(p: &Path) -> f64 {
    let pts: Vec<&[f64]> = p.points().collect();
    let k = pts
        .iter()
        .position(|q| q[0] + q[1] >= 0.5 + 0.0)
        .unwrap_or(0);
    let q = pts[k];
    (q[1] - q[0]) / std::f64::consts::SQRT_2
}

#[test]
fn fig7_small_aoi_follows_the_shortest_demonstration_large_aoi_generalises() {
    let task10 = load("fig7-aoi10.toml");
    let task30 = load("fig7-aoi30.toml");
    let demos = &task10.demonstrations;
    assert_eq!(demos.len(), 5);
    // The first demonstration is the shortest.
    let lengths: Vec<f64> = demos.iter().map(|d| d.length()).collect();
    assert!(lengths.windows(2).all(|l| l[0] < l[1]), "{lengths:?}");
    // Start at the middle demonstration's first point, so no demonstration is favoured.
    let start = demos[2].first().to_vec();

    let p10 = learned_path(&task10, None, None, &start);
    let d10: Vec<f64> = demos.iter().map(|d| mean_distance(&p10, d)).collect();
    let p30 = learned_path(&task30, None, None, &start);
    let d30: Vec<f64> = demos.iter().map(|d| mean_distance(&p30, d)).collect();
    let (b10, b30) = (bulge(&p10), bulge(&p30));
    let demo_bulge: Vec<f64> = (0..5).map(|k| 0.05 + 0.04 * k as f64).collect();
    eprintln!(
        "aoi 10: mean distances {d10:?}, bulge {b10}, length {}",
        p10.length()
    );
    eprintln!(
        "aoi 30: mean distances {d30:?}, bulge {b30}, length {}",
        p30.length()
    );

    // aoi = 10 px: the learned path is the shortest demonstration: on average within half
    // the aoi of it (the start lies 8 mm off it), much farther from every other one.
    let nearest10 = (0..5).min_by(|&a, &b| d10[a].total_cmp(&d10[b])).unwrap();
    assert_eq!(nearest10, 0, "{d10:?}");
    assert!(d10[0] < 0.005 && d10[1] > 3.0 * d10[0], "{d10:?}");
    assert!((b10 - demo_bulge[0]).abs() < 0.005, "bulge {b10}");

    // aoi = 30 px: one wide corridor; the path runs between the demonstrations, not along
    // the outermost ones.
    assert!(
        b30 > demo_bulge[0] + 0.01 && b30 < demo_bulge[4] - 0.01,
        "bulge {b30}"
    );
    let nearest30 = (0..5).min_by(|&a, &b| d30[a].total_cmp(&d30[b])).unwrap();
    assert!((1..=3).contains(&nearest30), "{d30:?}");
}

#[test]
fn lower_sat_follows_the_demonstration_more_tightly() {
    let task = load("fig10.toml");
    let demo = &task.demonstrations[0];
    // A start off the demonstration, as in the paper's Fig. 11 b.
    let start = [0.10, 0.30];
    let tight = learned_path(&task, None, Some(0.2), &start);
    let paper = learned_path(&task, None, Some(0.5), &start);
    let loose = learned_path(&task, None, Some(0.9), &start);
    let (m2, m5, m9) = (
        mean_distance(&tight, demo),
        mean_distance(&paper, demo),
        mean_distance(&loose, demo),
    );
    eprintln!("sat 0.2: {m2}, sat 0.5: {m5}, sat 0.9: {m9}");
    assert!(m2 < m5 && m5 < m9, "{m2} {m5} {m9}");
    assert!(m2 < 0.01, "sat 0.2 strays {m2} m from the demonstration");
}

/// A loop whose start is close to its goal, as LASA's BendedLine: from `start` left along
/// the bottom, up, and right along the top to the goal, shifted by `dy`.
fn loop_demo(k: usize, dy: f64) -> Demonstration {
    let mut pts = Vec::new();
    let corners = [
        [0.40, 0.40],
        [0.10, 0.40],
        [0.10, 0.70],
        [0.46, 0.70],
        [0.46, 0.47],
    ];
    for w in corners.windows(2) {
        for s in 0..40 {
            let f = s as f64 / 40.0;
            pts.push(w[0][0] + f * (w[1][0] - w[0][0]));
            pts.push(w[0][1] + f * (w[1][1] - w[0][1]) + dy);
        }
    }
    pts.extend([0.46, 0.46]);
    Demonstration::from_points(&PathBuf::from(format!("loop-{k}.csv")), 2, pts).unwrap()
}

#[test]
fn flow_follows_the_demonstrated_way_round_a_loop_whose_ends_are_close() {
    // Learned from two loops 2 cm either side of a held-out middle one; the start is the
    // held-out loop's, 8.5 cm from the goal, with a 1.2 m way round demonstrated. Going
    // straight (or back along the first stroke) is what an isotropic map is tempted by.
    let space = Space::new(
        &["x".to_string(), "y".to_string()],
        &[0.0, 0.0],
        &[0.8, 0.9],
        &[0.005],
    )
    .unwrap();
    let env = Environment::new(&space, &[], false, 0.0).unwrap();
    let demos = [loop_demo(0, -0.02), loop_demo(1, 0.02)];
    let held_out = loop_demo(2, 0.0);
    let goal = [0.46, 0.46];
    let params = LearningParams {
        aoi: 0.03,
        sat: 0.02,
        smoothing: 0.0,
        connect: Connect::Straight,
        method: Method::Flow,
        across: planner::task::DEFAULT_ACROSS,
        forget: 1.0,
    };
    let learned = learn(&env, &demos, &params, &mut |_| {}).unwrap();
    let plan = Plan::learned(&space, &learned, &goal).unwrap();
    let path_params = PathParams {
        step: 0.0025,
        tolerance: 0.005,
    };
    let p = plan.path_from(held_out.first(), &path_params).unwrap();
    let length: f64 = p
        .points()
        .zip(p.points().skip(1))
        .map(|(a, b)| planner::path::distance(a, b))
        .sum();
    let d = mean_distance(&p, &held_out);
    assert!(length > 1.0 && length < 1.3, "length {length}");
    assert!(d < 0.02, "mean distance to the held-out loop {d}");
    // It goes round the demonstrated way: through the far corner, not near the start.
    assert!(p.points().any(|q| q[0] < 0.15 && q[1] > 0.65));
    // And D falls along it, the guarantee.
    assert!(path_faults(&plan, &p, held_out.first()).is_none());
    // The paper's isotropic map, from the same demonstrations, takes the 9 cm shortcut
    // through the merged areas of influence (the reason for the flow method).
    let paper = LearningParams {
        method: Method::Paper,
        ..params
    };
    let learned = learn(&env, &demos, &paper, &mut |_| {}).unwrap();
    let plan = Plan::learned(&space, &learned, &goal).unwrap();
    let p = plan.path_from(held_out.first(), &path_params).unwrap();
    assert!(p.points().all(|q| q[0] > 0.3), "the paper map went round");
}
