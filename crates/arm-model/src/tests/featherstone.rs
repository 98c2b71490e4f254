//! Manfred's dynamics against the `featherstone` crate (f32) on random states.
//!
//! featherstone 0.1 is fed our parsed URDF parameters rather than the URDF: its URDF converter
//! puts the origin's rotation matrix where Plücker coordinates want its transpose, so any URDF
//! with a rotated joint origin (every UR-style arm) comes out as a different robot. In its own
//! terms a transform is (E, E r): E rotates parent coordinates into child coordinates, r is the
//! child origin in the parent. Its revolute joint uses the rotation matrix R(axis, angle) as E,
//! which is the child turned by -angle, while its motion subspace is +axis; so its joint angle
//! runs backwards and we pass -q (with qd and qdd as they are). The first test pins that
//! convention on a pendulum, so the comparison below does not rest on our reading of its code.

use featherstone::prelude::{
    ArticulatedBody, GenJoint, SpatialInertia, SpatialTransform, crba_mass_matrix,
    rnea_inverse_dynamics,
};
use nalgebra as na;

use super::{Rng, manfred, random_q};
use crate::{ChainDescription, Joints};

fn f32v(v: &na::Vector3<f64>) -> na::Vector3<f32> {
    v.map(|x| x as f32)
}

fn f32m(m: &na::Matrix3<f64>) -> na::Matrix3<f32> {
    m.map(|x| x as f32)
}

/// featherstone's model of a chain description.
fn featherstone_body(desc: &ChainDescription) -> ArticulatedBody {
    let mut body = ArticulatedBody::new();
    body.add_body(
        desc.root_link.clone(),
        -1,
        GenJoint::Fixed,
        SpatialInertia::zero(),
        SpatialTransform::identity(),
    );
    for (i, j) in desc.joints.iter().enumerate() {
        let r = j.origin.rotation.to_rotation_matrix().into_inner();
        let e = r.transpose();
        let tree = SpatialTransform::from_rotation_translation(
            f32m(&e),
            f32v(&(e * j.origin.translation.vector)),
        );
        let inertia = SpatialInertia::from_mass_inertia(
            j.body.mass as f32,
            f32v(&j.body.com),
            f32m(&j.body.inertia),
        );
        body.add_body(
            j.name.clone(),
            i as i32,
            GenJoint::Revolute {
                axis: f32v(&j.axis),
            },
            inertia,
            tree,
        );
    }
    body.set_gravity(na::Vector3::new(0.0, 0.0, -crate::dynamics::GRAVITY as f32));
    body
}

fn set_state(body: &mut ArticulatedBody, q: &[f64], qd: &[f64], qdd: &[f64]) {
    for i in 0..q.len() {
        body.q[i] = -q[i] as f32;
        body.qd[i] = qd[i] as f32;
        body.qdd[i] = qdd[i] as f32;
    }
}

#[test]
fn featherstone_revolute_angle_runs_backwards() {
    // A pendulum about z, 2 kg with its centre of mass at (0.5, 0.2, 0) in the link frame,
    // gravity -y: holding torque at angle q is m g (0.5 cos q - 0.2 sin q).
    let mut body = ArticulatedBody::new();
    body.add_body(
        "base",
        -1,
        GenJoint::Fixed,
        SpatialInertia::zero(),
        SpatialTransform::identity(),
    );
    let inertia = SpatialInertia::from_mass_inertia(
        2.0,
        na::Vector3::new(0.5, 0.2, 0.0),
        na::Matrix3::zeros(),
    );
    body.add_body(
        "link",
        0,
        GenJoint::Revolute {
            axis: na::Vector3::z(),
        },
        inertia,
        SpatialTransform::identity(),
    );
    body.set_gravity(na::Vector3::new(0.0, -9.81, 0.0));
    let q = 0.7f32;
    let hold = |q: f32| 2.0 * 9.81 * (0.5 * q.cos() - 0.2 * q.sin());
    body.q[0] = q;
    let tau = rnea_inverse_dynamics(&body).0[0];
    assert!(
        (tau - hold(-q)).abs() < 1e-4,
        "featherstone at +q holds like -q: {tau} vs {}",
        hold(-q)
    );
    assert!(
        (tau - hold(q)).abs() > 1.0,
        "and not like +q: {tau} vs {}",
        hold(q)
    );
}

#[test]
fn manfred_matches_featherstone() {
    let model = manfred();
    let desc = model.description();
    let mut body = featherstone_body(desc);
    let mut rng = Rng::new(31);
    let mut worst_tau = 0.0f64;
    let mut worst_m = 0.0f64;
    for _ in 0..100 {
        let q = random_q(&mut rng);
        let qd: Joints = rng.joints(-2.0, 2.0);
        let qdd: Joints = rng.joints(-5.0, 5.0);
        set_state(&mut body, q.as_slice(), qd.as_slice(), qdd.as_slice());
        let theirs = rnea_inverse_dynamics(&body).0;
        let ours = model.dynamics().inverse_dynamics(&q, &qd, &qdd);
        for i in 0..6 {
            // f32 carries ~7 digits; torques reach ~100 N m.
            let err = (ours[i] - f64::from(theirs[i])).abs();
            worst_tau = worst_tau.max(err);
            assert!(
                err < 2e-4 * (1.0 + ours[i].abs()),
                "tau[{i}] ours {} theirs {} at q {q:?}",
                ours[i],
                theirs[i]
            );
        }
        let m_theirs = crba_mass_matrix(&body);
        let m_ours = model.dynamics().mass_matrix(&q);
        for r in 0..6 {
            for c in 0..6 {
                let err = (m_ours[(r, c)] - f64::from(m_theirs[(r, c)])).abs();
                worst_m = worst_m.max(err);
                assert!(
                    err < 1e-5 * (1.0 + m_ours[(r, c)].abs()),
                    "M[{r},{c}] ours {} theirs {}",
                    m_ours[(r, c)],
                    m_theirs[(r, c)]
                );
            }
        }
    }
    // A sign or frame mistake would be off by whole newton-metres, not f32 rounding.
    assert!(worst_tau < 1e-3 && worst_m < 1e-4, "{worst_tau} {worst_m}");
    eprintln!(
        "featherstone agreement: |dtau| <= {worst_tau:.2e} N m, |dM| <= {worst_m:.2e} kg m^2"
    );
}
