//! Forward kinematics and Jacobian of the shipped Manfred (UR5 stand-in) URDF.

use nalgebra::{Matrix3, Vector3};

use super::{Rng, manfred, random_q};
use crate::Joints;

// UR5 (CB3 series 3) DH parameters, m.
const D1: f64 = 0.089159;
const A2: f64 = -0.425;
const A3: f64 = -0.39225;
const D4: f64 = 0.10915;
const D5: f64 = 0.09465;
const D6: f64 = 0.0823;

#[test]
fn zero_configuration_matches_the_ur5_dh_parameters() {
    // With every joint at zero the DH chain gives the flange at (a2 + a3, -(d4 + d6), d1 - d5)
    // in the DH base frame, with x6 = x0, y6 = z0, z6 = -y0. Manfred's base_link is the DH
    // base turned by pi about z, so x and y change sign.
    let pose = manfred().tool_pose(&Joints::zeros());
    let want = Vector3::new(-(A2 + A3), D4 + D6, D1 - D5);
    assert!((want - Vector3::new(0.81725, 0.19145, -0.005491)).norm() < 1e-12);
    let p = pose.translation.vector;
    assert!((p - want).norm() < 1e-12, "{p:?}");
    let r = pose.rotation.to_rotation_matrix().into_inner();
    let want_r = Matrix3::new(
        -1.0, 0.0, 0.0, //
        0.0, 0.0, 1.0, //
        0.0, 1.0, 0.0,
    );
    assert!((r - want_r).norm() < 1e-12, "{r}");
}

#[test]
fn dh_forward_kinematics_agrees_everywhere() {
    // The standard DH product, written out independently of the URDF.
    let dh = |q: &Joints| {
        let a = [0.0, A2, A3, 0.0, 0.0, 0.0];
        let d = [D1, 0.0, 0.0, D4, D5, D6];
        let alpha = [
            std::f64::consts::FRAC_PI_2,
            0.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
            0.0,
        ];
        let mut t = nalgebra::Matrix4::<f64>::identity();
        // base_link = DH base turned by pi about z.
        t[(0, 0)] = -1.0;
        t[(1, 1)] = -1.0;
        for i in 0..6 {
            let (st, ct) = q[i].sin_cos();
            let (sa, ca) = alpha[i].sin_cos();
            let step = nalgebra::Matrix4::new(
                ct,
                -st * ca,
                st * sa,
                a[i] * ct, //
                st,
                ct * ca,
                -ct * sa,
                a[i] * st, //
                0.0,
                sa,
                ca,
                d[i], //
                0.0,
                0.0,
                0.0,
                1.0,
            );
            t *= step;
        }
        t
    };
    let model = manfred();
    let mut rng = Rng::new(11);
    for _ in 0..100 {
        let q = random_q(&mut rng);
        let got = model.tool_pose(&q).to_homogeneous();
        let want = dh(&q);
        assert!((got - want).norm() < 1e-12, "q {q:?}\n{got}\n{want}");
    }
}

#[test]
fn home_points_the_tool_down_in_front() {
    let model = manfred();
    let home = super::home();
    let pose = model.tool_pose(&home);
    let z = pose.rotation * Vector3::z();
    assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12, "{z:?}");
    // Upper arm straight up (elbow at d1 - a2), forearm forward (-a3), wrist 2 a further d5
    // forward, the tool d6 down; y is the shoulder-to-wrist offset d4.
    let p = pose.translation.vector;
    assert!(
        (p - Vector3::new(-A3 + D5, D4, D1 - A2 - D6)).norm() < 1e-12,
        "{p:?}"
    );
}

#[test]
fn jacobian_matches_finite_differences() {
    let model = manfred();
    let mut rng = Rng::new(12);
    let h = 1e-6;
    for _ in 0..20 {
        let q = random_q(&mut rng);
        let jac = model.jacobian(&q);
        let pose = model.tool_pose(&q);
        for i in 0..6 {
            let mut qp = q;
            qp[i] += h;
            let mut qm = q;
            qm[i] -= h;
            let dp = (model.tool_position(&qp) - model.tool_position(&qm)) / (2.0 * h);
            let rp = model.tool_pose(&qp).rotation;
            let rm = model.tool_pose(&qm).rotation;
            let w = (rp * rm.inverse()).scaled_axis() / (2.0 * h);
            for k in 0..3 {
                assert!(
                    (jac[(k, i)] - dp[k]).abs() < 1e-8,
                    "linear {k},{i}: {} vs {}",
                    jac[(k, i)],
                    dp[k]
                );
                assert!((jac[(k + 3, i)] - w[k]).abs() < 1e-8, "angular {k},{i}");
            }
        }
        let _ = pose;
    }
}

#[test]
fn the_dynamics_kinematics_agree_with_k() {
    // Two readings of the same URDF: `k`'s chain and the dynamics model's own frames.
    let model = manfred();
    let mut rng = Rng::new(13);
    for _ in 0..100 {
        let q = random_q(&mut rng);
        let a = model.tool_pose(&q).to_homogeneous();
        let b = model.dynamics().tool_pose(&q).to_homogeneous();
        assert!((a - b).norm() < 1e-12, "{a}\n{b}");
        let ja = model.jacobian(&q);
        let jb = model.dynamics().tool_jacobian(&q);
        assert!((ja - jb).norm() < 1e-12, "{ja}\n{jb}");
    }
}

#[test]
fn the_tool_frame_is_the_wrist_3_frame() {
    // flange (x out) then tool0 (z out) must bring us back to wrist_3_link's axes.
    let d = manfred().description().tool;
    assert!(d.translation.vector.norm() < 1e-15);
    assert!(d.rotation.angle() < 1e-12, "{d:?}");
}

#[test]
fn kinematics_is_shareable_between_threads() {
    let model = std::sync::Arc::new(manfred());
    let mut rng = Rng::new(14);
    let qs: Vec<Joints> = (0..4).map(|_| random_q(&mut rng)).collect();
    let want: Vec<_> = qs.iter().map(|q| model.tool_pose(q)).collect();
    let handles: Vec<_> = qs
        .iter()
        .zip(&want)
        .map(|(q, w)| {
            let (m, q, w) = (model.clone(), *q, *w);
            std::thread::spawn(move || {
                for _ in 0..500 {
                    assert_eq!(m.tool_pose(&q), w);
                }
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
    // A clone has its own chain and answers the same.
    let copy = (*model).clone();
    assert_eq!(copy.tool_pose(&qs[0]), want[0]);
}
