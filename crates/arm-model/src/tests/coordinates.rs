//! Task spaces chosen by demonstration column names.

use super::{home, manfred};
use crate::coordinates::{Orientation, recorded_columns};
use crate::{ArmCoordinates, ArmCoordinatesError, Joints};

#[test]
fn the_xz_plane_holds_y_and_the_orientation() {
    let model = manfred();
    let space = ArmCoordinates::new(&model, &["x", "z"], &home()).unwrap();
    assert!(space.is_cartesian());
    assert_eq!(space.dim(), 2);
    let p0 = space.to_space(&home());
    let ref_pose = model.tool_pose(&home());
    assert_eq!(p0, vec![ref_pose.translation.x, ref_pose.translation.z]);

    let mut seed = home();
    for (dx, dz) in [(0.05, 0.0), (0.1, -0.1), (-0.1, 0.08), (0.0, -0.2)] {
        let point = [p0[0] + dx, p0[1] + dz];
        let q = space.from_space(&point, &seed).unwrap();
        let back = space.to_space(&q);
        assert!((back[0] - point[0]).abs() < 1e-6 && (back[1] - point[1]).abs() < 1e-6);
        let pose = model.tool_pose(&q);
        assert!(
            (pose.translation.y - ref_pose.translation.y).abs() < 1e-6,
            "y held"
        );
        assert!(
            (pose.rotation * ref_pose.rotation.inverse()).angle() < 1e-6,
            "orientation held"
        );
        seed = q;
    }
}

#[test]
fn free_orientation_and_three_dimensions() {
    let model = manfred();
    let space = ArmCoordinates::new(&model, &["x", "y", "z"], &home())
        .unwrap()
        .with_orientation(Orientation::Free);
    let p0 = space.to_space(&home());
    let point = [p0[0] + 0.1, p0[1] - 0.1, p0[2] + 0.05];
    let q = space.from_space(&point, &home()).unwrap();
    let back = space.to_space(&q);
    for k in 0..3 {
        assert!((back[k] - point[k]).abs() < 1e-6);
    }
}

#[test]
fn joint_spaces_set_their_joints_and_hold_the_rest() {
    let model = manfred();
    let space = ArmCoordinates::new(&model, &["q2", "q1"], &home()).unwrap();
    assert!(!space.is_cartesian());
    let q = space.from_space(&[-1.0, 0.5], &Joints::zeros()).unwrap();
    let mut want = home();
    want[1] = -1.0;
    want[0] = 0.5;
    assert_eq!(q, want);
    assert_eq!(space.to_space(&q), vec![-1.0, 0.5]);
    let all: Vec<String> = (1..=6).map(|i| format!("q{i}")).collect();
    let full = ArmCoordinates::new(&model, &all, &home()).unwrap();
    assert_eq!(full.to_space(&home()), home().as_slice().to_vec());
    assert!(matches!(
        space.from_space(&[7.0, 0.0], &home()),
        Err(ArmCoordinatesError::OutOfLimits(v)) if v.joint == "shoulder_lift_joint"
    ));
}

#[test]
fn bad_spaces_and_points_are_named() {
    let model = manfred();
    let check = |cols: &[&str], want: &str| {
        let err = ArmCoordinates::new(&model, cols, &home())
            .unwrap_err()
            .to_string();
        assert_eq!(err, want);
    };
    check(&[], "a task space needs at least one column");
    check(
        &["x", "w"],
        "column `w` is not a planning coordinate: use x, y, z (tool position) or q1..q6 (joints)",
    );
    check(
        &["q7"],
        "column `q7` is not a planning coordinate: use x, y, z (tool position) or q1..q6 (joints)",
    );
    check(
        &["q01"],
        "column `q01` is not a planning coordinate: use x, y, z (tool position) or q1..q6 (joints)",
    );
    check(&["z", "z"], "column `z` is listed twice");
    check(
        &["q1", "x"],
        "columns `x` and `q1` mix Cartesian and joint coordinates; a space is one or the other",
    );
    let space = ArmCoordinates::new(&model, &["x", "z"], &home()).unwrap();
    assert_eq!(
        space.from_space(&[0.1], &home()).unwrap_err().to_string(),
        "a point of this space has 2 coordinates, got 1"
    );
    assert_eq!(
        space
            .from_space(&[0.1, f64::NAN], &home())
            .unwrap_err()
            .to_string(),
        "coordinate `z` = NaN is not finite"
    );
    assert!(matches!(
        space.from_space(&[2.5, 0.0], &home()),
        Err(ArmCoordinatesError::Ik(_))
    ));
}

#[test]
fn recorded_columns_are_the_pendants() {
    assert_eq!(
        recorded_columns(6).join(","),
        "t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz"
    );
}

#[test]
fn an_oriented_point_turns_the_tool_and_a_joint_space_ignores_it() {
    use nalgebra::{UnitQuaternion, Vector3};
    let model = manfred();
    let space = ArmCoordinates::new(&model, &["x", "z"], &home()).unwrap();
    let p0 = space.to_space(&home());
    let ref_pose = model.tool_pose(&home());
    // 30 degrees about the root's x axis, on top of the reference orientation.
    let turned =
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians()) * ref_pose.rotation;
    let point = [p0[0] + 0.03, p0[1] - 0.02];
    let q = space.from_space_oriented(&point, &turned, &home()).unwrap();
    let pose = model.tool_pose(&q);
    assert!(pose.rotation.angle_to(&turned) < 1e-6, "turned");
    let back = space.to_space(&q);
    assert!((back[0] - point[0]).abs() < 1e-6 && (back[1] - point[1]).abs() < 1e-6);
    assert!((pose.translation.y - ref_pose.translation.y).abs() < 1e-6);
    assert!(matches!(
        space.from_space_oriented(&[0.1], &turned, &home()),
        Err(ArmCoordinatesError::Dimension { .. })
    ));
    let joints = ArmCoordinates::new(&model, &["q1", "q2"], &home()).unwrap();
    assert_eq!(
        joints
            .from_space_oriented(&[0.1, 0.2], &turned, &home())
            .unwrap(),
        joints.from_space(&[0.1, 0.2], &home()).unwrap()
    );
}
