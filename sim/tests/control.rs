//! The drives' loops as a master sees them: CSP steps and ramps tracked within stated
//! bounds (with g(q_set) fed forward in 0x60B2, as the driver's track mode does), CSV, the
//! software position limits clamping a CSP target, and the integrator's stability at the
//! stiffest gains.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::time::Duration;

use arm_model::Joints;
use common::{CYCLE, Cmd, Rig};
use nalgebra::SMatrix;

fn csp(q_set: &Joints, model: &arm_model::ArmModel) -> Vec<Cmd> {
    let g = model.dynamics().gravity_torques(q_set);
    (0..6)
        .map(|i| Cmd {
            cw: 0x0F,
            mode: 8,
            position: q_set[i],
            offset: g[i],
            ..Cmd::default()
        })
        .collect()
}

/// Steps the joints in `which` by `step` rad from rest: (overshoot as a fraction of the
/// step, time to settle within 5 %, worst coupling disturbance on the others, rad).
fn step_response(which: &[usize], step: f64) -> (f64, Duration, f64) {
    let mut rig = Rig::new();
    rig.enable_all(8);
    let q0 = *rig.sim.plant().q();
    let mut target = q0;
    for &i in which {
        target[i] += step;
    }
    let t0 = rig.now();
    let mut overshoot = 0.0f64;
    let mut coupling = 0.0f64;
    let mut settled_at = [None; 6];
    while rig.now() < t0 + Duration::from_millis(500) {
        rig.run_cycles(CYCLE, |_, _, m| csp(&target, m));
        let q = rig.sim.plant().q();
        for i in 0..6 {
            if !which.contains(&i) {
                coupling = coupling.max((q[i] - target[i]).abs());
                continue;
            }
            let e = (q[i] - target[i]) / step; // -1 at the start, 0 on target
            overshoot = overshoot.max(e);
            if e.abs() > 0.05 {
                settled_at[i] = None;
            } else if settled_at[i].is_none() {
                settled_at[i] = Some(rig.now() - t0);
            }
        }
        for (i, fb) in rig.feedback.iter().enumerate() {
            assert_eq!(fb.statusword & 0x6F, 0x27, "joint {i} still enabled");
            assert_eq!(fb.statusword & 0x2000, 0, "joint {i}: no following error");
        }
    }
    let settle = which.iter().map(|&i| settled_at[i].unwrap()).max().unwrap();
    (overshoot, settle, coupling)
}

#[test]
fn csp_step_of_each_joint_settles() {
    let step = 0.02; // rad, inside the 0.05 rad following error window
    for i in 0..6 {
        let (overshoot, settle, coupling) = step_response(&[i], step);
        println!(
            "CSP step of {step} rad on joint {i}: overshoot {:.1} %, settled to 5 % in {settle:?}, others moved <= {:.3} mrad",
            overshoot * 100.0,
            coupling * 1e3
        );
        assert!(
            overshoot < 0.20,
            "joint {i}: overshoot {:.1} %",
            overshoot * 100.0
        );
        assert!(
            settle < Duration::from_millis(300),
            "joint {i}: settled in {settle:?}"
        );
        assert!(
            coupling < 0.4 * step,
            "joint {i}: others moved {coupling} rad"
        );
    }
}

#[test]
fn csp_step_of_all_joints_together_stays_bounded() {
    // The drives are tuned one joint at a time; stepping all at once, the inertial coupling
    // through M(q) disturbs the light wrists, as on a real decentralised arm.
    let step = 0.02;
    let (overshoot, settle, _) = step_response(&[0, 1, 2, 3, 4, 5], step);
    println!(
        "CSP step of {step} rad on all joints: overshoot {:.1} %, settled to 5 % in {settle:?}",
        overshoot * 100.0
    );
    assert!(overshoot < 0.30, "overshoot {:.1} %", overshoot * 100.0);
    assert!(settle < Duration::from_millis(300), "settled in {settle:?}");
}

#[test]
fn csp_ramp_is_tracked_within_a_milliradian() {
    let mut rig = Rig::new();
    rig.enable_all(8);
    let q0 = *rig.sim.plant().q();
    let v = 0.5; // rad/s on every joint
    let t0 = rig.now();
    let mut worst_lag = 0.0f64;
    let mut worst_fe = 0.0f64;
    let ramp = Duration::from_secs(1);
    let mut target = q0;
    while rig.now() < t0 + ramp {
        let t = (rig.now() - t0).as_secs_f64();
        target = q0.add_scalar(v * t);
        rig.run_cycles(CYCLE, |_, _, m| csp(&target, m));
        let elapsed = rig.now() - t0;
        if elapsed > Duration::from_millis(250) {
            // The drive interpolates each target over one cycle (0x60C2): it follows the
            // targets one cycle late; measure against that delayed target.
            let t_late = (rig.now() - t0).as_secs_f64() - 2.0 * CYCLE.as_secs_f64();
            let expected = q0.add_scalar(v * t_late);
            let q = rig.sim.plant().q();
            worst_lag = worst_lag.max((q - expected).amax());
            for i in 0..6 {
                let d = rig.sim.drives()[i].demand();
                worst_fe = worst_fe.max((d - q[i]).abs());
            }
        }
    }
    println!(
        "CSP ramp at {v} rad/s: |q - target(t - 2 T)| <= {:.3} mrad, following error <= {:.3} mrad",
        worst_lag * 1e3,
        worst_fe * 1e3
    );
    assert!(worst_lag < 1e-3, "lag {:.3} mrad", worst_lag * 1e3);
    assert!(
        worst_fe < 1e-3,
        "following error {:.3} mrad",
        worst_fe * 1e3
    );
    assert!((rig.sim.plant().q() - target).amax() < 2.0 * v * CYCLE.as_secs_f64() + 1e-3);
}

#[test]
fn csv_follows_a_velocity() {
    let mut rig = Rig::new();
    rig.enable_all(9);
    let v = -0.3;
    let q0 = *rig.sim.plant().q();
    let t0 = rig.now();
    rig.run_cycles(Duration::from_millis(600), |_, fb, m| {
        let q = Joints::from_fn(|i, _| fb[i].position);
        let g = m.dynamics().gravity_torques(&q);
        (0..6)
            .map(|i| Cmd {
                cw: 0x0F,
                mode: 9,
                velocity: v,
                offset: g[i],
                ..Cmd::default()
            })
            .collect()
    });
    let dt = (rig.now() - t0).as_secs_f64();
    let qd = rig.sim.plant().qd();
    let moved = rig.sim.plant().q() - q0;
    for i in 0..6 {
        assert!((qd[i] - v).abs() < 0.01, "joint {i} at {} rad/s", qd[i]);
        // It started one cycle late; after that it integrates the commanded speed.
        assert!(
            (moved[i] - v * dt).abs() < 0.02,
            "joint {i} moved {} rad",
            moved[i]
        );
    }
}

#[test]
fn software_limit_clamps_a_csp_target() {
    let mut rig = Rig::new();
    rig.enable_all(8);
    let max = rig.sim.config().joints[0].position_max;
    let q0 = *rig.sim.plant().q();
    // Walk joint 1 towards and past its upper limit at 1 rad/s.
    let t0 = rig.now();
    let mut clamped_seen = false;
    rig.run_cycles(Duration::from_millis(3800), |t, fb, m| {
        let mut q = q0;
        q[0] = (q0[0] + (t - t0).as_secs_f64()).min(max + 0.3);
        clamped_seen |= fb[0].statusword & 0x0800 != 0;
        csp(&q, m)
    });
    let q = rig.sim.plant().q()[0];
    assert!(clamped_seen, "internal limit bit 11 while clamped");
    assert!((q - max).abs() < 1e-3, "joint stopped at {q}, limit {max}");
    assert_eq!(
        rig.feedback[0].statusword & 0x6F,
        0x27,
        "still enabled, not faulted"
    );
}

/// The plant step linearised about rest with the drive's PID in the loop, friction implicit
/// (its slope at rest in `visc`), the drive sampling q and qd at the start of the step:
/// z' = z - h q, (M + h D) qd' = M qd - h (kp q + kd qd - ki z'), q' = q + h qd'.
/// Returns the spectral radius of the map (q, qd, z) -> (q', qd', z').
fn spectral_radius(m: &SMatrix<f64, 6, 6>, gains: &[Joints; 3], visc: &Joints, h: f64) -> f64 {
    let [kp, ki, kd] = gains.map(|g| SMatrix::<f64, 6, 6>::from_diagonal(&g));
    let d = SMatrix::<f64, 6, 6>::from_diagonal(visc);
    let id = SMatrix::<f64, 6, 6>::identity();
    let minv = (m + d * h).try_inverse().unwrap();
    // qd' = v_q q + v_v qd + v_z z
    let v_q = -minv * (kp + ki * h) * h;
    let v_v = minv * (m - kd * h);
    let v_z = minv * ki * h;
    let mut a = SMatrix::<f64, 18, 18>::zeros();
    a.fixed_view_mut::<6, 6>(0, 0).copy_from(&(id + v_q * h));
    a.fixed_view_mut::<6, 6>(0, 6).copy_from(&(v_v * h));
    a.fixed_view_mut::<6, 6>(0, 12).copy_from(&(v_z * h));
    a.fixed_view_mut::<6, 6>(6, 0).copy_from(&v_q);
    a.fixed_view_mut::<6, 6>(6, 6).copy_from(&v_v);
    a.fixed_view_mut::<6, 6>(6, 12).copy_from(&v_z);
    a.fixed_view_mut::<6, 6>(12, 0).copy_from(&(-id * h));
    a.fixed_view_mut::<6, 6>(12, 12).copy_from(&id);
    a.complex_eigenvalues()
        .iter()
        .map(|c| c.norm())
        .fold(0.0, f64::max)
}

#[test]
fn integrator_is_stable_at_the_stiffest_gains() {
    let (config, model) = common::config();
    let h = config.physics_period.as_secs_f64();
    let kp = Joints::from_fn(|i, _| config.joints[i].gains.kp);
    let kd = Joints::from_fn(|i, _| config.joints[i].gains.kd);
    let ki = Joints::from_fn(|i, _| config.joints[i].gains.ki);
    let visc = Joints::from_fn(|i, _| {
        let j = &config.joints[i];
        j.viscous_friction + j.coulomb_friction / config.friction_smoothing
    });
    let armature = Joints::from_fn(|i, _| config.joints[i].armature);
    // Configurations spread over the workspace (a fixed pseudo-random walk).
    let mut worst = 0.0f64;
    let mut x = 0.37f64;
    for _ in 0..200 {
        let q = Joints::from_fn(|_, _| {
            x = (x * 97.0 + 0.123).fract();
            (x - 0.5) * 2.0 * std::f64::consts::PI
        });
        let mut m = model.dynamics().mass_matrix(&q);
        for i in 0..6 {
            m[(i, i)] += armature[i];
        }
        worst = worst.max(spectral_radius(&m, &[kp, ki, kd], &visc, h));
    }
    println!("largest spectral radius of the linearised 1 kHz step: {worst:.6}");
    assert!(worst < 1.0, "spectral radius {worst}");
    // The analysis can fail: gains 1000x stiffer (omega h about 3) are unstable.
    let q = config.start;
    let mut m = model.dynamics().mass_matrix(&q);
    for i in 0..6 {
        m[(i, i)] += armature[i];
    }
    assert!(spectral_radius(&m, &[kp * 1000.0, ki, kd * 30.0], &visc, h) > 1.0);
}
