//! The hand: a scripted demonstration (CSV) moves a gravity-compensated arm along its path,
//! the jog input moves it at the jog speed, and bad demonstration files are refused with
//! the line at fault.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::io::Write as _;
use std::time::Duration;

use common::{Feedback, Rig};
use sim::{Demonstration, HandTarget, SimError};

/// Teach mode as the driver runs it: CST with g(q) of the model and the config's damping.
fn teach(_: Duration, fb: &[Feedback], m: &arm_model::ArmModel) -> Vec<common::Cmd> {
    let damping = [2.0, 2.0, 1.5, 0.3, 0.3, 0.2];
    let mut c = common::hold(fb, m, 0x0F, 10);
    for (i, c) in c.iter_mut().enumerate() {
        c.torque -= damping[i] * fb[i].velocity;
    }
    c
}

#[test]
fn scripted_hand_moves_the_arm_along_the_demonstration() {
    let mut rig = Rig::new();
    rig.enable_all(10);
    let p0 = rig.sim.tool_position();
    // A demonstration in the XZ plane, as the recorder writes it (extra columns ignored):
    // 15 cm forward and 10 cm down in 3 s, then held.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("demo.csv");
    let mut f = std::fs::File::create(&path).unwrap();
    writeln!(f, "t,q1,q2,q3,q4,q5,q6,x,y,z").unwrap();
    for k in 0..=30 {
        let s = f64::from(k) / 30.0;
        let t = 10.0 + 3.0 * s; // times need not start at zero
        let (x, z) = (p0.x + 0.15 * s, p0.z - 0.10 * s);
        writeln!(f, "{t},0,0,0,0,0,0,{x},{},{z}", p0.y).unwrap();
    }
    drop(f);
    let demo = Demonstration::from_csv(&path).unwrap();
    assert!((demo.duration() - 3.0).abs() < 1e-12);
    rig.sim.set_hand_target(HandTarget::Script(demo.clone()));
    let t0 = rig.sim.time();
    let (mut sum2, mut n, mut worst) = (0.0, 0usize, 0.0f64);
    while rig.sim.time() < t0 + Duration::from_secs(4) {
        rig.run_cycles(common::CYCLE, teach);
        let (target, _) = demo.sample((rig.sim.time() - t0).as_secs_f64());
        let e = (rig.sim.tool_position() - target).norm();
        sum2 += e * e;
        n += 1;
        worst = worst.max(e);
    }
    let rms = (sum2 / n as f64).sqrt();
    let end = (rig.sim.tool_position() - demo.sample(1e9).0).norm();
    println!(
        "scripted hand: tool-to-path error rms {:.1} mm, max {:.1} mm, after the hold {:.1} mm",
        rms * 1e3,
        worst * 1e3,
        end * 1e3
    );
    assert!(rms < 0.01, "rms {rms} m");
    assert!(worst < 0.02, "max {worst} m");
    // What is left is Coulomb friction held against the hand spring (no friction compensation).
    assert!(end < 0.01, "final {end} m");
    assert!(
        (rig.sim.tool_position() - p0).norm() > 0.15,
        "the arm really moved"
    );
    // Let go: gravity-compensated, the arm stays where it was left.
    rig.sim.release_hand();
    let p1 = rig.sim.tool_position();
    rig.run_cycles(Duration::from_secs(1), teach);
    assert!((rig.sim.tool_position() - p1).norm() < 0.003);
}

#[test]
fn jog_moves_the_tool_at_the_jog_speed() {
    let mut rig = Rig::new();
    rig.enable_all(10);
    let p0 = rig.sim.tool_position();
    rig.sim.jog(nalgebra::Vector3::new(0.0, 0.0, 0.05));
    rig.run_cycles(Duration::from_secs(2), teach);
    rig.sim.jog(nalgebra::Vector3::zeros());
    rig.run_cycles(Duration::from_millis(500), teach);
    let d = rig.sim.tool_position() - p0;
    println!(
        "jog 5 cm/s up for 2 s: moved {:.1} mm up, {:.1} mm sideways",
        d.z * 1e3,
        d.xy().norm() * 1e3
    );
    assert!((d.z - 0.10).abs() < 0.01, "moved {d:?}");
    assert!(d.xy().norm() < 0.01, "moved {d:?}");
    assert!(rig.sim.snapshot().hand_force.norm() < 20.0);
}

#[test]
fn bad_demonstrations_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let check = |text: &str, line: u64, says: &str| {
        let path = dir.path().join("bad.csv");
        std::fs::write(&path, text).unwrap();
        match Demonstration::from_csv(&path) {
            Err(e @ SimError::Script { line: l, .. }) => {
                assert_eq!(l, line, "{e}");
                assert!(e.to_string().contains(says), "{e}");
                assert!(e.to_string().contains("bad.csv"), "{e}");
            }
            other => panic!("{text:?} gave {other:?}"),
        }
    };
    check("t,x,y\n0,1,2\n", 1, "no `z` column");
    check(
        "t,x,y,z\n0,1,2,3\n1,1,oops,3\n",
        3,
        "`oops` is not a finite number",
    );
    check("t,x,y,z\n0,1,2,3\n0,1,2,3\n", 3, "does not follow");
    check("t,x,y,z\n", 1, "no rows");
    assert!(matches!(
        Demonstration::from_csv(dir.path().join("missing.csv")),
        Err(SimError::Input(fileio::InputFileError::Io { .. }))
    ));
}
