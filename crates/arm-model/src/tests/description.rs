//! URDFs the model must refuse, each with the message that names what is wrong.

use crate::ArmModel;

const LINK: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

fn revolute(name: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>
           <origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>
           <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>"#
    )
}

fn link(name: &str) -> String {
    format!(r#"<link name="{name}">{LINK}</link>"#)
}

/// A one-joint arm `base -> a` plus `extra` elements.
fn robot(extra: &str) -> String {
    format!(
        r#"<robot name="r"><link name="base"/>{}{}{extra}</robot>"#,
        link("a"),
        revolute("j1", "base", "a")
    )
}

#[track_caller]
fn check(urdf: &str, tool: &str, expected: &str) {
    let err = ArmModel::<1>::from_urdf_str(urdf, "test.urdf", tool).unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("test.urdf: "), "{msg}");
    assert!(msg.contains(expected), "expected `{expected}` in: {msg}");
}

#[test]
fn a_one_joint_arm_loads() {
    let m = ArmModel::<1>::from_urdf_str(&robot(""), "test.urdf", "a").unwrap();
    assert_eq!(m.joint_names()[0], "j1");
    assert_eq!(m.limits()[0].upper, 1.0);
}

#[test]
fn broken_urdfs_name_the_problem() {
    check("<robot name=\"r\"><link", "a", "not a valid URDF");
    check(&robot(""), "nowhere", "tool link `nowhere` is not defined");
    check(&robot(&link("a")), "a", "link `a` is defined twice");
    check(
        &robot(&revolute("j1", "a", "b")),
        "a",
        "joint `j1` is defined twice",
    );
    check(
        &robot(&revolute("j2", "a", "ghost")),
        "a",
        "joint `j2` names child link `ghost`",
    );
    check(
        &robot(&format!("{}{}", link("b"), revolute("j2", "base", "a"))),
        "a",
        "link `a` is the child of two joints, `j1` and `j2`",
    );
    check(
        &robot(&link("loose")),
        "a",
        "several root links (base, loose)",
    );
    check(
        &robot(&format!(
            "{}{}",
            link("b"),
            revolute("j2", "a", "b").replace("revolute", "prismatic")
        )),
        "b",
        "joint `j2` is prismatic",
    );
    check(
        &robot(&format!(
            "{}{}",
            link("b"),
            revolute("j2", "a", "b").replace("</joint>", r#"<mimic joint="j1"/></joint>"#)
        )),
        "b",
        "joint `j2` mimics `j1`",
    );
    check(
        &robot(&format!(
            "{}{}",
            link("finger"),
            revolute("finger_joint", "base", "finger")
        )),
        "a",
        "joint `finger_joint` moves a branch off the chain from `base` to `a`",
    );
    check(
        &robot(""),
        "base",
        "no moving joint between the root `base` and the tool `base`",
    );
    check(
        &robot("").replace(r#"lower="-1" upper="1""#, r#"lower="1" upper="-1""#),
        "a",
        "joint `j1`: limit lower = 1: must be below limit upper",
    );
    // The bound at fault is named with its own value, whichever of the two it is.
    check(
        &robot("").replace(r#"upper="1""#, r#"upper="inf""#),
        "a",
        "joint `j1`: limit upper = inf: must be finite",
    );
    check(
        &robot("").replace(r#"lower="-1""#, r#"lower="NaN""#),
        "a",
        "joint `j1`: limit lower = NaN: must be finite",
    );
    check(
        &robot("").replace(r#"velocity="1""#, r#"velocity="0""#),
        "a",
        "limit velocity = 0: must be positive",
    );
    check(
        &robot("").replace(r#"axis xyz="0 0 1""#, r#"axis xyz="0 0 0""#),
        "a",
        "joint `j1`: axis norm = 0",
    );
    check(
        &robot("").replace(r#"<mass value="1"/>"#, r#"<mass value="-2"/>"#),
        "a",
        "link `a`: inertial mass: -2 is not a non-negative mass",
    );
    check(
        &robot("").replace(r#"izz="0.01""#, r#"izz="0.05""#),
        "a",
        "link `a`: inertial inertia: principal moments",
    );
    // A joint that moves nothing makes M(q) singular.
    check(
        &robot("").replace(LINK, ""),
        "a",
        "joint `j1`: inertia moved about the axis = 0",
    );
}

#[test]
fn the_joint_count_must_match() {
    let err = ArmModel::<6>::from_urdf_str(&robot(""), "test.urdf", "a").unwrap_err();
    assert_eq!(
        err.to_string(),
        "test.urdf: the chain to `a` has 1 moving joints, the model expects 6"
    );
}

#[test]
fn fixed_links_off_the_chain_are_merged() {
    // A 1 kg sensor bolted 0.2 m out on link `a` (off the chain to the tool) must weigh on j1.
    let sensor = r#"<link name="sensor"><inertial><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
        <joint name="bolt" type="fixed"><parent link="a"/><child link="sensor"/><origin xyz="0.2 0 0"/></joint>
        <link name="tool"/><joint name="flange" type="fixed"><parent link="a"/><child link="tool"/><origin xyz="0 0 0.1"/></joint>"#;
    let mut with = ArmModel::<1>::from_urdf_str(&robot(sensor), "test.urdf", "tool").unwrap();
    let mut without = ArmModel::<1>::from_urdf_str(&robot(""), "test.urdf", "a").unwrap();
    // Joint axis z; gravity along -x makes the sensor's offset along x irrelevant and y count:
    // use -y gravity so the lever arm is the x offset.
    for m in [&mut with, &mut without] {
        m.dynamics_mut()
            .set_gravity(nalgebra::Vector3::new(0.0, -9.81, 0.0))
            .unwrap();
    }
    let q = crate::JointVector::<1>::zeros();
    let diff = with.dynamics().gravity_torques(&q)[0] - without.dynamics().gravity_torques(&q)[0];
    assert!((diff - 9.81 * 0.2).abs() < 1e-12, "{diff}");
    // The tool sits 0.1 m above a's origin, which is 0.1 m out along x from the base.
    let p = with.tool_position(&q);
    assert!(
        (p - nalgebra::Vector3::new(0.1, 0.0, 0.1)).norm() < 1e-12,
        "{p:?}"
    );
}

#[test]
fn inertial_frames_are_rotated_as_urdf_rpy_says() {
    // A thin rod along the inertial frame's y axis (moment I about any perpendicular axis, 0
    // about its own), turned by rpy = (r, p, y), i.e. R = Rz(y) Ry(p) Rx(r). Written out by
    // hand, the rod lies along u = (cy sp sr - sy cr, sy sp sr + cy cr, cp sr) in the link
    // frame, and the joint about the unit axis a feels I (1 - (a.u)^2).
    let (r, p, y, moment) = (0.3f64, 0.5f64, 0.7f64, 0.2);
    let urdf = format!(
        r#"<robot name="rod"><link name="base"/>
        <joint name="j" type="revolute"><parent link="base"/><child link="rod"/>
          <axis xyz="1 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
        <link name="rod"><inertial><origin xyz="0 0 0" rpy="{r} {p} {y}"/><mass value="1"/>
          <inertia ixx="{moment}" ixy="0" ixz="0" iyy="0" iyz="0" izz="{moment}"/></inertial></link>
        </robot>"#
    );
    let model = ArmModel::<1>::from_urdf_str(&urdf, "rod.urdf", "rod").unwrap();
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    let u = nalgebra::Vector3::new(cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr);
    let a = nalgebra::Vector3::new(1.0, 1.0, 0.0).normalize();
    let want = moment * (1.0 - a.dot(&u).powi(2));
    let m = model
        .dynamics()
        .mass_matrix(&crate::JointVector::<1>::zeros())[(0, 0)];
    assert!((m - want).abs() < 1e-14, "{m} vs {want}");
}

/// A two-joint arm `base -> a -> b`.
fn two_joints() -> String {
    format!(
        r#"<robot name="r"><link name="base"/>{}{}{}{}</robot>"#,
        link("a"),
        link("b"),
        revolute("j1", "base", "a"),
        revolute("j2", "a", "b")
    )
}

#[test]
fn kinematics_refuses_a_description_whose_joint_order_is_not_ks() {
    use crate::description::{ChainDescription, UrdfError};
    use crate::kin::Kinematics;

    let desc = ChainDescription::from_str(&two_joints(), "test.urdf", "b").unwrap();
    assert!(Kinematics::<2>::new(&desc).is_ok());
    // Same count, another order: not a DOF mismatch, and the message names both orders.
    let mut swapped = desc.clone();
    swapped.joints.swap(0, 1);
    let err = Kinematics::<2>::new(&swapped).unwrap_err();
    assert!(
        matches!(&err, UrdfError::JointOrder { index: 0, expected, found, .. }
            if expected == &["j2", "j1"] && found == &["j1", "j2"]),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        "test.urdf: the chain to `b`: `k` orders its moving joints [j1, j2], the description \
         [j2, j1] (they differ from joint 0 on)"
    );
    // A different count is still reported as one, with the count found.
    let err = Kinematics::<3>::new(&desc).unwrap_err();
    assert!(
        matches!(
            err,
            UrdfError::DofMismatch {
                expected: 3,
                found: 2,
                ..
            }
        ),
        "{err:?}"
    );
}
