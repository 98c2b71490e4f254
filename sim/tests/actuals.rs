//! The actual values in each drive's dictionary (what its TPDOs and SDO uploads report)
//! agree with the drive and the plant after every step, whatever happened since the last:
//! frames, NMT resets, a lost master, faults injected and cleared, the hand. The simulator
//! refreshes them only when something changed; this is what that must not break.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::time::Duration;

use arm_model::Payload;
use canopen::nmt::{NmtCommand, NmtTarget};
use canopen::{ObjectAddr, cia402::obj};
use common::{CYCLE, Rig, TICK, hold};
use nalgebra::Vector3;
use sim::Fault;

/// Every drive's actual-value entries against its state and the plant.
fn check(rig: &Rig, when: &str) {
    let sim = &rig.sim;
    let (q, qd) = (sim.plant().q(), sim.plant().qd());
    for (i, d) in sim.drives().iter().enumerate() {
        let od = d.dictionary();
        let s = sim.config().joints[i].scale;
        let at = format!("{when}, t = {:?}, joint {i}", rig.now());
        let i32_at = |a: ObjectAddr| od.get::<i32>(a).unwrap();
        let position = s.position_to_drive(q[i]);
        let demand = s.position_to_drive(d.demand());
        assert_eq!(i32_at(obj::POSITION_ACTUAL), position, "{at}");
        assert_eq!(
            i32_at(obj::VELOCITY_ACTUAL),
            s.position_to_drive(qd[i]),
            "{at}"
        );
        assert_eq!(i32_at(obj::POSITION_DEMAND), demand, "{at}");
        assert_eq!(
            i32_at(obj::FOLLOWING_ERROR_ACTUAL),
            demand.saturating_sub(position),
            "{at}"
        );
        assert_eq!(
            od.get::<i16>(obj::TORQUE_ACTUAL),
            Ok(s.torque_to_drive(d.torque_actual())),
            "{at}"
        );
        assert_eq!(od.get::<u16>(obj::ERROR_CODE), Ok(d.error_code()), "{at}");
        assert_eq!(od.get::<i8>(obj::MODES_DISPLAY), Ok(d.mode()), "{at}");
        assert_eq!(od.get::<u16>(obj::STATUSWORD), Ok(d.statusword()), "{at}");
    }
}

/// `cycles` master cycles holding the pose with controlword `cw` in `mode`, checking after
/// every millisecond.
fn cycles(rig: &mut Rig, n: usize, cw: u16, mode: i8, when: &str) {
    for _ in 0..n {
        let cmds = hold(&rig.feedback, &rig.model, cw, mode);
        rig.cycle(&cmds);
        for _ in 0..(CYCLE.as_millis() / TICK.as_millis()) {
            rig.tick();
            check(rig, when);
        }
    }
}

fn enable(rig: &mut Rig, mode: i8, when: &str) {
    for cw in [0x06u16, 0x07, 0x0F] {
        cycles(rig, 3, cw, mode, when);
    }
}

#[test]
fn actual_values_follow_the_drives_through_everything() {
    let mut rig = Rig::new();
    check(&rig, "booted");
    rig.start_heartbeat(Duration::from_millis(50));
    rig.nmt(NmtCommand::Start, NmtTarget::All);
    cycles(&mut rig, 2, 0x00, 10, "started");
    enable(&mut rig, 10, "enabling in CST");
    rig.sim.jog(Vector3::new(0.05, 0.0, 0.0));
    cycles(&mut rig, 25, 0x0F, 10, "teaching with the hand");
    rig.sim.release_hand();
    rig.sim
        .inject(Fault::Payload(Payload::point(
            1.5,
            Vector3::new(0.0, 0.0, 0.05),
        )))
        .unwrap();
    let dead = rig.nodes[2];
    rig.sim.inject(Fault::NodeDead(dead)).unwrap();
    // A step that integrates nothing still shows the dead node as it is now.
    rig.step_in_place();
    check(&rig, "killed, stepped in place");
    cycles(&mut rig, 10, 0x0F, 10, "one node dead");
    rig.sim.clear_faults().unwrap();
    cycles(&mut rig, 5, 0x00, 10, "revived");
    rig.nmt(NmtCommand::Start, NmtTarget::All);
    enable(&mut rig, 8, "enabling in CSP");
    cycles(&mut rig, 10, 0x0F, 8, "holding in CSP");
    rig.nmt(NmtCommand::ResetNode, NmtTarget::Node(rig.nodes[4]));
    cycles(&mut rig, 5, 0x0F, 8, "one node reset");
    rig.nmt(NmtCommand::Start, NmtTarget::All);
    cycles(&mut rig, 2, 0x0F, 8, "restarted");
    enable(&mut rig, 8, "enabling after the reset");
    // The master dies: every drive's consumer loses it (150 ms) and 0x6007 reacts.
    rig.stop_heartbeat();
    cycles(&mut rig, 60, 0x0F, 8, "master lost");
    let faulted = rig
        .sim
        .drives()
        .iter()
        .filter(|d| d.error_code() != 0)
        .count();
    assert_eq!(faulted, 6, "every drive reacted to the lost master");
    // The master comes back (the loss sent the nodes to pre-operational) and resets.
    rig.start_heartbeat(Duration::from_millis(50));
    rig.nmt(NmtCommand::Start, NmtTarget::All);
    cycles(&mut rig, 2, 0x0F, 8, "master back");
    cycles(&mut rig, 5, 0x80, 8, "fault reset");
    assert!(
        rig.sim.drives().iter().all(|d| d.error_code() == 0),
        "{:?}",
        rig.sim.drives()
    );
    enable(&mut rig, 10, "enabling after the fault");
}
