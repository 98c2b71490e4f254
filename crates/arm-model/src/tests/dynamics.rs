//! Properties of Manfred's dynamics that any correct rigid-body model has: M symmetric
//! positive definite and equal to RNEA's columns, g = grad V, kinetic energy = qd' M qd / 2,
//! forward and inverse dynamics inverse to each other, and energy bookkeeping along an
//! integrated motion.

use nalgebra::{SMatrix, Vector3};

use super::{Rng, manfred, random_q};
use crate::{Dynamics, Joints, Payload};

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let model = manfred();
    let mut rng = Rng::new(21);
    for _ in 0..200 {
        let q = random_q(&mut rng);
        let m = model.dynamics().mass_matrix(&q);
        assert!((m - m.transpose()).norm() < 1e-12 * m.norm());
        let eig = m.symmetric_eigenvalues();
        assert!(eig.min() > 1e-6, "q {q:?}: eigenvalues {eig:?}");
    }
}

#[test]
fn mass_matrix_equals_rnea_columns_and_energy() {
    let model = manfred();
    let mut d = model.dynamics().clone();
    d.set_gravity(Vector3::zeros()).unwrap();
    let mut rng = Rng::new(22);
    for _ in 0..50 {
        let q = random_q(&mut rng);
        let m = model.dynamics().mass_matrix(&q);
        let columns = SMatrix::<f64, 6, 6>::from_fn(|r, c| {
            d.inverse_dynamics(
                &q,
                &Joints::zeros(),
                &Joints::from_fn(|i, _| f64::from(u8::from(i == c))),
            )[r]
        });
        assert!((m - columns).norm() < 1e-12, "{m}\n{columns}");
        let qd: Joints = rng.joints(-2.0, 2.0);
        let t = model.dynamics().kinetic_energy(&q, &qd);
        assert!((t - 0.5 * qd.dot(&(m * qd))).abs() < 1e-12 * (1.0 + t));
    }
}

#[test]
fn gravity_torques_are_the_gradient_of_potential_energy() {
    let model = manfred();
    let dy = model.dynamics();
    let mut rng = Rng::new(23);
    let h = 1e-6;
    for _ in 0..30 {
        let q = random_q(&mut rng);
        let g = dy.gravity_torques(&q);
        let rnea = dy.inverse_dynamics(&q, &Joints::zeros(), &Joints::zeros());
        assert!((g - rnea).norm() < 1e-12);
        for i in 0..6 {
            let mut qp = q;
            qp[i] += h;
            let mut qm = q;
            qm[i] -= h;
            let dv = (dy.potential_energy(&qp) - dy.potential_energy(&qm)) / (2.0 * h);
            assert!(
                (g[i] - dv).abs() < 1e-7,
                "joint {i}: g {} vs dV/dq {dv}",
                g[i]
            );
        }
    }
    // Stretched out horizontally the shoulder lift carries the whole arm: tens of N m.
    let g0 = dy.gravity_torques(&Joints::zeros());
    assert!(g0[1].abs() > 50.0 && g0[1].abs() < 150.0, "{g0:?}");
    assert!(g0[0].abs() < 1e-12, "the pan axis is vertical: {g0:?}");
}

#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    let model = manfred();
    let mut rng = Rng::new(24);
    for _ in 0..100 {
        let q = random_q(&mut rng);
        let qd: Joints = rng.joints(-3.0, 3.0);
        let qdd: Joints = rng.joints(-10.0, 10.0);
        let tau = model.dynamics().inverse_dynamics(&q, &qd, &qdd);
        let back = model.dynamics().forward_dynamics(&q, &qd, &tau).unwrap();
        assert!(
            (back - qdd).norm() < 1e-8 * (1.0 + qdd.norm()),
            "{back:?} vs {qdd:?}"
        );
        let bias = model.dynamics().bias_torques(&q, &qd);
        let split =
            model.dynamics().coriolis_torques(&q, &qd) + model.dynamics().gravity_torques(&q);
        assert!((bias - split).norm() < 1e-10);
    }
}

/// RK4 on (q, qd, work done by tau).
fn rk4(d: &Dynamics<6>, q: &mut Joints, qd: &mut Joints, work: &mut f64, tau: &Joints, dt: f64) {
    let f = |q: &Joints, qd: &Joints| {
        let qdd = d.forward_dynamics(q, qd, tau).unwrap();
        (*qd, qdd, qd.dot(tau))
    };
    let (k1q, k1v, k1w) = f(q, qd);
    let (k2q, k2v, k2w) = f(&(*q + k1q * (dt / 2.0)), &(*qd + k1v * (dt / 2.0)));
    let (k3q, k3v, k3w) = f(&(*q + k2q * (dt / 2.0)), &(*qd + k2v * (dt / 2.0)));
    let (k4q, k4v, k4w) = f(&(*q + k3q * dt), &(*qd + k3v * dt));
    *q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
    *qd += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
    *work += (k1w + 2.0 * k2w + 2.0 * k3w + k4w) * (dt / 6.0);
}

#[test]
fn energy_is_conserved_when_passive_and_balanced_when_driven() {
    let mut model = manfred();
    // Heavier wrist load: slower wrist dynamics and a stronger test of the payload path.
    model
        .dynamics_mut()
        .set_payload(Some(Payload::point(1.0, Vector3::new(0.0, 0.0, 0.05))))
        .unwrap();
    let d = model.dynamics();
    let mut rng = Rng::new(25);
    for driven in [false, true] {
        let mut q = random_q(&mut rng);
        let mut qd: Joints = rng.joints(-1.0, 1.0);
        let tau = if driven {
            rng.joints(-5.0, 5.0)
        } else {
            Joints::zeros()
        };
        let e0 = d.kinetic_energy(&q, &qd) + d.potential_energy(&q);
        let mut work = 0.0;
        let dt = 5e-4;
        let mut moved = 0.0;
        for _ in 0..1000 {
            let before = q;
            rk4(d, &mut q, &mut qd, &mut work, &tau, dt);
            moved += (q - before).norm();
        }
        let e1 = d.kinetic_energy(&q, &qd) + d.potential_energy(&q);
        assert!(moved > 0.1, "the arm must actually move ({moved} rad)");
        let imbalance = (e1 - e0 - work).abs();
        assert!(
            imbalance < 1e-6 * (1.0 + e0.abs() + work.abs()),
            "driven {driven}: E0 {e0} E1 {e1} W {work}"
        );
        if driven {
            assert!(work.abs() > 0.1, "tau did work: {work}");
        }
    }
}

#[test]
fn payload_gravity_is_the_transposed_jacobian_of_its_weight() {
    let mut model = manfred();
    let mut rng = Rng::new(26);
    let q = random_q(&mut rng);
    let bare = model.dynamics().gravity_torques(&q);
    model
        .dynamics_mut()
        .set_payload(Some(Payload::point(2.0, Vector3::zeros())))
        .unwrap();
    let loaded = model.dynamics().gravity_torques(&q);
    let jac = model.jacobian(&q);
    let weight = Vector3::new(0.0, 0.0, 2.0 * crate::dynamics::GRAVITY);
    let want = jac.fixed_rows::<3>(0).transpose() * weight;
    assert!(
        (loaded - bare - want).norm() < 1e-10,
        "{:?} vs {want:?}",
        loaded - bare
    );
    assert!(
        (model.dynamics().moving_mass() - (3.7 + 8.393 + 2.33 + 1.219 + 1.219 + 0.1879 + 2.0))
            .abs()
            < 1e-9
    );
    // Bad payloads are refused and leave the model as it was.
    let err = model
        .dynamics_mut()
        .set_payload(Some(Payload::point(f64::NAN, Vector3::zeros())))
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "payload mass: must be finite and non-negative"
    );
    assert_eq!(model.dynamics().gravity_torques(&q), loaded);
}

#[test]
fn non_finite_state_is_an_error_not_a_panic() {
    let model = manfred();
    let mut q = Joints::zeros();
    q[2] = f64::NAN;
    assert!(
        model
            .dynamics()
            .forward_dynamics(&q, &Joints::zeros(), &Joints::zeros())
            .is_err()
    );
}
