//! Test support shared by the integration tests: the arm's config, and the co-simulation
//! rig of the design note (the controller and a set of drives on one in-process bus, on
//! simulated time) that the scripted-drive tests and the simulator tests both step.

#![allow(dead_code, clippy::unwrap_used, clippy::panic)]

pub mod scripted;

use std::time::Duration;

use arm_model::{ArmConfig, ArmModel};
use canopen::{CanBus, Clock, InProcessBus, InProcessEndpoint, SimClock};
use driver::{
    ArmCommand, ArmError, BusState, Controller, ControllerOptions, Phase, RequestId, StopReason,
};
use sim::{PowerState, Simulator};

/// config/arm/manfred.toml as shipped: incremental encoders, unreferenced until `Home`.
pub fn shipped_config() -> ArmConfig {
    ArmConfig::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/arm/manfred.toml"
    ))
    .unwrap()
}

/// config/arm/manfred.toml with absolute encoders, the arm every test drives but those of
/// homing (`tests/homing.rs`): referenced from bring-up, so a test of anything else enables
/// at once. The homing settings stay (and are written at bring-up).
pub fn config() -> ArmConfig {
    let mut config = shipped_config();
    for j in &mut config.joints {
        j.encoder = arm_model::Encoder::Absolute;
    }
    config
}

/// The drives' end of a co-simulation: the scripted drives or the simulated arm.
pub trait Drives {
    /// Everything the drives do at `now`: the frames due, then their time-driven work.
    fn cycle(&mut self, bus: &mut dyn CanBus, now: Duration);
    /// Every live drive is in Quick Stop Active.
    fn all_quick_stopped(&self) -> bool;
}

impl Drives for scripted::ScriptedArm {
    fn cycle(&mut self, bus: &mut dyn CanBus, now: Duration) {
        self.step(bus, now);
    }

    fn all_quick_stopped(&self) -> bool {
        self.drives
            .iter()
            .filter(|d| !d.dead)
            .all(|d| d.state() == canopen::cia402::State::QuickStopActive)
    }
}

impl Drives for Simulator {
    fn cycle(&mut self, bus: &mut dyn CanBus, now: Duration) {
        self.step(bus, now).unwrap();
    }

    fn all_quick_stopped(&self) -> bool {
        self.snapshot()
            .drives
            .iter()
            .filter(|d| !d.dead)
            .all(|d| d.state == PowerState::QuickStopActive)
    }
}

/// The controller and the drives `arm` on one bus, stepped together on a [`SimClock`].
pub struct Rig<D> {
    pub clock: SimClock,
    pub bus: InProcessBus,
    pub master: InProcessEndpoint,
    pub drives_end: InProcessEndpoint,
    pub ctrl: Controller,
    pub arm: D,
    pub period: Duration,
    pub config: ArmConfig,
}

impl<D: Drives> Rig<D> {
    /// The controller for `config` with default options, and the drives `make` builds for
    /// that config, model and control period.
    pub fn build(
        config: ArmConfig,
        make: impl FnOnce(&ArmConfig, &ArmModel, Duration) -> D,
    ) -> Rig<D> {
        let model = ArmModel::from_config(&config).unwrap();
        let ctrl = Controller::new(&config, model.clone(), ControllerOptions::default()).unwrap();
        let period = ctrl.period();
        let arm = make(&config, &model, period);
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        let master = bus.endpoint();
        let drives_end = bus.endpoint();
        Rig {
            clock,
            bus,
            master,
            drives_end,
            ctrl,
            arm,
            period,
            config,
        }
    }

    /// One co-simulation cycle: the controller, then the drives, then time.
    pub fn step(&mut self) {
        let now = self.clock.now();
        self.ctrl.cycle(&mut self.master, now);
        self.arm.cycle(&mut self.drives_end, now);
        self.clock.advance(self.period);
    }

    pub fn steps(&mut self, n: usize) {
        for _ in 0..n {
            self.step();
        }
    }

    pub fn request(&mut self, c: ArmCommand) {
        self.ctrl.request(c).unwrap();
    }

    /// Steps until `done` holds after a cycle; returns the cycles taken.
    pub fn run_until(&mut self, max: usize, what: &str, done: impl Fn(&Rig<D>) -> bool) -> usize {
        for n in 1..=max {
            self.step();
            if done(self) {
                return n;
            }
        }
        panic!(
            "{what}: not after {max} cycles; phase {}, drives {:?}",
            self.phase(),
            self.ctrl.state().drives
        );
    }

    pub fn phase(&self) -> Phase {
        self.ctrl.state().phase
    }

    pub fn stop_reason(&self) -> Option<StopReason> {
        match self.phase() {
            Phase::QuickStopped { reason } => Some(reason),
            _ => None,
        }
    }

    /// Asserts the arm is quick-stopped for `reason`, and that the reason reads `text` (what
    /// the pendant and the log show).
    pub fn assert_stopped(&self, reason: StopReason, text: &str) {
        assert_eq!(self.stop_reason(), Some(reason));
        assert_eq!(reason.to_string(), text);
    }

    /// Bring-up to Disabled; returns the cycles taken.
    pub fn up(&mut self) -> usize {
        self.request(ArmCommand::BringUp);
        self.run_until(200, "bring-up", |r| r.phase() == Phase::Disabled)
    }

    /// `Home`, until every joint is referenced and the arm disabled again; returns the
    /// cycles taken (none when every joint is referenced already).
    pub fn home(&mut self) -> usize {
        if self.ctrl.state().referenced.iter().all(|&r| r) {
            return 0;
        }
        self.request(ArmCommand::Home);
        self.run_until(2000, "homing", |r| {
            r.phase() == Phase::Disabled && r.ctrl.state().referenced.iter().all(|&r| r)
        })
    }

    /// Bring-up, homing where a joint needs it, then enable to Holding; returns the cycles
    /// taken.
    pub fn holding(&mut self) -> usize {
        let up = self.up() + self.home();
        self.request(ArmCommand::Enable);
        up + self.run_until(100, "enable", |r| r.phase() == Phase::Holding)
    }

    /// After the cycle that detected a fault, every live drive must have applied the quick
    /// stop within two more cycles.
    pub fn assert_quick_stop_within_two_cycles(&mut self) {
        let n = self.run_until(2, "drives quick-stopped", |r| r.arm.all_quick_stopped());
        assert!(n <= 2);
    }
}

/// Asserts that `result` is `Enable` refused at the call because the bus is in `state`, with a
/// message that names the state (the controller, `CanopenArm` and `FakeArm` all refuse so).
pub fn assert_enable_refused_on(result: Result<RequestId, ArmError>, state: BusState) {
    let err = result.unwrap_err();
    assert!(
        matches!(err, ArmError::BusDegraded { request: "enable", state: got } if got == state),
        "expected Enable refused on a {state} bus, got {err:?}"
    );
    assert!(err.to_string().contains(&state.to_string()), "{err}");
}
