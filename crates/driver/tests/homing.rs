//! `Home` on the CANopen controller against the simulated arm as shipped (incremental
//! encoders): `Enable` refused until every joint is referenced, naming them; homing (mode 6,
//! method 34 to each joint's index mark) then enable; the reported position equal to the
//! simulated arm's true one only after homing; a homing error and a timeout quick-stop naming
//! the joint; and the `Arm` conformance suite on this incremental arm.
#![allow(clippy::unwrap_used, clippy::panic)]

mod support;

use std::sync::Mutex;
use std::time::Duration;

use arm_interface::conformance;
use arm_model::{ArmConfig, Joints};
use canopen::Clock;
use driver::{
    Arm, ArmCommand, ArmError, ArmState, DriveState, JointSet, Phase, RequestId, StopReason,
};
use sim::{PowerState, SimConfig, Simulator};

type Rig = support::Rig<Simulator>;

fn rig_with(edit: impl FnOnce(&mut ArmConfig)) -> Rig {
    let mut config = support::shipped_config();
    edit(&mut config);
    Rig::build(config, |config, model, _| {
        Simulator::new(SimConfig::from_arm(config, model).unwrap(), model).unwrap()
    })
}

fn rig() -> Rig {
    rig_with(|_| {})
}

fn true_q(r: &Rig) -> Joints {
    *r.arm.plant().q()
}

#[test]
fn enable_is_refused_until_home_and_the_position_is_true_only_after_homing() {
    let mut r = rig();
    r.up();
    let s = *r.ctrl.state();
    assert_eq!(s.referenced, [false; 6]);
    // Unreferenced: the drives count from where the arm powered up, not where it is.
    let home = Joints::from_row_slice(&r.config.home);
    assert!((true_q(&r) - home).amax() < 1e-9);
    assert!(
        s.position.amax() < 1e-3,
        "counted from power-up: {}",
        s.position
    );
    assert!((s.position - true_q(&r)).amax() > 1.0);

    let id = r.ctrl.request(ArmCommand::Enable).unwrap();
    r.step();
    let refusal = r.ctrl.state().last_refusal.unwrap();
    assert_eq!(refusal.request, id);
    assert_eq!(refusal.joints, JointSet::where_flag(&[false; 6], false));
    assert_eq!(
        refusal.to_string(),
        "enable refused: q1, q2, q3, q4, q5, q6 not referenced: home them first"
    );
    assert_eq!(r.phase(), Phase::Disabled);

    r.request(ArmCommand::Home);
    r.step();
    assert!(
        matches!(r.phase(), Phase::BringingUp { step: "homing", .. }),
        "{}",
        r.phase()
    );
    // Enable while homing is refused.
    let id = r.ctrl.request(ArmCommand::Enable).unwrap();
    r.step();
    let refusal = r.ctrl.state().last_refusal.unwrap();
    assert_eq!(refusal.request, id);
    assert_eq!(refusal.why, "homing is in progress: wait for it to end");
    let n = r.home();
    // 0.05 rad to each mark at 0.1 rad/s: well under 2 s of arm time.
    assert!(n < 500, "{n} cycles");
    // Done only once every drive is disabled again.
    assert_eq!(r.ctrl.state().referenced, [true; 6]);
    assert_eq!(r.ctrl.state().drives, [DriveState::SwitchOnDisabled; 6]);
    r.steps(3);
    let resolution = 1.0 / r.config.joints[0].increments_per_rad;
    let err = r.ctrl.state().position - true_q(&r);
    assert!(
        err.amax() <= 2.0 * resolution,
        "driver vs sim after homing: {err}"
    );
    // Each joint went up to its mark, 0.05 rad above home, and stopped just past it.
    let moved = true_q(&r) - home;
    assert!(moved.iter().all(|&d| d > 0.05 && d < 0.06), "{moved}");

    r.request(ArmCommand::Enable);
    r.run_until(100, "enable", |r| r.phase() == Phase::Holding);
    // Home is refused while powered; a new bring-up forgets the reference.
    let id = r.ctrl.request(ArmCommand::Home).unwrap();
    r.step();
    let refusal = r.ctrl.state().last_refusal.unwrap();
    assert_eq!(
        (refusal.request, refusal.why),
        (id, "disable the arm first")
    );
    r.request(ArmCommand::Disable);
    r.steps(2);
    r.up();
    assert_eq!(r.ctrl.state().referenced, [false; 6]);
}

#[test]
fn a_homing_error_quick_stops_naming_the_joint() {
    // Method 1 (limit switch): the simulated drives have no switch and report a homing error.
    let mut r = rig_with(|c| {
        if let Some(h) = &mut c.joints[2].homing {
            h.method = 1;
        }
    });
    r.up();
    r.request(ArmCommand::Home);
    r.run_until(200, "stop", |r| r.stop_reason().is_some());
    r.assert_stopped(
        StopReason::Homing {
            joint: 2,
            cause: "the drive reported a homing error (statusword bit 13)",
        },
        "q3: homing failed: the drive reported a homing error (statusword bit 13)",
    );
    r.assert_quick_stop_within_two_cycles();
    assert!(!r.ctrl.state().referenced[2]);
}

#[test]
fn a_drive_that_never_attains_is_quick_stopped_at_the_timeout() {
    // q5's mark is 0.05 rad away at 0.1 rad/s: 0.2 s is too short.
    let mut r = rig_with(|c| {
        if let Some(h) = &mut c.joints[4].homing {
            h.timeout = Duration::from_millis(200);
        }
    });
    r.up();
    r.request(ArmCommand::Home);
    let started = r.clock.now();
    r.run_until(200, "stop", |r| r.stop_reason().is_some());
    let took = r.clock.now() - started;
    assert!(
        took >= Duration::from_millis(200) && took < Duration::from_millis(220),
        "{took:?}"
    );
    r.assert_stopped(
        StopReason::Homing {
            joint: 4,
            cause: "timed out: the drive did not report homing attained",
        },
        "q5: homing failed: timed out: the drive did not report homing attained",
    );
    r.steps(2);
    let states: Vec<PowerState> = r.arm.snapshot().drives.iter().map(|d| d.state).collect();
    assert!(
        states[4] == PowerState::QuickStopActive,
        "q5 quick-stopped: {states:?}"
    );
    assert_eq!(r.ctrl.state().referenced, [false; 6]);
    // Nothing referenced, nothing enabled.
    r.request(ArmCommand::FaultReset);
    r.run_until(200, "reset", |r| r.phase() == Phase::Disabled);
    let id = r.ctrl.request(ArmCommand::Enable).unwrap();
    r.step();
    assert!(r.ctrl.state().last_refusal.is_some_and(|f| f.request == id));
}

/// The controller and the simulated arm behind the `Arm` trait.
struct Looped {
    rig: Mutex<Rig>,
    period: Duration,
}

impl Arm for Looped {
    fn state(&self) -> ArmState {
        *self.rig.lock().unwrap().ctrl.state()
    }
    fn request(&self, command: ArmCommand) -> Result<RequestId, ArmError> {
        self.rig.lock().unwrap().ctrl.request(command)
    }
}

impl conformance::Rig for Looped {
    fn arm(&self) -> &dyn Arm {
        self
    }
    fn cycle(&mut self) {
        self.rig.lock().unwrap().step();
    }
    fn period(&self) -> Duration {
        self.period
    }
}

#[test]
fn the_controller_with_incremental_encoders_passes_the_arm_suite() {
    conformance::run_all(&mut || {
        let rig = rig();
        let period = rig.period;
        Box::new(Looped {
            rig: Mutex::new(rig),
            period,
        })
    })
    .unwrap();
}
