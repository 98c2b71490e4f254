//! Homing mode (0x6060 = 6) and the incremental encoder's reference: an incremental drive
//! reports positions from where it powered up until it has homed; method 34 moves the joint
//! to its index mark, after which 0x6064 is the joint's true position; method 37 takes the
//! current position as home; an unsupported method reports a homing error (bit 13).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::time::Duration;

use canopen::ObjectAddr;
use canopen::cia402::obj;
use common::{CYCLE, Cmd, Rig, hold};

const HOMING: i8 = 6;
const CSP: i8 = 8;
const ENABLED: u16 = 0x0F;
const START: u16 = 0x1F;
const ATTAINED: u16 = 1 << 12;
const ERROR: u16 = 1 << 13;
const REACHED: u16 = 1 << 10;

/// Joint 1 (the vertical pan axis) incremental, the others absolute, all enabled in CSP.
fn rig() -> Rig {
    let mut r = Rig::with(|c| {
        c.joints[0].encoder = arm_model::Encoder::Incremental;
    });
    r.enable_all(CSP);
    r
}

/// Cycles with joint 1 in homing mode under controlword `cw`, the others holding.
fn home_joint_1(r: &mut Rig, d: Duration, cw: u16) {
    r.run_cycles(d, |_, fb, m| {
        let mut cmds = hold(fb, m, ENABLED, CSP);
        cmds[0] = Cmd {
            cw,
            mode: HOMING,
            ..cmds[0]
        };
        cmds
    });
}

fn true_q1(r: &Rig) -> f64 {
    r.sim.snapshot().q[0]
}

fn write_method(r: &mut Rig, method: i8) {
    let node = r.nodes[0];
    r.download(node, obj::HOMING_METHOD, &[method as u8])
        .unwrap();
}

#[test]
fn an_incremental_drive_reports_from_its_power_up_position_until_it_has_homed_to_its_mark() {
    let mut r = rig();
    let start = true_q1(&r);
    let resolution = 1.0 / r.scales[0].increments_per_rad();
    // Power-up: 0x6064 counts from here, wherever the joint is.
    assert!(r.feedback[0].position.abs() <= resolution);
    assert!(!r.sim.drives()[0].homed());
    // Joint 2 (absolute) reports its true position.
    assert!((r.feedback[1].position - r.sim.snapshot().q[1]).abs() <= resolution);
    // The description's homing settings, as the driver writes them at bring-up.
    let (config, _) = sim::SimConfig::load(common::CONFIG).unwrap();
    let mark = config.joints[0].index_angle;
    assert!(mark > start + 0.04, "the mark lies above the start pose");
    let s = r.scales[0];
    let node = r.nodes[0];
    write_method(&mut r, 34);
    r.download(
        node,
        obj::HOMING_SPEED_ZERO,
        &s.speed_limit_to_drive(0.1).to_le_bytes(),
    )
    .unwrap();
    r.download(
        node,
        obj::HOMING_ACCELERATION,
        &s.acceleration_to_drive(1.0).to_le_bytes(),
    )
    .unwrap();
    r.download(
        node,
        obj::HOME_OFFSET,
        &s.position_to_drive(mark).to_le_bytes(),
    )
    .unwrap();
    // In homing mode, before the start: "not started" (bit 10 alone).
    home_joint_1(&mut r, CYCLE * 5, ENABLED);
    let sw = r.feedback[0].statusword;
    assert_eq!(sw & (REACHED | ATTAINED | ERROR), REACHED, "{sw:#06x}");
    assert_eq!(r.feedback[0].mode, HOMING);
    // Started: in progress (none of the three bits) while it moves up to the mark.
    home_joint_1(&mut r, CYCLE * 25, START);
    let sw = r.feedback[0].statusword;
    assert_eq!(sw & (REACHED | ATTAINED | ERROR), 0, "{sw:#06x}");
    assert!(true_q1(&r) > start + 0.001, "the joint moves positive");
    assert!(true_q1(&r) < mark);
    let mut waited = Duration::ZERO;
    while r.feedback[0].statusword & ATTAINED == 0 {
        home_joint_1(&mut r, CYCLE * 5, START);
        waited += CYCLE * 5;
        assert!(waited < Duration::from_secs(3), "homing never attained");
    }
    home_joint_1(&mut r, CYCLE * 3, START);
    let sw = r.feedback[0].statusword;
    assert_eq!(
        sw & (REACHED | ATTAINED | ERROR),
        REACHED | ATTAINED,
        "{sw:#06x}"
    );
    assert!(r.sim.drives()[0].homed());
    // It stopped just past the mark (v² / 2a = 5 mrad at 0.1 rad/s and 1 rad/s²) and now
    // reports the true position.
    let q = true_q1(&r);
    assert!(q > mark && q < mark + 0.01, "stopped at {q}, mark {mark}");
    assert!(
        (r.feedback[0].position - q).abs() <= 2.0 * resolution,
        "{} vs {q}",
        r.feedback[0].position
    );
    // Back in CSP the reference stays.
    r.run_cycles(CYCLE * 10, |_, fb, m| hold(fb, m, ENABLED, CSP));
    assert!((r.feedback[0].position - true_q1(&r)).abs() <= 2.0 * resolution);
}

#[test]
fn method_37_takes_the_current_position_as_the_home_offset() {
    let mut r = rig();
    let node = r.nodes[0];
    let s = r.scales[0];
    write_method(&mut r, 37);
    r.download(
        node,
        obj::HOME_OFFSET,
        &s.position_to_drive(0.25).to_le_bytes(),
    )
    .unwrap();
    let before = true_q1(&r);
    home_joint_1(&mut r, CYCLE * 3, ENABLED);
    home_joint_1(&mut r, CYCLE * 5, START);
    let sw = r.feedback[0].statusword;
    assert_eq!(
        sw & (REACHED | ATTAINED | ERROR),
        REACHED | ATTAINED,
        "{sw:#06x}"
    );
    // Here is 0.25 rad now, wherever the joint really is; it did not move.
    assert!(
        (r.feedback[0].position - 0.25).abs() < 1e-3,
        "{}",
        r.feedback[0].position
    );
    assert!((true_q1(&r) - before).abs() < 1e-3);
    assert!(r.sim.drives()[0].homed());
}

#[test]
fn an_unsupported_method_is_a_homing_error_and_the_joint_stays_unreferenced() {
    let mut r = rig();
    write_method(&mut r, 1);
    home_joint_1(&mut r, CYCLE * 3, ENABLED);
    home_joint_1(&mut r, CYCLE * 5, START);
    let sw = r.feedback[0].statusword;
    assert_eq!(sw & (ATTAINED | ERROR), ERROR, "{sw:#06x}");
    assert!(!r.sim.drives()[0].homed());
    // Unreferenced: still counting from power-up.
    assert!(r.feedback[0].position.abs() < 1e-3);
}

#[test]
fn the_homing_objects_are_in_the_dictionary_and_the_eds() {
    let (config, _) = common::config();
    let text = sim::eds_text(&config, 0).unwrap();
    for index in ["[607C]", "[6098]", "[6099]", "[6099sub2]", "[609A]"] {
        assert!(text.contains(index), "{index} missing from the EDS");
    }
    let mut r = Rig::new();
    let node = r.nodes[0];
    let supported = r.read_u32(node, obj::SUPPORTED_MODES);
    assert_ne!(
        supported & (1 << 5),
        0,
        "0x6502 says homing: {supported:#x}"
    );
    let method = r.upload(node, ObjectAddr::new(0x6098, 0)).unwrap();
    assert_eq!(method, [37]);
}
