//! The simulator's scripted hand (what `marcha sim --hand DEMO.csv` runs) against the driver
//! on the in-process bus: it takes hold when the driver enters teach mode, pulls the tool
//! along the demonstration, and lets go when the driver holds again. No vcan needed; the
//! watchdogs are loosened because both run on the wall clock of a shared machine, and this
//! test is about the hand, not timing.

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use arm_model::{ArmConfig, ArmModel};
use arm_stack::ArmStack;
use canopen::Clock;
use driver::{Arm, Phase, wait_until};
use nalgebra::Vector3;
use sim::{Demonstration, HandScript, HandStart, ScriptPhase};

#[test]
fn the_hand_takes_hold_in_teach_mode_pulls_and_lets_go_on_hold() {
    let config = ArmConfig::load(e2e::arm_config_path()).unwrap();
    let model = ArmModel::from_config(&config).unwrap();
    let ArmStack { arm, sim, clock } = ArmStack::embedded(&config, &model).unwrap();
    let handle = sim.unwrap();
    let wait = |what: &str, done: &dyn Fn(&driver::ArmState) -> bool| {
        wait_until(
            &arm,
            &*clock,
            Duration::from_secs(20),
            Duration::from_millis(2),
            what,
            |s| done(s),
        )
        .unwrap_or_else(|e| panic!("{e}"))
    };

    arm.bring_up().unwrap();
    wait("bring-up", &|s| s.phase == Phase::Disabled);
    driver::home_if_needed(
        &arm,
        &*clock,
        Duration::from_secs(30),
        Duration::from_millis(2),
    )
    .unwrap();
    arm.enable().unwrap();
    let held = wait("enable", &|s| s.phase == Phase::Holding);
    // The demonstration starts where the homed arm holds the tool (homing leaves it off
    // `home`): a hand that took hold elsewhere would yank the tool, and the teach mode's
    // tool-speed guard would stop the arm.
    let p0 = model.tool_position(&held.position);
    let p1 = p0 + Vector3::new(0.08, 0.0, -0.05);
    let demo = Demonstration::new(vec![0.0, 1.0], vec![p0, p1]).unwrap();
    handle
        .script_hand(HandScript::new(demo, HandStart::Teach))
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(
        handle.hand_script(),
        Some(ScriptPhase::Waiting),
        "not in hold mode"
    );

    arm.teach(driver::teach_params(&config)).unwrap();
    let t0 = clock.now();
    while clock.now() - t0 < Duration::from_secs(2) {
        arm.refresh_enabling().unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(
        handle.hand_script(),
        Some(ScriptPhase::Holding),
        "took hold in teach mode"
    );
    let moved = (handle.snapshot().tool_position - p0).norm();
    let to_end = (handle.snapshot().tool_position - p1).norm();
    println!(
        "hand script: the tool moved {:.1} mm, ends {:.1} mm from the demonstration's end",
        moved * 1e3,
        to_end * 1e3
    );
    assert!(
        to_end < 0.01,
        "the hand pulled the tool to the demonstration's end: {to_end} m off"
    );

    arm.hold().unwrap();
    wait("hold", &|s| s.phase == Phase::Holding);
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(
        handle.hand_script(),
        Some(ScriptPhase::Released),
        "let go on hold"
    );
    assert!(
        handle.snapshot().hand_target.is_none(),
        "the hand is off the arm"
    );
}
