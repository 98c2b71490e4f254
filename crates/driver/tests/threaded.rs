//! `CanopenArm` on its own thread: against the simulator's wall-clock runner (the embedded
//! stack the pendant will use), and on a simulated clock nobody advances (the queue bound and
//! a drop that must not hang).

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod support;

use std::sync::Arc;
use std::time::{Duration, Instant};

use arm_model::{ArmModel, Joints};
use arm_stack::ArmStack;
use canopen::cia402::State;
use canopen::{Clock, InProcessBus, InProcessEndpoint, SimClock};
use driver::{
    Arm, ArmError, ArmState, BusState, CanopenArm, Phase, QUEUE_CAPACITY, StopReason, TeachParams,
    wait_until,
};
use sim::PowerState;
use support::scripted::ScriptedArm;
use support::{assert_enable_refused_on, config};

const POLL: Duration = Duration::from_millis(2);

#[test]
fn the_embedded_stack_runs_on_the_wall_clock_and_drop_quick_stops_the_arm() {
    // The stack `marcha pendant` runs, with its watchdog bounds for a shared machine; the timing
    // of each watchdog is the simulated-time tests' business.
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let ArmStack { arm, sim, clock } = ArmStack::embedded(&config, &model).unwrap();
    let sim = sim.unwrap();
    let wait = |what: &str, secs: u64, done: &dyn Fn(&driver::ArmState) -> bool| {
        wait_until(&arm, &*clock, Duration::from_secs(secs), POLL, what, done)
            .unwrap_or_else(|e| panic!("{e}"))
    };

    arm.bring_up().unwrap();
    wait("disabled", 5, &|s| s.phase == Phase::Disabled);
    arm.enable().unwrap();
    let held = wait("holding", 2, &|s| s.phase == Phase::Holding);
    std::thread::sleep(Duration::from_millis(400));
    let s = arm.state();
    assert_eq!(s.phase, Phase::Holding);
    let home = Joints::from_row_slice(&config.home);
    assert!(
        (s.position - home).amax() < 1e-3,
        "{}",
        (s.position - home).amax()
    );
    assert!(
        s.time >= held.time + Duration::from_millis(350),
        "the loop runs"
    );
    println!("overruns after {:?}: {}", s.time, s.overruns);

    // Teach while the enabling key is refreshed from this thread.
    assert!(matches!(
        arm.teach(TeachParams {
            friction_compensation: -0.1,
            ..TeachParams::default()
        }),
        Err(ArmError::TeachParams { .. })
    ));
    arm.teach(driver::teach_params(&config)).unwrap();
    for _ in 0..10 {
        arm.refresh_enabling().unwrap();
        std::thread::sleep(Duration::from_millis(30));
    }
    assert_eq!(arm.state().phase, Phase::Teaching { floating: true });
    let s = wait("hold after the enabling key", 1, &|s| {
        s.phase == Phase::Teaching { floating: false }
    });
    assert!((s.position - home).amax() < 2e-3);

    arm.quick_stop().unwrap();
    wait("quick stop", 1, &|s| {
        s.phase
            == Phase::QuickStopped {
                reason: StopReason::Requested,
            }
    });
    arm.fault_reset().unwrap();
    wait("reset", 2, &|s| s.phase == Phase::Disabled);
    arm.enable().unwrap();
    wait("holding again", 2, &|s| s.phase == Phase::Holding);

    let t = Instant::now();
    drop(arm);
    let took = t.elapsed();
    assert!(took < Duration::from_millis(400), "drop took {took:?}");
    let drives = sim.snapshot().drives;
    assert!(
        drives
            .iter()
            .all(|d| d.state == PowerState::QuickStopActive),
        "{:?}",
        drives.iter().map(|d| d.state).collect::<Vec<_>>()
    );
    sim.stop();
}

#[test]
fn the_queue_is_bounded_a_quick_stop_always_passes_and_drop_never_hangs() {
    let config = config();
    let model = ArmModel::from_config(&config).unwrap();
    let clock = SimClock::new();
    let bus = InProcessBus::new(clock.clone());
    let dyn_clock: Arc<dyn Clock> = Arc::new(clock.clone());
    let arm =
        CanopenArm::spawn(Box::new(bus.endpoint()), dyn_clock.clone(), &config, model).unwrap();
    // Time never moves, so the thread runs its first cycle and then waits: nothing drains.
    std::thread::sleep(Duration::from_millis(20));
    let mut accepted = 0;
    let err = loop {
        match arm.hold() {
            Ok(_) => accepted += 1,
            Err(e) => break e,
        }
        assert!(accepted <= QUEUE_CAPACITY);
    };
    assert_eq!(accepted, QUEUE_CAPACITY);
    assert!(matches!(err, ArmError::QueueFull { capacity } if capacity == QUEUE_CAPACITY));
    arm.quick_stop().unwrap();
    assert!(matches!(
        wait_until(&arm, &*dyn_clock, Duration::from_secs(1), POLL, "x", |_| {
            false
        }),
        Err(ArmError::SimulatedClock { .. })
    ));
    // One cycle later the stop is carried out.
    clock.advance(Duration::from_millis(4));
    let t = Instant::now();
    while !matches!(arm.state().phase, Phase::QuickStopped { .. }) {
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{}",
            arm.state().phase
        );
        std::thread::sleep(POLL);
    }
    let t = Instant::now();
    drop(arm);
    assert!(t.elapsed() < Duration::from_millis(100));
}

/// `CanopenArm` on a simulated clock with scripted drives the test steps in lock-step: each
/// step advances time by one period, waits for the control thread's cycle at the new time,
/// then lets the drives answer it. Requests made between two steps all reach the thread
/// before the same cycle, so their order is the only thing that decides the outcome.
struct Lockstep {
    clock: SimClock,
    arm: CanopenArm,
    drives: ScriptedArm,
    drives_end: InProcessEndpoint,
    bus: InProcessBus,
    period: Duration,
}

impl Lockstep {
    fn new() -> Lockstep {
        let config = config();
        let model = ArmModel::from_config(&config).unwrap();
        let clock = SimClock::new();
        // The default state has time zero: starting later makes the first cycle visible.
        clock.advance(Duration::from_secs(1));
        let bus = InProcessBus::new(clock.clone());
        let drives_end = bus.endpoint();
        let period = config.cycle_period();
        let arm = CanopenArm::spawn(
            Box::new(bus.endpoint()),
            Arc::new(clock.clone()),
            &config,
            model,
        )
        .unwrap();
        let drives = ScriptedArm::new(config.home.clone().try_into().unwrap(), period);
        let mut l = Lockstep {
            clock,
            arm,
            drives,
            drives_end,
            bus,
            period,
        };
        l.settle();
        l
    }

    /// Waits for the control thread's cycle at the clock's time, then steps the drives.
    fn settle(&mut self) {
        let now = self.clock.now();
        let t = Instant::now();
        while self.arm.state().time < now {
            assert!(
                t.elapsed() < Duration::from_secs(5),
                "no control cycle at {now:?}"
            );
            std::thread::sleep(Duration::from_micros(200));
        }
        self.drives.step(&mut self.drives_end, now);
    }

    fn step(&mut self) {
        self.clock.advance(self.period);
        self.settle();
    }

    fn run_until(&mut self, max: usize, what: &str, done: impl Fn(&ArmState) -> bool) {
        for _ in 0..max {
            self.step();
            if done(&self.arm.state()) {
                return;
            }
        }
        panic!("{what}: not after {max} cycles; {}", self.arm.state().phase);
    }
}

const STOPPED: Phase = Phase::QuickStopped {
    reason: StopReason::Requested,
};

#[test]
fn requests_take_effect_in_the_order_they_were_made() {
    let mut l = Lockstep::new();
    l.arm.bring_up().unwrap();
    l.run_until(200, "bring-up", |s| s.phase == Phase::Disabled);
    l.arm.enable().unwrap();
    l.run_until(100, "enable", |s| s.phase == Phase::Holding);
    l.arm.quick_stop().unwrap();
    l.run_until(2, "quick stop", |s| s.phase == STOPPED);

    // A reset, then a stop, before the same cycle: the stop is the last word and the arm
    // stays stopped (the thread used to hand over the stop first and then the reset).
    l.arm.fault_reset().unwrap();
    l.arm.quick_stop().unwrap();
    for _ in 0..10 {
        l.step();
        assert_eq!(l.arm.state().phase, STOPPED);
    }
    for d in &l.drives.drives {
        assert_eq!(d.state(), State::QuickStopActive);
        assert_eq!(
            d.controlwords.last(),
            Some(&0x0002),
            "quick stop, never 0x80"
        );
    }

    // A stop, then a reset: the reset clears the stop.
    l.arm.quick_stop().unwrap();
    l.arm.fault_reset().unwrap();
    l.run_until(20, "reset", |s| s.phase == Phase::Disabled);
    assert!(
        l.drives
            .drives
            .iter()
            .all(|d| d.state() == State::SwitchOnDisabled)
    );

    // Around a stop on a powered arm: neither the hold queued before it nor the one queued
    // after it (in the same cycle) keeps the arm from stopping.
    l.arm.enable().unwrap();
    l.run_until(100, "enable again", |s| s.phase == Phase::Holding);
    l.arm.hold().unwrap();
    l.arm.quick_stop().unwrap();
    l.arm.hold().unwrap();
    l.step();
    assert_eq!(l.arm.state().phase, STOPPED);
}

#[test]
fn enable_on_an_error_passive_bus_is_refused_at_the_call_with_the_state() {
    let mut l = Lockstep::new();
    l.arm.bring_up().unwrap();
    l.run_until(200, "bring-up", |s| s.phase == Phase::Disabled);
    l.bus.set_state(canopen::BusState::ErrorPassive);
    l.step();
    assert_eq!(l.arm.state().bus, BusState::ErrorPassive);
    assert_enable_refused_on(l.arm.enable(), BusState::ErrorPassive);
    l.bus.set_state(canopen::BusState::ErrorActive);
    l.step();
    l.arm.enable().unwrap();
    l.run_until(100, "enable", |s| s.phase == Phase::Holding);
}
