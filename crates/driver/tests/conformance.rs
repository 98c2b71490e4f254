//! The `Arm` suite of `arm_interface::conformance` on the CANopen controller, with six
//! scripted CiA 402 drives on an in-process bus, on simulated time.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod support;

use std::sync::Mutex;
use std::time::Duration;

use arm_interface::conformance::{self, Rig};
use driver::{Arm, ArmCommand, ArmError, ArmState, RequestId};
use support::scripted::ScriptedArm;

const HOME: [f64; 6] = [0.0, -1.2, 1.5, -1.9, -1.57, 0.3];

/// The controller behind the `Arm` trait: requests go to its queue, a cycle steps it and the
/// drives together.
struct Looped {
    rig: Mutex<support::Rig<ScriptedArm>>,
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

impl Rig for Looped {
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
fn the_controller_passes_the_arm_suite() {
    conformance::run_all(&mut || {
        let rig = support::Rig::build(support::config(), |_, _, period| {
            ScriptedArm::new(HOME, period)
        });
        let period = rig.period;
        Box::new(Looped {
            rig: Mutex::new(rig),
            period,
        })
    })
    .unwrap();
}
