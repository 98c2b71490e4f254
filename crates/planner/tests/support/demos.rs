//! The demonstrations shipped with the example tasks, generated analytically: smooth curves
//! plus a deterministic "hand tremor" (a fixed linear congruential sequence), sampled at a
//! fixed period as the pendant would record them. Used by `examples/make_demos.rs` to write
//! `config/tasks/demos/` and by the tests to check the committed files are these.

use std::f64::consts::PI;
use std::fmt::Write;

/// A reproducible uniform sequence in [-1, 1].
struct Tremor(u64);

impl Tremor {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// CSV text with header `t,<columns>`; `f(s)` gives the point at s in [0, 1].
fn csv(
    columns: &[&str],
    samples: usize,
    period: f64,
    mut f: impl FnMut(f64) -> Vec<f64>,
) -> String {
    let mut out = format!("t,{}\n", columns.join(","));
    for i in 0..samples {
        let s = i as f64 / (samples - 1) as f64;
        let _ = write!(out, "{:.3}", i as f64 * period);
        for v in f(s) {
            let _ = write!(out, ",{v:.6}");
        }
        out.push('\n');
    }
    out
}

/// The y of the `turn` demonstration: the arm's home pose's (the task plans in x, z).
pub const TURN_Y: f64 = 0.10915;

/// The tool's turn in the `turn` demonstration, degrees.
pub const TURN_DEG: f64 = 60.0;

/// The path of the `turn` demonstration (config/tasks/turn.toml), x and z in metres: from
/// near the arm's home pose forward and down past a box, bulging 30 mm up.
pub fn turn_curve(s: f64) -> [f64; 2] {
    let a: [f64; 2] = [0.46, 0.40];
    let b: [f64; 2] = [0.62, 0.12];
    let h = 0.03 * (PI * s).sin();
    // The unit normal of a-b that points up (dx > 0, dz < 0: both components positive).
    let (dx, dz) = (b[0] - a[0], b[1] - a[1]);
    let l = dx.hypot(dz);
    let n = [-dz / l, dx / l];
    [a[0] + s * dx + h * n[0], a[1] + s * dz + h * n[1]]
}

/// The tool's orientation in the `turn` demonstration: the home pose's (tool pointing down)
/// turned `TURN_DEG · s` about an axis tilted 17° from the vertical towards x, so the wrist
/// both rolls and tilts.
pub fn turn_orientation(s: f64) -> nalgebra::UnitQuaternion<f64> {
    use nalgebra::{Quaternion, Unit, UnitQuaternion, Vector3};
    let h = std::f64::consts::FRAC_1_SQRT_2;
    // The home pose's tool orientation: half a turn about (-1, 1, 0)/sqrt(2).
    let home = UnitQuaternion::from_quaternion(Quaternion::new(0.0, -h, h, 0.0));
    let axis = Unit::new_normalize(Vector3::new(0.3, 0.0, 1.0));
    UnitQuaternion::from_axis_angle(&axis, TURN_DEG.to_radians() * s) * home
}

/// Start, end and bulge of the five Fig. 7 demonstrations (metres): similar arcs from the
/// bottom left to the top right, bulging 50 to 210 mm towards the top left, 40 mm apart (so
/// that areas of influence of 10 mm stay apart over most of their length, and of 30 mm
/// merge).
pub fn fig7_curve(k: usize, s: f64) -> [f64; 2] {
    let kf = k as f64;
    let a = [0.060, 0.070 + 0.004 * (kf - 2.0)];
    let b = [0.440 + 0.002 * (kf - 2.0), 0.430];
    let bulge = 0.050 + 0.040 * kf;
    let n = [
        -std::f64::consts::FRAC_1_SQRT_2,
        std::f64::consts::FRAC_1_SQRT_2,
    ];
    let h = bulge * (PI * s).sin();
    [
        a[0] + s * (b[0] - a[0]) + h * n[0],
        a[1] + s * (b[1] - a[1]) + h * n[1],
    ]
}

/// Catmull-Rom spline through `pts` at s in [0, 1].
fn spline(pts: &[[f64; 2]], s: f64) -> [f64; 2] {
    let segs = pts.len() - 1;
    let u = (s * segs as f64).min(segs as f64 - 1e-12);
    let i = u.floor() as usize;
    let t = u - i as f64;
    let p = |j: isize| pts[j.clamp(0, segs as isize) as usize];
    let (p0, p1, p2, p3) = (
        p(i as isize - 1),
        p(i as isize),
        p(i as isize + 1),
        p(i as isize + 2),
    );
    let mut out = [0.0; 2];
    for a in 0..2 {
        out[a] = 0.5
            * (2.0 * p1[a]
                + (-p0[a] + p2[a]) * t
                + (2.0 * p0[a] - 5.0 * p1[a] + 4.0 * p2[a] - p3[a]) * t * t
                + (-p0[a] + 3.0 * p1[a] - 3.0 * p2[a] + p3[a]) * t * t * t);
    }
    out
}

/// The one-shot Fig. 10 demonstration: over the obstacle from the top left to the bottom
/// right, with the detours and wobble of a hand-guided arm.
pub const FIG10_WAYPOINTS: [[f64; 2]; 6] = [
    [0.070, 0.420],
    [0.150, 0.395],
    [0.240, 0.390],
    [0.330, 0.350],
    [0.350, 0.230],
    [0.430, 0.080],
];

pub fn all() -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let names = [
        "fig7-1.csv",
        "fig7-2.csv",
        "fig7-3.csv",
        "fig7-4.csv",
        "fig7-5.csv",
    ];
    for (k, name) in names.iter().enumerate() {
        let mut tremor = Tremor(1000 + k as u64);
        out.push((
            *name,
            csv(&["x", "y", "z"], 121, 0.05, |s| {
                let p = fig7_curve(k, s);
                vec![
                    p[0] + 0.0004 * tremor.next(),
                    0.0,
                    p[1] + 0.0004 * tremor.next(),
                ]
            }),
        ));
    }
    let mut tremor = Tremor(10);
    out.push((
        "fig10.csv",
        csv(&["x", "y", "z"], 151, 0.04, |s| {
            let p = spline(&FIG10_WAYPOINTS, s);
            vec![
                p[0] + 0.001 * tremor.next(),
                0.0,
                p[1] + 0.001 * tremor.next(),
            ]
        }),
    ));
    for (k, name) in ["box3d-1.csv", "box3d-2.csv"].iter().enumerate() {
        let mut tremor = Tremor(20 + k as u64);
        let n = [-1.0 / 6f64.sqrt(), -1.0 / 6f64.sqrt(), 2.0 / 6f64.sqrt()];
        let bulge = 0.14 + 0.02 * k as f64;
        out.push((
            *name,
            csv(&["x", "y", "z"], 81, 0.05, |s| {
                let h = bulge * (PI * s).sin();
                (0..3)
                    .map(|a| 0.05 + 0.30 * s + h * n[a] + 0.001 * tremor.next())
                    .collect()
            }),
        ));
    }
    let mut tremor = Tremor(40);
    out.push((
        "turn-1.csv",
        csv(&["x", "y", "z", "ow", "ox", "oy", "oz"], 101, 0.04, |s| {
            let p = turn_curve(s);
            let o = turn_orientation(s);
            vec![
                p[0] + 0.0005 * tremor.next(),
                TURN_Y,
                p[1] + 0.0005 * tremor.next(),
                o.w,
                o.i,
                o.j,
                o.k,
            ]
        }),
    ));
    let mut tremor = Tremor(30);
    out.push((
        "joint-1.csv",
        csv(&["q1", "q2", "q3", "q4", "q5", "q6"], 61, 0.05, |s| {
            let a = [-1.0, -1.0, -1.0, 0.0];
            let b = [1.0, 1.0, 1.0, 0.5];
            let h = 0.6 * (PI * s).sin() * std::f64::consts::FRAC_1_SQRT_2;
            let n = [0.0, -h, h, 0.0];
            let mut q: Vec<f64> = (0..4)
                .map(|j| a[j] + s * (b[j] - a[j]) + n[j] + 0.005 * tremor.next())
                .collect();
            q.extend([0.0, 0.0]);
            q
        }),
    ));
    out
}
