//! The wall-clock runner: a thread that owns a [`Simulator`] and its bus endpoint, steps it in
//! physics periods on a clock, and wakes as soon as a frame arrives so a SYNC is answered at
//! once. Used by `marcha sim --iface vcan0` (on SocketCAN) and by the pendant's embedded mode
//! (on an in-process bus endpoint). The handle sends it commands (hand, jog, faults, a
//! [`HandScript`] that takes hold when teaching starts) and reads its latest snapshot; nothing
//! the handle does waits on the simulation. The thread publishes [`RawSnapshot`]s, cheap to
//! take; the reader computes the tool position and the energies when it asks.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use canopen::{CanBus, Clock};
use nalgebra::Vector3;

use crate::drive::PowerState;
use crate::error::SimError;
use crate::faults::Fault;
use crate::hand::{HandScript, HandTarget, ScriptPhase};
use crate::simulator::{RawSnapshot, SimSnapshot, SimStats, Simulator};

/// CiA 402 mode of operation: cyclic synchronous torque, the driver's teach mode.
const MODE_CST: i8 = 10;

/// How often the shared snapshot is refreshed (a pendant redraws at some tens of Hz; tests
/// poll the handle for what the arm did).
const SNAPSHOT_PERIOD: Duration = Duration::from_millis(5);

/// What the runner is asked to do.
#[derive(Debug)]
enum Control {
    Hand(HandTarget),
    Script(HandScript),
    Inject(Fault, Sender<Result<(), SimError>>),
    ClearFaults(Sender<Result<(), SimError>>),
    Stop,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSummary {
    /// Simulated time covered.
    pub time: Duration,
    /// Counters at the end.
    pub stats: SimStats,
    /// Physics periods the thread started late by more than one period (wall clock).
    pub overruns: u64,
}

/// The running simulator. Dropping it stops the thread and waits for it.
#[derive(Debug)]
pub struct SimHandle {
    tx: Sender<Control>,
    snapshot: Arc<Mutex<RawSnapshot>>,
    /// The hand script's phase ([`ScriptPhase`] as a number; `NO_SCRIPT` without one).
    script: Arc<AtomicU8>,
    thread: Option<JoinHandle<Result<SimSummary, SimError>>>,
}

const NO_SCRIPT: u8 = 0;

fn encode(phase: ScriptPhase) -> u8 {
    match phase {
        ScriptPhase::Waiting => 1,
        ScriptPhase::Holding => 2,
        ScriptPhase::Released => 3,
    }
}

fn decode(code: u8) -> Option<ScriptPhase> {
    match code {
        1 => Some(ScriptPhase::Waiting),
        2 => Some(ScriptPhase::Holding),
        3 => Some(ScriptPhase::Released),
        _ => None,
    }
}

/// Starts `sim` in a thread named `sim`, on `bus`, timed by `clock`.
///
/// With the wall clock the thread sleeps in `bus.recv` until the next physics period or the
/// next frame. With a simulated clock (advanced by someone else) it polls every 100 µs of
/// wall time.
pub fn spawn<B, C>(bus: B, clock: C, sim: Simulator) -> Result<SimHandle, SimError>
where
    B: CanBus + 'static,
    C: Clock + 'static,
{
    let (tx, rx) = mpsc::channel();
    let snapshot = Arc::new(Mutex::new(sim.raw_snapshot()));
    let shared = Arc::clone(&snapshot);
    let script = Arc::new(AtomicU8::new(NO_SCRIPT));
    let script_shared = Arc::clone(&script);
    let thread = std::thread::Builder::new()
        .name("sim".into())
        .spawn(move || run(bus, clock, sim, rx, shared, script_shared))
        .map_err(|e| SimError::Thread {
            message: format!("cannot start: {e}"),
        })?;
    Ok(SimHandle {
        tx,
        snapshot,
        script,
        thread: Some(thread),
    })
}

fn publish(shared: &Mutex<RawSnapshot>, sim: &Simulator) {
    let snap = sim.raw_snapshot();
    *shared.lock().unwrap_or_else(PoisonError::into_inner) = snap;
}

fn run<B: CanBus, C: Clock>(
    mut bus: B,
    clock: C,
    mut sim: Simulator,
    rx: Receiver<Control>,
    shared: Arc<Mutex<RawSnapshot>>,
    script_phase: Arc<AtomicU8>,
) -> Result<SimSummary, SimError> {
    let period = sim.config().physics_period;
    // The hand script and when it was given.
    let mut script: Option<(HandScript, Duration)> = None;
    let mut overruns = 0u64;
    let mut last_publish = Duration::ZERO;
    let mut next = clock.now();
    loop {
        loop {
            match rx.try_recv() {
                Ok(Control::Hand(t)) => {
                    // The caller takes over the hand.
                    script = None;
                    script_phase.store(NO_SCRIPT, Ordering::Release);
                    sim.set_hand_target(t);
                }
                Ok(Control::Script(s)) => {
                    script_phase.store(encode(s.phase()), Ordering::Release);
                    script = Some((s, clock.now()));
                }
                Ok(Control::Inject(f, reply)) => {
                    let _ = reply.send(sim.inject(f));
                }
                Ok(Control::ClearFaults(reply)) => {
                    let _ = reply.send(sim.clear_faults());
                }
                Ok(Control::Stop) | Err(TryRecvError::Disconnected) => {
                    publish(&shared, &sim);
                    return Ok(SimSummary {
                        time: sim.time(),
                        stats: sim.stats(),
                        overruns,
                    });
                }
                Err(TryRecvError::Empty) => break,
            }
        }
        let now = clock.now();
        if now > next + period {
            overruns += 1;
            next = now;
        }
        sim.step(&mut bus, now)?;
        if let Some((s, given)) = &mut script {
            let teaching = sim
                .drives()
                .iter()
                .all(|d| d.state() == PowerState::OperationEnabled && d.mode() == MODE_CST);
            if let Some(target) = s.update(now.saturating_sub(*given), teaching) {
                sim.set_hand_target(target);
                script_phase.store(encode(s.phase()), Ordering::Release);
            }
        }
        if now.saturating_sub(last_publish) >= SNAPSHOT_PERIOD || last_publish.is_zero() {
            publish(&shared, &sim);
            last_publish = now;
        }
        next += period;
        if clock.is_simulated() {
            std::thread::sleep(Duration::from_micros(100));
            next = clock.now();
            continue;
        }
        // Sleep on the bus until the next period, answering frames as they come.
        loop {
            let t = clock.now();
            if t >= next {
                break;
            }
            match bus.recv(next - t) {
                Ok(Some(f)) => sim.handle(&mut bus, &f, clock.now())?,
                Ok(None) => break,
                // Bus-off and the like: `step` reports them; wait out the period.
                Err(_) => {
                    std::thread::sleep(next.saturating_sub(clock.now()));
                    break;
                }
            }
        }
    }
}

impl SimHandle {
    fn send(&self, c: Control) -> Result<(), SimError> {
        self.tx.send(c).map_err(|_| SimError::Thread {
            message: "the simulator thread has stopped".into(),
        })
    }

    fn ask(
        &self,
        make: impl FnOnce(Sender<Result<(), SimError>>) -> Control,
    ) -> Result<(), SimError> {
        let (tx, rx) = mpsc::channel();
        self.send(make(tx))?;
        rx.recv().map_err(|_| SimError::Thread {
            message: "the simulator thread stopped before answering".into(),
        })?
    }

    /// The latest state (refreshed every few milliseconds), completed here: the tool
    /// position and the energies are computed on the caller's thread.
    pub fn snapshot(&self) -> SimSnapshot {
        let raw = self
            .snapshot
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        raw.complete()
    }

    /// Sets what the hand does.
    pub fn set_hand_target(&self, target: HandTarget) -> Result<(), SimError> {
        self.send(Control::Hand(target))
    }

    /// Hands the hand to a script: it takes hold and lets go by itself (see [`HandScript`]).
    /// A later [`SimHandle::set_hand_target`] (or jog, release) ends the script.
    pub fn script_hand(&self, script: HandScript) -> Result<(), SimError> {
        self.send(Control::Script(script))
    }

    /// Where the hand script stands, `None` without one.
    pub fn hand_script(&self) -> Option<ScriptPhase> {
        decode(self.script.load(Ordering::Acquire))
    }

    /// Jogs the hand at `velocity` m/s (see [`Simulator::jog`]).
    pub fn jog(&self, velocity: Vector3<f64>) -> Result<(), SimError> {
        self.set_hand_target(HandTarget::Jog(velocity))
    }

    /// Lets go of the arm.
    pub fn release_hand(&self) -> Result<(), SimError> {
        self.set_hand_target(HandTarget::Free)
    }

    /// Switches a fault on; waits for the thread to apply it.
    pub fn inject(&self, fault: Fault) -> Result<(), SimError> {
        self.ask(|tx| Control::Inject(fault, tx))
    }

    /// Clears every fault; waits for the thread to apply it.
    pub fn clear_faults(&self) -> Result<(), SimError> {
        self.ask(Control::ClearFaults)
    }

    /// Asks the thread to stop (returns at once; [`SimHandle::join`] waits).
    pub fn stop(&self) {
        let _ = self.tx.send(Control::Stop);
    }

    /// Whether the thread has ended (stopped, or failed: `join` tells why).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Stops the thread and waits for it: how the run ended.
    pub fn join(mut self) -> Result<SimSummary, SimError> {
        self.stop();
        match self.thread.take() {
            None => Err(SimError::Thread {
                message: "already joined".into(),
            }),
            Some(t) => t.join().map_err(|_| SimError::Thread {
                message: "the simulator thread panicked".into(),
            })?,
        }
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = self.tx.send(Control::Stop);
            let _ = t.join();
        }
    }
}
