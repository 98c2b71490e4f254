//! `CanopenArm`: the [`Arm`] handle of the CANopen backend. It runs a [`Controller`] on its own
//! thread, one cycle per period of the clock it is given, and talks to it through a bounded
//! request queue and a state snapshot, so no caller ever waits on the bus.
//!
//! Requests are numbered as they are made and take effect in that order. A quick stop never
//! waits behind the queue (the id of the latest one is a number the thread reads every cycle,
//! so a full queue cannot hold it back), and every queued request carries the id of the latest
//! quick stop made before it: the thread hands the controller each stop at its place among the
//! queued requests. A `FaultReset` made before
//! a `QuickStop` is therefore superseded by it (the controller drops what was queued before a
//! stop), and one made after it clears it.
//!
//! Shutdown (on drop): a powered arm is quick-stopped first (with 0x605A = 6 the drives ramp
//! down and keep holding in Quick Stop Active); the thread cycles until every drive reports it,
//! at most [`SHUTDOWN_TIMEOUT`] of wall time, then ends. With it ends the master's heartbeat,
//! so the drives' heartbeat consumers (0x1016) fire after the configured master timeout and
//! they leave operational as 0x1029 says. An arm that is not powered is left as it is.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use arm_model::{ArmConfig, ArmModel};
use canopen::{CanBus, Clock};

use crate::admission;
use crate::{
    Arm, ArmCommand, ArmError, ArmState, Controller, ControllerOptions, DriveState, DriverError,
    RequestId,
};

/// Requests that may wait in the queue between the API and the control thread.
pub const QUEUE_CAPACITY: usize = 16;

/// Longest wall time the thread spends quick-stopping the arm when the handle is dropped.
pub const SHUTDOWN_TIMEOUT: Duration = Duration::from_millis(250);

/// How often a control thread on a simulated clock looks whether time has moved.
const SIMULATED_POLL: Duration = Duration::from_micros(100);

/// The [`Arm`] of the CANopen backend: a handle to a [`Controller`] running on its own thread,
/// one cycle per period of the clock it was given. Requests go through a bounded queue
/// ([`QUEUE_CAPACITY`]) and take effect in the order they were made; a quick stop bypasses
/// the queue, so a full queue never holds one back. [`Arm::state`] is the snapshot the thread
/// published after its last cycle.
///
/// Dropping the handle ends the thread: a powered arm is quick-stopped first (for at most
/// [`SHUTDOWN_TIMEOUT`] of wall time), then the master's heartbeat stops and the drives'
/// heartbeat consumers take them out of operational. An arm that is not powered is left as
/// it is.
#[derive(Debug)]
pub struct CanopenArm {
    requests: SyncSender<Queued>,
    /// The id given to the last request.
    last_id: AtomicU64,
    /// The id of the latest quick stop requested (0: none yet).
    quick_stops: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    state: Arc<Mutex<ArmState>>,
    thread: Option<JoinHandle<()>>,
}

impl CanopenArm {
    /// Starts the control thread for the arm `config` describes on `bus`, timed by `clock`
    /// (the wall clock for real drives and the embedded simulator; a simulated clock is
    /// followed as its owner advances it). The arm is offline until [`Arm::bring_up`].
    pub fn spawn(
        bus: Box<dyn CanBus>,
        clock: Arc<dyn Clock>,
        config: &ArmConfig,
        model: ArmModel,
    ) -> Result<CanopenArm, DriverError> {
        CanopenArm::spawn_with(bus, clock, config, model, ControllerOptions::default())
    }

    /// As [`CanopenArm::spawn`], with the controller's tuning.
    pub fn spawn_with(
        bus: Box<dyn CanBus>,
        clock: Arc<dyn Clock>,
        config: &ArmConfig,
        model: ArmModel,
        options: ControllerOptions,
    ) -> Result<CanopenArm, DriverError> {
        let controller = Controller::new(config, model, options)?;
        let (requests, queue) = mpsc::sync_channel(QUEUE_CAPACITY);
        let quick_stops = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let state = Arc::new(Mutex::new(*controller.state()));
        let worker = Worker {
            controller,
            bus,
            clock,
            queue,
            quick_stops: Arc::clone(&quick_stops),
            stops_forwarded: 0,
            stop: Arc::clone(&stop),
            state: Arc::clone(&state),
            overruns: 0,
        };
        let thread = std::thread::Builder::new()
            .name("marcha-control".to_owned())
            .spawn(move || worker.run())
            .map_err(DriverError::Thread)?;
        Ok(CanopenArm {
            requests,
            last_id: AtomicU64::new(0),
            quick_stops,
            stop,
            state,
            thread: Some(thread),
        })
    }

    /// Whether the control thread is still running; false only after it panicked (requests
    /// then fail with [`ArmError::Disconnected`]).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Arm for CanopenArm {
    fn state(&self) -> ArmState {
        *self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn request(&self, command: ArmCommand) -> Result<RequestId, ArmError> {
        if !self.is_running() {
            return Err(ArmError::Disconnected);
        }
        if command == ArmCommand::QuickStop {
            // Never queued behind anything, nor behind the state's lock: a number the thread
            // reads every cycle.
            let id = self.last_id.fetch_add(1, Ordering::AcqRel) + 1;
            self.quick_stops.fetch_max(id, Ordering::AcqRel);
            return Ok(RequestId(id));
        }
        // On the state last published; the controller checks again when it takes it.
        admission::check(&command, self.state().bus)?;
        let id = self.last_id.fetch_add(1, Ordering::AcqRel) + 1;
        // Read before the send: a stop seen here was made before this request.
        let after_stop = self.quick_stops.load(Ordering::Acquire);
        let queued = Queued {
            id: RequestId(id),
            after_stop,
            command,
        };
        match self.requests.try_send(queued) {
            Ok(()) => Ok(RequestId(id)),
            Err(TrySendError::Full(_)) => Err(ArmError::QueueFull {
                capacity: QUEUE_CAPACITY,
            }),
            Err(TrySendError::Disconnected(_)) => Err(ArmError::Disconnected),
        }
    }
}

impl Drop for CanopenArm {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            // A panicked control thread has nothing left to stop.
            let _ = thread.join();
        }
    }
}

/// A request in the queue, with the id of the latest quick stop made before it.
#[derive(Debug)]
struct Queued {
    id: RequestId,
    after_stop: u64,
    command: ArmCommand,
}

/// What the control thread owns.
struct Worker {
    controller: Controller,
    bus: Box<dyn CanBus>,
    clock: Arc<dyn Clock>,
    queue: Receiver<Queued>,
    quick_stops: Arc<AtomicU64>,
    /// The id of the latest quick stop handed to the controller (0: none yet).
    stops_forwarded: u64,
    stop: Arc<AtomicBool>,
    state: Arc<Mutex<ArmState>>,
    overruns: u64,
}

impl Worker {
    fn run(mut self) {
        let period = self.controller.period();
        let mut next = self.clock.now();
        while !self.stop.load(Ordering::Acquire) {
            let now = self.clock.now();
            self.take_requests(now);
            self.cycle(now);
            next += period;
            self.wait(&mut next);
        }
        self.shut_down(period);
    }

    /// Hands the controller what was requested since the last cycle, in the order it was
    /// requested (see the module documentation). The handle already answered `Ok` for each,
    /// so one the controller rejects (an `Enable` on a bus that turned error-passive since
    /// the handle looked, a queue overflow) is published as the state's `last_refusal` at
    /// `now`, the time of the cycle that would have carried it out.
    fn take_requests(&mut self, now: Duration) {
        // The controller's own queue is larger than ours; it refuses only when more requests
        // arrived in one cycle than both hold together.
        while let Ok(queued) = self.queue.try_recv() {
            if queued.after_stop > self.stops_forwarded {
                self.forward_quick_stop(queued.after_stop);
            }
            let name = admission::name(&queued.command);
            if let Err(e) = self.controller.request_as(queued.id, queued.command) {
                self.controller.refuse_queued(queued.id, name, &e, now);
            }
        }
        // Stops made after the last queued request (or with nothing queued).
        let latest = self.quick_stops.load(Ordering::Acquire);
        if latest > self.stops_forwarded {
            self.forward_quick_stop(latest);
        }
    }

    /// The quick stop `id` stands for every stop made since the last one forwarded: stopping
    /// twice in a row is stopping once.
    fn forward_quick_stop(&mut self, id: u64) {
        // A quick stop always finds room: it replaces whatever is queued before it.
        let _ = self
            .controller
            .request_as(RequestId(id), ArmCommand::QuickStop);
        self.stops_forwarded = id;
    }

    fn cycle(&mut self, now: Duration) {
        self.controller.cycle(&mut *self.bus, now);
        self.controller.set_overruns(self.overruns);
        let mut shared = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        *shared = *self.controller.state();
    }

    /// Sleeps until `deadline` on the clock. A cycle that ends after its deadline is an
    /// overrun: counted, and the next cycle starts at once on a new grid (missed cycles are
    /// not made up in a burst).
    fn wait(&mut self, next: &mut Duration) {
        let deadline = *next;
        if self.clock.is_simulated() {
            while self.clock.now() < deadline && !self.stop.load(Ordering::Acquire) {
                std::thread::sleep(SIMULATED_POLL);
            }
            return;
        }
        let now = self.clock.now();
        if now > deadline {
            self.overruns += 1;
            *next = now;
        } else {
            std::thread::sleep(deadline - now);
        }
    }

    fn shut_down(&mut self, period: Duration) {
        // Any drive that is enabled gets the stop (also mid-way through `Enable`).
        let powered = self
            .controller
            .state()
            .drives
            .contains(&DriveState::OperationEnabled);
        if !powered {
            return;
        }
        let _ = self.controller.request(ArmCommand::QuickStop);
        let started = self.clock.now();
        loop {
            let now = self.clock.now();
            self.cycle(now);
            let stopped = self
                .controller
                .state()
                .drives
                .iter()
                .all(|d| *d != DriveState::OperationEnabled);
            // On a simulated clock nobody may advance time any more: the stop is on the bus
            // after the first cycle, and that is all this thread can do.
            if stopped
                || self.clock.is_simulated()
                || self.clock.now().saturating_sub(started) > SHUTDOWN_TIMEOUT
            {
                break;
            }
            std::thread::sleep(period);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{BusState, Phase, Refusal};
    use canopen::{InProcessBus, SimClock};

    /// The race the handle cannot rule out: it saw an error-active bus and queued `Enable`,
    /// then a cycle saw the bus error-passive before the thread took the request. The
    /// controller rejects it at hand-over; the state must say so.
    #[test]
    fn a_queued_request_the_controller_rejects_is_published_as_a_refusal() {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.toml");
        let config = ArmConfig::load(file).unwrap();
        let model = ArmModel::from_config(&config).unwrap();
        let clock = SimClock::new();
        clock.advance(Duration::from_secs(1));
        let bus = InProcessBus::new(clock.clone());
        let controller = Controller::new(&config, model, ControllerOptions::default()).unwrap();
        let period = controller.period();
        let (requests, queue) = mpsc::sync_channel(QUEUE_CAPACITY);
        let state = Arc::new(Mutex::new(*controller.state()));
        let mut worker = Worker {
            controller,
            bus: Box::new(bus.endpoint()),
            clock: Arc::new(clock.clone()),
            queue,
            quick_stops: Arc::new(AtomicU64::new(0)),
            stops_forwarded: 0,
            stop: Arc::new(AtomicBool::new(false)),
            state: Arc::clone(&state),
            overruns: 0,
        };
        bus.set_state(canopen::BusState::ErrorPassive);
        let seen = clock.now();
        worker.take_requests(seen);
        worker.cycle(seen);
        assert_eq!(state.lock().unwrap().bus, BusState::ErrorPassive);
        assert_eq!(state.lock().unwrap().last_refusal, None);

        requests
            .send(Queued {
                id: RequestId(7),
                after_stop: 0,
                command: ArmCommand::Enable,
            })
            .unwrap();
        clock.advance(period);
        let now = clock.now();
        worker.take_requests(now);
        worker.cycle(now);
        let s = *state.lock().unwrap();
        assert_eq!(
            s.last_refusal,
            Some(Refusal {
                at: now,
                request: RequestId(7),
                command: "enable",
                why: "the CAN bus is error-passive: wait for it to return to error-active",
                bus: Some(BusState::ErrorPassive),
                joints: crate::JointSet::EMPTY,
            })
        );
        assert_eq!(s.phase, Phase::Offline);
    }
}
