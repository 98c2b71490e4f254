//! Inverse kinematics on Manfred: round trips, limits, position-only targets, continuity along
//! a path, and clean errors for targets it cannot reach.

use nalgebra::{Isometry3, Translation3, Vector3};

use super::{Rng, manfred, random_q};
use crate::{IkError, IkOptions, IkTarget, JointLimits, Joints};

fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        (a.rotation * b.rotation.inverse()).angle(),
    )
}

/// Seeds within 0.2 rad per joint of a solution, as consecutive points of a path give. (From
/// 0.3 rad, 1 case in 1000 descends to another branch and stalls at the elbow singularity.)
#[test]
fn round_trip_from_nearby_seeds() {
    let model = manfred();
    let mut rng = Rng::new(41);
    let mut iterations_seen = 0usize;
    for case in 0..200 {
        let truth = random_q(&mut rng);
        let target = model.tool_pose(&truth);
        let noise: Joints = rng.joints(-0.2, 0.2);
        let seed = truth + noise;
        let q = model
            .inverse_kinematics(&IkTarget::pose(target), &seed, &IkOptions::default())
            .unwrap_or_else(|e| panic!("case {case}: {e} (truth {truth:?})"));
        let (dp, dr) = pose_distance(&model.tool_pose(&q), &target);
        assert!(dp < 1e-6 && dr < 1e-6, "case {case}: {dp} m, {dr} rad");
        model.check_limits(&q).unwrap();
        iterations_seen += 1;
    }
    assert_eq!(iterations_seen, 200);
}

#[test]
fn respects_joint_limits() {
    let mut rng = Rng::new(42);
    for case in 0..50 {
        let truth = random_q(&mut rng);
        // Limits that leave each joint +-0.15 rad around the truth, except the elbow, whose
        // limit is pulled in so the true solution is just outside.
        let mut limits: [JointLimits; 6] = std::array::from_fn(|i| JointLimits {
            lower: truth[i] - 0.15,
            upper: truth[i] + 0.15,
            velocity: 3.0,
            effort: 100.0,
        });
        limits[2].upper = truth[2] - 0.05;
        let model = manfred().with_limits(limits).unwrap();
        let target = model.tool_pose(&truth);
        let seed = truth.map(|x| x - 0.1);
        match model.inverse_kinematics(&IkTarget::pose(target), &seed, &IkOptions::default()) {
            Ok(q) => {
                model
                    .check_limits(&q)
                    .unwrap_or_else(|e| panic!("case {case}: {e}"));
                let (dp, dr) = pose_distance(&model.tool_pose(&q), &target);
                assert!(dp < 1e-6 && dr < 1e-6);
            }
            Err(IkError::NotConverged { position_error, .. }) => {
                assert!(position_error > 1e-9, "case {case}");
            }
            Err(e) => panic!("case {case}: {e}"),
        }
    }
    // With the truth inside the limits, the solver finds it even when pinned at a limit.
    let truth = Joints::from_row_slice(&[0.3, -1.2, 1.4, -1.7, -1.5, 0.2]);
    let mut limits: [JointLimits; 6] = std::array::from_fn(|_| JointLimits {
        lower: -3.0,
        upper: 3.0,
        velocity: 3.0,
        effort: 100.0,
    });
    limits[0].upper = truth[0]; // exactly at the limit
    let model = manfred().with_limits(limits).unwrap();
    let target = model.tool_pose(&truth);
    let seed = Joints::from_row_slice(&[0.3, -1.0, 1.2, -1.5, -1.3, 0.0]);
    let q = model
        .inverse_kinematics(&IkTarget::pose(target), &seed, &IkOptions::default())
        .unwrap();
    assert!((q - truth).norm() < 1e-6, "{q:?}");
}

#[test]
fn position_only_targets() {
    let model = manfred();
    let mut rng = Rng::new(43);
    for _ in 0..50 {
        let truth = random_q(&mut rng);
        let p = model.tool_position(&truth);
        let seed = truth + rng.joints::<6>(-0.3, 0.3);
        let q = model
            .inverse_kinematics(&IkTarget::position(p), &seed, &IkOptions::default())
            .unwrap();
        assert!((model.tool_position(&q) - p).norm() < 1e-6);
    }
}

#[test]
fn a_path_of_targets_gives_a_continuous_joint_path() {
    let model = manfred();
    let home = super::home();
    let start = model.tool_pose(&home);
    let mut q = home;
    let mut worst = 0.0f64;
    // A 30 cm circle in the XZ plane, 1 cm steps, orientation held.
    let steps = 200;
    for k in 1..=steps {
        let a = 2.0 * std::f64::consts::PI * f64::from(k) / f64::from(steps);
        let offset = Vector3::new(0.15 * (a.cos() - 1.0), 0.0, 0.15 * a.sin());
        let target = Isometry3::from_parts(
            Translation3::from(start.translation.vector + offset),
            start.rotation,
        );
        let next = model
            .inverse_kinematics(&IkTarget::pose(target), &q, &IkOptions::default())
            .unwrap();
        worst = worst.max((next - q).amax());
        q = next;
    }
    assert!(
        worst < 0.05,
        "largest joint step {worst} rad for a 4.7 mm tool step"
    );
    // Back at the start, on the same branch: the same configuration.
    assert!((q - home).norm() < 1e-6, "{q:?}");
}

#[test]
fn unreachable_and_bad_targets_are_errors() {
    let model = manfred();
    let home = Joints::from_row_slice(&[0.0, -1.5, 1.5, -1.5, -1.5, 0.0]);
    let far = IkTarget::position(Vector3::new(3.0, 0.0, 0.5));
    match model.inverse_kinematics(&far, &home, &IkOptions::default()) {
        Err(IkError::NotConverged { position_error, .. }) => {
            // The arm reaches about 0.95 m; the best it can do is ~2 m short.
            assert!(
                position_error > 1.9 && position_error < 2.3,
                "{position_error}"
            );
        }
        other => panic!("{other:?}"),
    }
    let nan = IkTarget::position(Vector3::new(f64::NAN, 0.0, 0.0));
    assert_eq!(
        model.inverse_kinematics(&nan, &home, &IkOptions::default()),
        Err(IkError::NonFinite { what: "target" })
    );
    let mut bad_seed = home;
    bad_seed[3] = f64::INFINITY;
    assert_eq!(
        model.inverse_kinematics(
            &IkTarget::position(Vector3::new(0.4, 0.1, 0.3)),
            &bad_seed,
            &IkOptions::default()
        ),
        Err(IkError::NonFinite { what: "seed" })
    );
}
