//! Cost of one control cycle of the CANopen backend (drain 12 TPDOs and the heartbeats, run
//! the watchdogs and the mode, encode and send SYNC + 12 RPDOs) in each running mode, against
//! the simulated arm on the in-process bus. Only `Controller::cycle` is timed; the simulator
//! runs between the timed calls.
//!
//! `cargo bench -p driver --bench cycle`

#![allow(
    clippy::panic,
    clippy::unwrap_used,
    reason = "a benchmark without the shipped arm has nothing to measure"
)]

use std::time::{Duration, Instant};

use arm_model::{ArmConfig, ArmModel, Joints};
use canopen::{Clock, InProcessBus, InProcessEndpoint, SimClock};
use criterion::{Criterion, criterion_group, criterion_main};
use driver::{ArmCommand, Controller, ControllerOptions, Phase, Trajectory, TrajectoryPoint};
use sim::{SimConfig, Simulator};

struct Rig {
    clock: SimClock,
    master: InProcessEndpoint,
    drives: InProcessEndpoint,
    ctrl: Controller,
    sim: Simulator,
    _bus: InProcessBus,
}

impl Rig {
    fn new() -> Rig {
        let config = ArmConfig::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/arm/manfred.toml"
        ))
        .unwrap();
        let model = ArmModel::from_config(&config).unwrap();
        let sim = Simulator::new(SimConfig::from_arm(&config, &model).unwrap(), &model).unwrap();
        let ctrl = Controller::new(&config, model, ControllerOptions::default()).unwrap();
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        let mut rig = Rig {
            master: bus.endpoint(),
            drives: bus.endpoint(),
            _bus: bus,
            clock,
            ctrl,
            sim,
        };
        rig.ctrl.request(ArmCommand::BringUp).unwrap();
        rig.until(|p| p == Phase::Disabled);
        rig.ctrl.request(ArmCommand::Enable).unwrap();
        rig.until(|p| p == Phase::Holding);
        rig
    }

    /// One co-simulated cycle; returns the time the controller took.
    fn step(&mut self) -> Duration {
        let now = self.clock.now();
        let t = Instant::now();
        self.ctrl.cycle(&mut self.master, now);
        let took = t.elapsed();
        self.sim.step(&mut self.drives, now).unwrap();
        self.clock.advance(self.ctrl.period());
        took
    }

    fn until(&mut self, done: impl Fn(Phase) -> bool) {
        for _ in 0..500 {
            self.step();
            if done(self.ctrl.state().phase) {
                return;
            }
        }
        panic!("stuck in {}", self.ctrl.state().phase);
    }

    fn timed(&mut self, iters: u64, mut between: impl FnMut(&mut Rig)) -> Duration {
        let mut total = Duration::ZERO;
        for _ in 0..iters {
            between(self);
            total += self.step();
        }
        total
    }
}

fn bench(c: &mut Criterion) {
    let mut rig = Rig::new();
    c.bench_function("cycle holding", |b| b.iter_custom(|n| rig.timed(n, |_| {})));

    let mut k = 0u64;
    rig.ctrl
        .request(ArmCommand::Teach(driver::TeachParams::default()))
        .unwrap();
    c.bench_function("cycle teaching (floating)", |b| {
        b.iter_custom(|n| {
            rig.timed(n, |r| {
                k += 1;
                if k.is_multiple_of(10) {
                    r.ctrl.request(ArmCommand::RefreshEnabling).unwrap();
                }
            })
        })
    });

    rig.ctrl.request(ArmCommand::Hold).unwrap();
    rig.step();
    c.bench_function("cycle tracking", |b| {
        b.iter_custom(|n| {
            rig.timed(n, |r| {
                if r.ctrl.state().phase != Phase::Tracking {
                    // A slow sway of joint 1 around the held pose, 4 s long.
                    let q0 = r.ctrl.state().setpoint;
                    let dt = r.ctrl.period().as_secs_f64();
                    let points = (0..1000)
                        .map(|i| {
                            let s = (i as f64 * dt * std::f64::consts::PI / 4.0).sin();
                            let mut q = q0;
                            q[0] += 0.1 * s * s;
                            TrajectoryPoint {
                                position: q,
                                velocity: Joints::zeros(),
                            }
                        })
                        .collect();
                    let t = Trajectory::new(r.ctrl.period(), points).unwrap();
                    r.ctrl.request(ArmCommand::Track(t)).unwrap();
                }
            })
        })
    });
    assert!(
        !matches!(rig.ctrl.state().phase, Phase::QuickStopped { .. }),
        "the benchmark stopped the arm: {}",
        rig.ctrl.state().phase
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
