//! What the drives do on their own when things go wrong: a silent master (0x1016 consumer
//! timeout) makes every drive run its fault reaction and stop the arm; a quick stop ramps
//! down and holds; a following error beyond 0x6065 for 0x6066 faults with EMCY 0x8611.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::time::Duration;

use arm_model::Joints;
use canopen::ObjectAddr;
use common::{CYCLE, Cmd, Rig, frames_of};

fn csp(q_set: &Joints, model: &arm_model::ArmModel, cw: u16) -> Vec<Cmd> {
    let g = model.dynamics().gravity_torques(q_set);
    (0..6)
        .map(|i| Cmd {
            cw,
            mode: 8,
            position: q_set[i],
            offset: g[i],
            ..Cmd::default()
        })
        .collect()
}

/// Enables all drives in CSP, then moves every joint at `v` rad/s for `d`; returns the last
/// target.
fn moving(rig: &mut Rig, v: f64, d: Duration) -> Joints {
    rig.enable_all(8);
    let q0 = *rig.sim.plant().q();
    let t0 = rig.now();
    let mut target = q0;
    rig.run_cycles(d, |t, _, m| {
        target = q0.add_scalar(v * (t - t0).as_secs_f64());
        csp(&target, m, 0x0F)
    });
    target
}

#[test]
fn silent_master_makes_every_drive_stop_the_arm() {
    let mut rig = Rig::new();
    rig.start_heartbeat(Duration::from_millis(50));
    let v = 0.5;
    moving(&mut rig, v, Duration::from_millis(300));
    // The host dies: no heartbeat, no SYNC, no RPDO.
    rig.stop_heartbeat();
    let last_beat = rig
        .trace
        .iter()
        .rev()
        .find(|(_, f)| f.id().raw() == 0x77F)
        .map(|(t, _)| *t);
    assert!(last_beat.is_none(), "the master's own beats are not echoed");
    let t_loss = rig.now();
    let q_loss = *rig.sim.plant().q();
    rig.run_for(Duration::from_millis(400));
    let timeout = rig.sim.config().master_timeout;
    for (i, n) in rig.nodes.clone().into_iter().enumerate() {
        let emcy = frames_of(&rig.trace, 0x80 + u16::from(n.get()));
        let hb: Vec<_> = emcy
            .iter()
            .filter(|(_, f)| f.data()[..2] == [0x30, 0x81])
            .collect();
        assert_eq!(hb.len(), 1, "{n}: one EMCY 0x8130");
        let at = hb[0].0 - t_loss;
        assert!(
            at <= timeout + Duration::from_millis(55),
            "{n}: EMCY {at:?} after the loss"
        );
        let d = rig.sim.snapshot().drives[i];
        assert_eq!(d.state, sim::PowerState::Fault, "{n}");
        assert_eq!(d.error_code, 0x8130, "{n}");
        assert_eq!(d.nmt, canopen::NmtState::PreOperational, "{n}: 0x1029 = 0");
    }
    // Read back over SDO as a new master would.
    let n = rig.nodes[0];
    assert_eq!(rig.read_u16(n, ObjectAddr::new(0x6041, 0)) & 0x4F, 0x08);
    assert_eq!(rig.read_u16(n, ObjectAddr::new(0x603F, 0)), 0x8130);
    // The arm stopped: within the consumer timeout at speed plus the 10 rad/s² ramp.
    let s = rig.sim.snapshot();
    assert_eq!(s.qd, Joints::zeros(), "braked");
    let budget = v * (timeout.as_secs_f64() + 0.055) + v * v / (2.0 * 10.0) + 0.01;
    let moved = (s.q - q_loss).amax();
    println!(
        "silent master: drives faulted, arm stopped {moved:.4} rad past the loss (budget {budget:.4})"
    );
    assert!(moved < budget, "moved {moved} rad");
}

#[test]
fn quick_stop_ramps_down_and_holds_with_option_6() {
    let mut rig = Rig::new();
    for n in rig.nodes.clone() {
        rig.download(n, ObjectAddr::new(0x605A, 0), &6i16.to_le_bytes())
            .unwrap();
    }
    let v = 1.0;
    let target = moving(&mut rig, v, Duration::from_millis(400));
    let q_stop = *rig.sim.plant().q();
    // The 100 ms ramp is running: quick stop active, target not reached (bit 10 clear).
    rig.run_cycles(Duration::from_millis(40), |_, _, m| csp(&target, m, 0x02));
    for (i, f) in rig.feedback.iter().enumerate() {
        assert_eq!(f.statusword & 0x046F, 0x0007, "joint {i} ramping");
    }
    rig.run_cycles(Duration::from_millis(560), |_, _, m| csp(&target, m, 0x02));
    let s = rig.sim.snapshot();
    for (i, d) in s.drives.iter().enumerate() {
        assert_eq!(d.state, sim::PowerState::QuickStopActive, "joint {i}");
        // Halted with option 6: CiA 402 sets bit 10, the "stop done" a master waits for.
        assert_eq!(
            rig.feedback[i].statusword & 0x046F,
            0x0407,
            "joint {i} halted"
        );
        assert!(s.qd[i].abs() < 5e-3, "joint {i} still at {} rad/s", s.qd[i]);
        // 10 rad/s² from 1 rad/s: 0.05 rad, plus the cycle it took to arrive.
        let travelled = s.q[i] - q_stop[i];
        assert!(
            travelled > 0.03 && travelled < 0.07,
            "joint {i} travelled {travelled}"
        );
    }
    assert!(
        s.motor_torque.amax() > 1.0,
        "holding under power, not braked"
    );
    // Holding: another 200 ms and it has not crept.
    rig.run_cycles(Duration::from_millis(200), |_, _, m| csp(&target, m, 0x02));
    let crept = (rig.sim.plant().q() - s.q).amax();
    assert!(crept < 5e-4, "crept {crept} rad while holding");
    // Enable operation brings it back (transition 16).
    let q_now = s.q;
    rig.run_cycles(CYCLE * 3, |_, _, m| csp(&q_now, m, 0x0F));
    assert!(rig.feedback.iter().all(|f| f.statusword & 0x6F == 0x27));
}

#[test]
fn following_error_faults_with_emcy_8611() {
    let mut rig = Rig::new();
    rig.enable_all(8);
    let q0 = *rig.sim.plant().q();
    let mut target = q0;
    target[2] += 0.3; // far beyond the 0.05 rad window
    let t0 = rig.now();
    let mut bit13_seen = false;
    rig.run_cycles(Duration::from_millis(700), |_, fb, m| {
        bit13_seen |= fb[2].statusword & 0x2000 != 0;
        csp(&target, m, 0x0F)
    });
    let n = rig.nodes[2];
    let emcy = frames_of(&rig.trace, 0x80 + u16::from(n.get()));
    assert_eq!(emcy.len(), 1, "{emcy:?}");
    assert_eq!(emcy[0].1.data()[..3], [0x11, 0x86, 0x21]);
    let at = emcy[0].0 - t0;
    // The error opens within the first cycles; 0x6066 = 20 ms later the drive faults.
    assert!(
        at > Duration::from_millis(20) && at < Duration::from_millis(80),
        "EMCY at {at:?}"
    );
    assert!(bit13_seen, "statusword bit 13 before the fault");
    assert_eq!(rig.feedback[2].statusword & 0x4F, 0x08, "fault");
    assert_eq!(rig.feedback[2].error, 0x8611, "0x603F in TPDO2");
    for i in [0, 1, 3, 4, 5] {
        assert_eq!(
            rig.feedback[i].statusword & 0x6F,
            0x27,
            "joint {i} unaffected"
        );
    }
    // Fault reset (edge) and the table again bring it back.
    for cw in [0x00u16, 0x80, 0x06, 0x07, 0x0F] {
        rig.run_cycles(CYCLE * 3, |_, fb, m| common::hold(fb, m, cw, 8));
    }
    assert_eq!(rig.feedback[2].statusword & 0x6F, 0x27);
    assert_eq!(rig.feedback[2].error, 0);
    let reset = frames_of(&rig.trace, 0x80 + u16::from(n.get()));
    assert_eq!(
        reset.last().unwrap().1.data()[..3],
        [0, 0, 0],
        "EMCY error reset"
    );
}

#[test]
fn bus_off_makes_driving_drives_fault_and_recovers() {
    let mut rig = Rig::new();
    rig.enable_all(8);
    rig.bus.set_bus_off(true);
    // The master cannot send either; the drives see the bus go off at their next step.
    for _ in 0..50 {
        rig.sim.step(&mut rig.bus.endpoint(), rig.now()).unwrap();
        rig.clock.advance(common::TICK);
    }
    let s = rig.sim.snapshot();
    for (i, d) in s.drives.iter().enumerate() {
        assert!(
            matches!(
                d.state,
                sim::PowerState::Fault | sim::PowerState::FaultReactionActive
            ),
            "joint {i}: {}",
            d.state
        );
        assert_eq!(d.error_code, 0x8100, "joint {i}");
    }
    assert!(s.stats.send_errors > 0);
    rig.bus.set_bus_off(false);
    let t0 = rig.now();
    rig.run_for(Duration::from_millis(60));
    let beats = rig
        .trace
        .iter()
        .filter(|(t, f)| *t >= t0 && (0x701..=0x706).contains(&f.id().raw()))
        .count();
    assert!(beats >= 12, "heartbeats after recovery: {beats}");
}
