//! The plant against the dynamics: a torque-free arm falls as M(q) qdd + C qd + g = 0
//! predicts (an RK4 reference and energy conservation, without friction), a braked arm with
//! one free joint swings with the period of its physical pendulum, and torque = g(q) keeps the
//! tool within 1 mm for 10 s.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::time::Duration;

use arm_model::Joints;
use common::{Cmd, Rig};
use nalgebra::{Cholesky, SMatrix};
use sim::SimConfig;

/// No friction, no stops, no software limits: the rigid body alone.
fn frictionless(c: &mut SimConfig) {
    c.friction_scale = 0.0;
    for j in &mut c.joints {
        j.stop_lower = -1e3;
        j.stop_upper = 1e3;
        j.position_min = -1e3;
        j.position_max = 1e3;
    }
}

/// Every drive in cyclic synchronous torque (mode 10) with zero torque, controlword `cw`.
fn cst(cw: u16) -> [Cmd; 6] {
    [Cmd {
        cw,
        mode: 10,
        ..Cmd::default()
    }; 6]
}

fn zero_torque(
    cw: u16,
) -> impl FnMut(Duration, &[common::Feedback], &arm_model::ArmModel) -> Vec<Cmd> {
    move |_, _, _| cst(cw).to_vec()
}

/// Brings all drives to operation enabled in CST with zero torque; returns when the first
/// cycle with the power stage on has been applied.
fn enable_torque_free(rig: &mut Rig) {
    rig.start_all();
    for cw in [0x06u16, 0x07] {
        rig.run_cycles(common::CYCLE * 2, zero_torque(cw));
    }
    // The enable command is applied at the next SYNC; from then on the arm is free.
    let enable = cst(0x0F);
    for _ in 0..2 {
        rig.cycle(&enable);
        rig.tick();
    }
    assert!(
        rig.sim
            .snapshot()
            .drives
            .iter()
            .all(|d| d.state == sim::PowerState::OperationEnabled)
    );
}

type State = (Joints, Joints);

fn rk4_reference(rig: &Rig, q0: Joints, h: f64, steps: usize) -> State {
    let dynamics = rig.sim.plant().dynamics().clone();
    let armature = *rig.sim.plant().armature();
    let acc = |q: &Joints, qd: &Joints| -> Joints {
        let mut m: SMatrix<f64, 6, 6> = dynamics.mass_matrix(q);
        for i in 0..6 {
            m[(i, i)] += armature[i];
        }
        Cholesky::new(m)
            .unwrap()
            .solve(&(-dynamics.bias_torques(q, qd)))
    };
    let (mut q, mut qd) = (q0, Joints::zeros());
    for _ in 0..steps {
        let k1 = (qd, acc(&q, &qd));
        let k2 = (
            qd + k1.1 * (h / 2.0),
            acc(&(q + k1.0 * (h / 2.0)), &(qd + k1.1 * (h / 2.0))),
        );
        let k3 = (
            qd + k2.1 * (h / 2.0),
            acc(&(q + k2.0 * (h / 2.0)), &(qd + k2.1 * (h / 2.0))),
        );
        let k4 = (qd + k3.1 * h, acc(&(q + k3.0 * h), &(qd + k3.1 * h)));
        q += (k1.0 + k2.0 * 2.0 + k3.0 * 2.0 + k4.0) * (h / 6.0);
        qd += (k1.1 + k2.1 * 2.0 + k3.1 * 2.0 + k4.1) * (h / 6.0);
    }
    (q, qd)
}

/// Lets the frictionless arm fall from `start` for `span` with the plant at `period`:
/// final state, worst energy error, largest kinetic energy, potential energy drop.
fn fall(start: Joints, period: Duration, span: Duration) -> (Rig, Joints, Joints, f64, f64, f64) {
    let mut rig = Rig::with(|c| {
        frictionless(c);
        c.start = start;
        c.physics_period = period;
    });
    enable_torque_free(&mut rig);
    let s0 = rig.sim.snapshot();
    assert_eq!(s0.qd, Joints::zeros(), "still braked until now");
    let e0 = s0.kinetic_energy + s0.potential_energy;
    let (mut worst, mut ke_max) = (0.0f64, 0.0f64);
    let end = s0.time + span;
    while rig.sim.time() < end {
        rig.cycle(&cst(0x0F));
        for _ in 0..4 {
            rig.tick();
            let s = rig.sim.snapshot();
            worst = worst.max((s.kinetic_energy + s.potential_energy - e0).abs());
            ke_max = ke_max.max(s.kinetic_energy);
        }
    }
    assert_eq!(rig.sim.time() - s0.time, span);
    let s1 = rig.sim.snapshot();
    let drop = s0.potential_energy - s1.potential_energy;
    (rig, s1.q, s1.qd, worst, ke_max, drop)
}

#[test]
fn torque_free_arm_falls_as_the_dynamics_predict() {
    let start = Joints::from_column_slice(&[0.3, -1.2, 0.8, -0.9, 1.2, 0.4]);
    let span = Duration::from_millis(500);
    let (rig, q1, qd1, worst, ke_max, drop) = fall(start, Duration::from_millis(1), span);
    assert!(
        drop > 10.0,
        "the arm fell: potential energy dropped {drop:.2} J"
    );
    assert!(
        worst < 0.01 * ke_max,
        "energy error {worst:.4} J against {ke_max:.2} J of kinetic energy"
    );
    // Against RK4 at 0.05 ms over the same span; the plant is first order, so a 4x smaller
    // period must bring it about 4x closer.
    let h = 5e-5;
    let (q_ref, qd_ref) = rk4_reference(&rig, start, h, (span.as_secs_f64() / h).round() as usize);
    let dq = (q1 - q_ref).amax();
    let dqd = (qd1 - qd_ref).amax();
    let (_, q4, _, worst4, _, _) = fall(start, Duration::from_micros(250), span);
    let dq4 = (q4 - q_ref).amax();
    println!(
        "after {span:?}: |q - q_rk4| = {dq:.2e} rad at 1 kHz, {dq4:.2e} rad at 4 kHz; |qd - qd_rk4| = {dqd:.2e} rad/s; energy error {worst:.2e} J (4 kHz: {worst4:.2e} J) of {ke_max:.1} J kinetic"
    );
    assert!(dq < 1e-2, "position off the RK4 reference by {dq:.2e} rad");
    assert!(
        dqd < 5e-2,
        "velocity off the RK4 reference by {dqd:.2e} rad/s"
    );
    assert!(
        dq4 < dq / 2.5,
        "not first-order convergent: {dq:.2e} -> {dq4:.2e} rad"
    );
}

#[test]
fn one_free_joint_swings_with_its_pendulum_period() {
    // Shoulder lift free, everything else braked: a physical pendulum about that axis.
    let (mut cfg, model) = common::config();
    frictionless(&mut cfg);
    let d = model.dynamics();
    let mut q = cfg.start;
    let g_at = |q2: f64| {
        let mut x = q;
        x[1] = q2;
        d.gravity_torques(&x)[1]
    };
    // g_2(th) = A cos th + B sin th; the motion obeys I th'' = -g_2(th).
    let (a, b) = (g_at(0.0), g_at(std::f64::consts::FRAC_PI_2));
    let mgd = a.hypot(b);
    let mut eq = (-a).atan2(b); // A cos + B sin = 0 and g' > 0
    let gp = |th: f64| -a * th.sin() + b * th.cos();
    if gp(eq) < 0.0 {
        eq += std::f64::consts::PI;
    }
    let eq =
        (eq + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    let amplitude = 0.05;
    q[1] = eq + amplitude;
    cfg.start = q;
    let inertia = d.mass_matrix(&q)[(1, 1)] + cfg.joints[1].armature;
    let t0 = 2.0 * std::f64::consts::PI * (inertia / mgd).sqrt();
    let expected = t0 * (1.0 + amplitude * amplitude / 16.0);

    let mut rig = Rig::with(|c| *c = cfg.clone());
    rig.start_all();
    let only_2 = |cw: u16| {
        move |_: Duration, _: &[common::Feedback], _: &arm_model::ArmModel| {
            (0..6)
                .map(|i| Cmd {
                    cw: if i == 1 { cw } else { 0 },
                    mode: 10,
                    ..Cmd::default()
                })
                .collect::<Vec<_>>()
        }
    };
    for cw in [0x06u16, 0x07, 0x0F] {
        rig.run_cycles(common::CYCLE * 2, only_2(cw));
    }
    // Zero crossings of q2 - eq, interpolated between ticks.
    let mut crossings = Vec::new();
    let mut prev = (rig.sim.time().as_secs_f64(), rig.sim.plant().q()[1] - eq);
    let end = rig.now() + Duration::from_secs_f64(3.5 * expected);
    while rig.now() < end {
        rig.run_cycles(common::CYCLE, only_2(0x0F));
        let s = rig.sim.snapshot();
        for (i, qi) in s.q.iter().enumerate() {
            if i != 1 {
                assert_eq!(*qi, cfg.start[i], "joint {i} is braked");
            }
        }
        let cur = (s.time.as_secs_f64(), s.q[1] - eq);
        if prev.1 * cur.1 < 0.0 {
            crossings.push(prev.0 + (cur.0 - prev.0) * prev.1 / (prev.1 - cur.1));
        }
        prev = cur;
    }
    assert!(crossings.len() >= 6, "{} crossings", crossings.len());
    let n = crossings.len() - 1;
    let period = 2.0 * (crossings[n] - crossings[0]) / n as f64;
    let err = (period - expected).abs() / expected;
    println!(
        "pendulum: I = {inertia:.4} kg m2, mgd = {mgd:.3} N m, period {period:.6} s, closed form {expected:.6} s, error {:.2e}",
        err
    );
    assert!(err < 2e-3, "period {period} s, closed form {expected} s");
}

#[test]
fn gravity_torque_holds_the_tool_within_a_millimetre_for_ten_seconds() {
    let mut rig = Rig::new();
    rig.enable_all(10);
    let p0 = rig.sim.tool_position();
    let mut worst = 0.0f64;
    for _ in 0..100 {
        rig.run_cycles(Duration::from_millis(100), |_, fb, m| {
            common::hold(fb, m, 0x0F, 10)
        });
        worst = worst.max((rig.sim.tool_position() - p0).norm());
    }
    println!(
        "tool drift over 10 s with torque = g(q): {:.3} mm",
        worst * 1e3
    );
    assert!(worst < 1e-3, "tool moved {:.3} mm", worst * 1e3);
    // And without the gravity torque it does not stay (the check can fail).
    rig.run_cycles(Duration::from_millis(300), zero_torque(0x0F));
    let fell = (rig.sim.tool_position() - p0).norm();
    assert!(
        fell > 0.01,
        "without g(q) the tool moved only {:.3} mm",
        fell * 1e3
    );
}

/// A raw snapshot (what the wall-clock runner publishes) completes to the snapshot of the
/// moment it was taken: on the falling arm with the hand on it, after a payload is put on and
/// after it is taken off again, and also when it is completed later, after the arm moved on.
#[test]
fn raw_snapshots_complete_to_the_snapshot_of_their_time() {
    use arm_model::Payload;
    use nalgebra::Vector3;
    use sim::Fault;

    let mut rig = Rig::with(frictionless);
    enable_torque_free(&mut rig);
    rig.sim.jog(Vector3::new(0.05, 0.0, 0.0));
    let mut kept = Vec::new();
    let mut energies = Vec::new();
    for tick in 0..120 {
        if tick % 4 == 0 {
            rig.cycle(&cst(0x0F));
        }
        match tick {
            40 => rig
                .sim
                .inject(Fault::Payload(Payload::point(
                    2.0,
                    Vector3::new(0.0, 0.0, 0.05),
                )))
                .unwrap(),
            80 => rig.sim.clear_faults().unwrap(),
            _ => {}
        }
        rig.tick();
        let now = rig.sim.snapshot();
        assert_eq!(rig.sim.raw_snapshot().complete(), now, "tick {tick}");
        energies.push(now.potential_energy);
        if tick % 20 == 10 {
            kept.push((rig.sim.raw_snapshot(), now));
        }
    }
    for (raw, then) in &kept {
        assert_eq!(raw.time(), then.time);
        assert_eq!(&raw.complete(), then);
    }
    // The payload was on from tick 40 to 80: it weighs in the potential energy.
    let step = |t: usize| energies[t] - energies[t - 1];
    assert!(step(40).abs() > 1.0 && step(80).abs() > 1.0);
    assert!(step(39).abs() < 0.1 && step(79).abs() < 0.1);
    assert!(kept[1].1.q != kept[0].1.q, "the arm moved");
}
