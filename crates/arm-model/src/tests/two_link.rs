//! A planar two-link arm written here, with a point mass fixed at its tip and a rotated
//! inertial frame on link 1, against the textbook closed forms of g(q), M(q), C(q, qd) qd and
//! the tip position. Gravity is set along -y so the arm moves in the vertical XY plane.

use nalgebra::{Matrix2, Vector2, Vector3};

use super::Rng;
use crate::{ArmModel, JointVector};

const L1: f64 = 0.7;
const L2: f64 = 0.5;
const LC1: f64 = 0.3;
const LC2: f64 = 0.2;
const M1: f64 = 3.0;
const M2: f64 = 2.0;
const I1: f64 = 0.11; // about the centre of mass, about z (given as iyy of a frame rolled by pi/2)
const I2: f64 = 0.05;
const MT: f64 = 0.8; // the tip mass, on a fixed joint
const IT: f64 = 0.001;
const G: f64 = 9.81;

fn urdf() -> String {
    format!(
        r#"<robot name="two_link">
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3.2" upper="3.2" effort="100" velocity="3"/>
  </joint>
  <link name="l1">
    <inertial>
      <origin xyz="{LC1} 0 0" rpy="1.5707963267948966 0 0"/>
      <mass value="{M1}"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="{I1}" iyz="0" izz="0.1"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="{L1} 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3.2" upper="3.2" effort="100" velocity="3"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="{LC2} 0 0"/>
      <mass value="{M2}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.045" iyz="0" izz="{I2}"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="l2"/><child link="tip"/>
    <origin xyz="{L2} 0 0"/>
  </joint>
  <link name="tip">
    <inertial>
      <mass value="{MT}"/>
      <inertia ixx="{IT}" ixy="0" ixz="0" iyy="{IT}" iyz="0" izz="{IT}"/>
    </inertial>
  </link>
</robot>"#
    )
}

fn model() -> ArmModel<2> {
    let mut m = ArmModel::<2>::from_urdf_str(&urdf(), "two_link.urdf", "tip").unwrap();
    m.dynamics_mut()
        .set_gravity(Vector3::new(0.0, -G, 0.0))
        .unwrap();
    m
}

/// Link 2 with the tip mass merged in, by hand.
fn link2() -> (f64, f64, f64) {
    let m = M2 + MT;
    let lc = (M2 * LC2 + MT * L2) / m;
    let i = I2 + M2 * (LC2 - lc).powi(2) + IT + MT * (L2 - lc).powi(2);
    (m, lc, i)
}

fn closed_form_g(q: &Vector2<f64>) -> Vector2<f64> {
    let (m2, lc2, _) = link2();
    let c1 = q[0].cos();
    let c12 = (q[0] + q[1]).cos();
    Vector2::new(
        (M1 * LC1 + m2 * L1) * G * c1 + m2 * lc2 * G * c12,
        m2 * lc2 * G * c12,
    )
}

fn closed_form_m(q: &Vector2<f64>) -> Matrix2<f64> {
    let (m2, lc2, i2) = link2();
    let c2 = q[1].cos();
    let m11 = I1 + M1 * LC1 * LC1 + i2 + m2 * (L1 * L1 + lc2 * lc2 + 2.0 * L1 * lc2 * c2);
    let m12 = i2 + m2 * (lc2 * lc2 + L1 * lc2 * c2);
    let m22 = i2 + m2 * lc2 * lc2;
    Matrix2::new(m11, m12, m12, m22)
}

fn closed_form_c(q: &Vector2<f64>, qd: &Vector2<f64>) -> Vector2<f64> {
    let (m2, lc2, _) = link2();
    let h = m2 * L1 * lc2 * q[1].sin();
    Vector2::new(
        -h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]),
        h * qd[0] * qd[0],
    )
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

#[test]
fn gravity_matches_closed_form() {
    let model = model();
    let mut rng = Rng::new(1);
    for _ in 0..50 {
        let q: JointVector<2> = rng.joints(-3.0, 3.0);
        let g = model.dynamics().gravity_torques(&q);
        let want = closed_form_g(&q);
        for i in 0..2 {
            assert!(
                close(g[i], want[i], 1e-12),
                "q {q:?}: g {g:?} want {want:?}"
            );
        }
    }
    // Horizontal arm: the whole weight's moment about joint 1.
    let g = model.dynamics().gravity_torques(&JointVector::zeros());
    let (m2, lc2, _) = link2();
    assert!((g[0] - G * (M1 * LC1 + m2 * (L1 + lc2))).abs() < 1e-12);
    assert!((g[0] - 9.81 * (3.0 * 0.3 + 2.0 * 0.9 + 0.8 * 1.2)).abs() < 1e-12);
}

#[test]
fn mass_matrix_matches_closed_form() {
    let model = model();
    let mut rng = Rng::new(2);
    for _ in 0..50 {
        let q: JointVector<2> = rng.joints(-3.0, 3.0);
        let m = model.dynamics().mass_matrix(&q);
        let want = closed_form_m(&q);
        for (a, b) in m.iter().zip(want.iter()) {
            assert!(close(*a, *b, 1e-12), "q {q:?}: M {m} want {want}");
        }
    }
}

#[test]
fn inverse_dynamics_matches_closed_form() {
    let model = model();
    let mut rng = Rng::new(3);
    for _ in 0..50 {
        let q: JointVector<2> = rng.joints(-3.0, 3.0);
        let qd: JointVector<2> = rng.joints(-2.0, 2.0);
        let qdd: JointVector<2> = rng.joints(-5.0, 5.0);
        let tau = model.dynamics().inverse_dynamics(&q, &qd, &qdd);
        let want = closed_form_m(&q) * qdd + closed_form_c(&q, &qd) + closed_form_g(&q);
        for i in 0..2 {
            assert!(close(tau[i], want[i], 1e-12), "tau {tau:?} want {want:?}");
        }
        let c = model.dynamics().coriolis_torques(&q, &qd);
        let want_c = closed_form_c(&q, &qd);
        for i in 0..2 {
            assert!((c[i] - want_c[i]).abs() < 1e-12 * (1.0 + want_c[i].abs()));
        }
        let back = model.dynamics().forward_dynamics(&q, &qd, &tau).unwrap();
        assert!((back - qdd).norm() < 1e-10, "{back:?} vs {qdd:?}");
    }
}

#[test]
fn tip_position_matches_closed_form() {
    let model = model();
    let mut rng = Rng::new(4);
    for _ in 0..20 {
        let q: JointVector<2> = rng.joints(-3.0, 3.0);
        let p = model.tool_position(&q);
        let want = Vector3::new(
            L1 * q[0].cos() + L2 * (q[0] + q[1]).cos(),
            L1 * q[0].sin() + L2 * (q[0] + q[1]).sin(),
            0.0,
        );
        assert!((p - want).norm() < 1e-12, "{p:?} vs {want:?}");
        assert!((model.dynamics().tool_pose(&q).translation.vector - want).norm() < 1e-12);
    }
}

#[test]
fn payload_adds_its_weight_at_the_tip() {
    let mut model = model();
    let q = JointVector::<2>::new(0.4, -0.9);
    let bare = model.dynamics().gravity_torques(&q);
    model
        .dynamics_mut()
        .set_payload(Some(crate::Payload::point(1.5, Vector3::zeros())))
        .unwrap();
    let loaded = model.dynamics().gravity_torques(&q);
    let x1 = L1 * q[0].cos();
    let x12 = x1 + L2 * (q[0] + q[1]).cos();
    assert!((loaded[0] - bare[0] - 1.5 * G * x12).abs() < 1e-12);
    assert!((loaded[1] - bare[1] - 1.5 * G * (x12 - x1)).abs() < 1e-12);
    model.dynamics_mut().set_payload(None).unwrap();
    assert_eq!(model.dynamics().gravity_torques(&q), bare);
}
