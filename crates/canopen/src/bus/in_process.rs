//! The in-process bus: vcan semantics inside one process (every frame to every other
//! endpoint, in order, no echo), with injectable latency, seeded loss and a bus-off switch
//! so fault handling can be tested without a kernel.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use super::{BusError, BusState, CanBus, Filter, accepts};
use crate::Clock;
use crate::frame::CanFrame;

/// A virtual bus shared by its endpoints. Cloning gives another handle on the same bus
/// (for the test that flips faults while the endpoints run elsewhere).
///
/// Time comes from the clock given to [`InProcessBus::new`]. With a simulated clock
/// ([`Clock::is_simulated`]) latency is simulated time and [`CanBus::recv`] never blocks:
/// it returns a frame that is due now or `None`. With the wall clock `recv` blocks up to its
/// timeout, as a socket would.
#[derive(Clone)]
pub struct InProcessBus {
    shared: Arc<Shared>,
}

impl std::fmt::Debug for InProcessBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessBus")
            .field("state", &self.state())
            .field("frames_sent", &self.frames_sent())
            .field("frames_lost", &self.frames_lost())
            .finish_non_exhaustive()
    }
}

struct Shared {
    clock: Box<dyn Clock>,
    state: AtomicU8,
    sent: AtomicU64,
    lost: AtomicU64,
    inner: Mutex<Inner>,
}

struct Inner {
    ports: Vec<Arc<Port>>,
    latency: Duration,
    loss: Option<Loss>,
    next_port: u64,
}

/// Seeded frame loss: each frame is dropped for all receivers with `probability`.
struct Loss {
    probability: f64,
    rng: u64,
}

impl Loss {
    /// splitmix64: tiny, deterministic, good enough to decide which frames to drop.
    fn next_unit(&mut self) -> f64 {
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // 53 random mantissa bits -> [0, 1).
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Port {
    id: u64,
    queue: Mutex<PortQueue>,
    arrived: Condvar,
}

struct PortQueue {
    /// Frames with the time they become receivable, in send order.
    frames: VecDeque<(Duration, CanFrame)>,
    filters: Vec<Filter>,
}

/// A poisoned lock only means another thread panicked while holding it; the queue data is
/// still consistent (every critical section is a push or a pop), so carry on.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

const STATE_CODES: [BusState; 4] = [
    BusState::ErrorActive,
    BusState::ErrorWarning,
    BusState::ErrorPassive,
    BusState::BusOff,
];

fn state_code(s: BusState) -> u8 {
    match s {
        BusState::ErrorActive => 0,
        BusState::ErrorWarning => 1,
        BusState::ErrorPassive => 2,
        BusState::BusOff => 3,
    }
}

impl InProcessBus {
    /// A new, empty bus on `clock`.
    pub fn new(clock: impl Clock + 'static) -> InProcessBus {
        InProcessBus {
            shared: Arc::new(Shared {
                clock: Box::new(clock),
                state: AtomicU8::new(0),
                sent: AtomicU64::new(0),
                lost: AtomicU64::new(0),
                inner: Mutex::new(Inner {
                    ports: Vec::new(),
                    latency: Duration::ZERO,
                    loss: None,
                    next_port: 0,
                }),
            }),
        }
    }

    /// Attaches a new endpoint. It receives only frames sent after it was attached.
    pub fn endpoint(&self) -> InProcessEndpoint {
        let mut inner = lock(&self.shared.inner);
        let id = inner.next_port;
        inner.next_port += 1;
        let port = Arc::new(Port {
            id,
            queue: Mutex::new(PortQueue {
                frames: VecDeque::new(),
                filters: vec![Filter::ACCEPT_ALL],
            }),
            arrived: Condvar::new(),
        });
        inner.ports.push(Arc::clone(&port));
        InProcessEndpoint {
            shared: Arc::clone(&self.shared),
            port,
            name: format!("inproc{id}"),
        }
    }

    /// Delay between a send and the moment receivers can see the frame.
    pub fn set_latency(&self, latency: Duration) {
        lock(&self.shared.inner).latency = latency;
    }

    /// Drops each sent frame (for every receiver) with `probability` in [0, 1], decided by
    /// a PRNG seeded with `seed`, so a lossy test sees the same losses on every run.
    /// `probability <= 0` (or NaN) switches loss off.
    pub fn set_loss(&self, probability: f64, seed: u64) {
        let p = if probability.is_nan() {
            0.0
        } else {
            probability.clamp(0.0, 1.0)
        };
        lock(&self.shared.inner).loss = (p > 0.0).then_some(Loss {
            probability: p,
            rng: seed,
        });
    }

    /// The bus-off switch: while on, `send` and `recv` on every endpoint fail with
    /// [`BusError::BusOff`] and nothing is delivered; frames queued before stay queued.
    pub fn set_bus_off(&self, off: bool) {
        self.set_state(if off {
            BusState::BusOff
        } else {
            BusState::ErrorActive
        });
    }

    /// Sets the state every endpoint reports (e.g. error-passive, to test the reaction to
    /// it). Only [`BusState::BusOff`] changes what the bus does.
    pub fn set_state(&self, state: BusState) {
        self.shared
            .state
            .store(state_code(state), Ordering::Release);
        // Wake blocked receivers so they see bus-off at once.
        let ports = lock(&self.shared.inner).ports.clone();
        for p in ports {
            let _q = lock(&p.queue);
            p.arrived.notify_all();
        }
    }

    /// The current bus state.
    pub fn state(&self) -> BusState {
        self.shared.state()
    }

    /// Frames accepted by `send` so far (lost ones included).
    pub fn frames_sent(&self) -> u64 {
        self.shared.sent.load(Ordering::Acquire)
    }

    /// Frames dropped by the loss model so far.
    pub fn frames_lost(&self) -> u64 {
        self.shared.lost.load(Ordering::Acquire)
    }
}

impl Shared {
    fn state(&self) -> BusState {
        let code = usize::from(self.state.load(Ordering::Acquire));
        STATE_CODES.get(code).copied().unwrap_or(BusState::BusOff)
    }
}

/// One node's connection to an [`InProcessBus`]; detaches when dropped.
pub struct InProcessEndpoint {
    shared: Arc<Shared>,
    port: Arc<Port>,
    name: String,
}

impl std::fmt::Debug for InProcessEndpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcessEndpoint")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl InProcessEndpoint {
    /// Renames the endpoint (names appear in errors).
    pub fn with_name(mut self, name: impl Into<String>) -> InProcessEndpoint {
        self.name = name.into();
        self
    }

    fn bus_off(&self) -> BusError {
        BusError::BusOff {
            iface: self.name.clone(),
        }
    }
}

impl Drop for InProcessEndpoint {
    fn drop(&mut self) {
        let id = self.port.id;
        lock(&self.shared.inner).ports.retain(|p| p.id != id);
    }
}

impl CanBus for InProcessEndpoint {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if self.shared.state() == BusState::BusOff {
            return Err(self.bus_off());
        }
        let mut inner = lock(&self.shared.inner);
        self.shared.sent.fetch_add(1, Ordering::AcqRel);
        if let Some(loss) = inner.loss.as_mut() {
            let p = loss.probability;
            if loss.next_unit() < p {
                self.shared.lost.fetch_add(1, Ordering::AcqRel);
                return Ok(());
            }
        }
        let due = self.shared.clock.now().saturating_add(inner.latency);
        for port in inner.ports.iter().filter(|p| p.id != self.port.id) {
            let mut q = lock(&port.queue);
            if accepts(&q.filters, frame) {
                q.frames.push_back((due, *frame));
                port.arrived.notify_all();
            }
        }
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let clock = &self.shared.clock;
        let deadline = clock.now().saturating_add(timeout);
        let mut q = lock(&self.port.queue);
        loop {
            if self.shared.state() == BusState::BusOff {
                return Err(self.bus_off());
            }
            let now = clock.now();
            let next_due = q.frames.front().map(|(due, _)| *due);
            if let Some(due) = next_due
                && due <= now
            {
                return Ok(q.frames.pop_front().map(|(_, f)| f));
            }
            if clock.is_simulated() || now >= deadline {
                return Ok(None);
            }
            let until = next_due.map_or(deadline, |d| d.min(deadline));
            let wait = until.saturating_sub(now);
            q = self
                .port
                .arrived
                .wait_timeout(q, wait)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), BusError> {
        lock(&self.port.queue).filters = filters.to_vec();
        Ok(())
    }

    fn state(&self) -> BusState {
        self.shared.state()
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::id::CobId;
    use crate::{SimClock, SystemClock};

    fn frame(id: u16, b: u8) -> CanFrame {
        CanFrame::new(CobId::new(id).unwrap(), &[b]).unwrap()
    }

    #[test]
    fn latency_is_simulated_time_and_recv_does_not_block() {
        let clock = SimClock::new();
        let bus = InProcessBus::new(clock.clone());
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        bus.set_latency(Duration::from_millis(2));
        a.send(&frame(0x100, 1)).unwrap();
        // A long timeout on a simulated clock returns at once: nothing is due yet.
        assert_eq!(b.recv(Duration::from_secs(3600)).unwrap(), None);
        clock.advance(Duration::from_micros(1999));
        assert_eq!(b.recv(Duration::ZERO).unwrap(), None);
        clock.advance(Duration::from_micros(1));
        assert_eq!(b.recv(Duration::ZERO).unwrap(), Some(frame(0x100, 1)));
    }

    #[test]
    fn wall_clock_recv_waits_for_latency() {
        let bus = InProcessBus::new(SystemClock::new());
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        bus.set_latency(Duration::from_millis(20));
        let t0 = std::time::Instant::now();
        a.send(&frame(0x101, 2)).unwrap();
        let early = b.recv(Duration::from_millis(5)).unwrap();
        // On a loaded machine this thread may sleep past the latency; only a frame handed
        // out before it was due is a failure.
        if early.is_some() {
            assert!(t0.elapsed() >= Duration::from_millis(20), "delivered early");
            return;
        }
        assert_eq!(
            b.recv(Duration::from_millis(2000)).unwrap(),
            Some(frame(0x101, 2))
        );
        assert!(t0.elapsed() >= Duration::from_millis(20));
    }

    #[test]
    fn loss_is_deterministic_per_seed() {
        let run = |seed| {
            let bus = InProcessBus::new(SimClock::new());
            let mut a = bus.endpoint();
            let mut b = bus.endpoint();
            bus.set_loss(0.3, seed);
            let mut got = Vec::new();
            for i in 0..200u16 {
                a.send(&frame(i, 0)).unwrap();
                if b.recv(Duration::ZERO).unwrap().is_some() {
                    got.push(i);
                }
            }
            (got, bus.frames_lost())
        };
        let (g1, lost1) = run(7);
        let (g2, lost2) = run(7);
        let (g3, _) = run(8);
        assert_eq!(g1, g2);
        assert_eq!(lost1, lost2);
        assert_ne!(g1, g3);
        assert_eq!(g1.len() as u64 + lost1, 200);
        // 30 % of 200 = 60 expected; a seeded run stays well within +-25.
        assert!((35..=85).contains(&lost1), "lost {lost1}");
    }

    #[test]
    fn bus_off_switch_fails_both_directions_and_recovers() {
        let bus = InProcessBus::new(SimClock::new());
        let mut a = bus.endpoint().with_name("drive");
        let mut b = bus.endpoint();
        bus.set_bus_off(true);
        assert_eq!(a.state(), BusState::BusOff);
        let err = a.send(&frame(0x1, 0)).unwrap_err();
        assert!(matches!(&err, BusError::BusOff { iface } if iface == "drive"));
        assert!(err.to_string().contains("drive"));
        assert!(matches!(
            b.recv(Duration::ZERO),
            Err(BusError::BusOff { .. })
        ));
        bus.set_bus_off(false);
        a.send(&frame(0x1, 0)).unwrap();
        assert_eq!(b.recv(Duration::ZERO).unwrap(), Some(frame(0x1, 0)));
        bus.set_state(BusState::ErrorPassive);
        assert_eq!(b.state(), BusState::ErrorPassive);
    }

    #[test]
    fn dropped_endpoints_detach() {
        let bus = InProcessBus::new(SimClock::new());
        let mut a = bus.endpoint();
        let b = bus.endpoint();
        drop(b);
        a.send(&frame(0x1, 0)).unwrap();
        assert_eq!(lock(&bus.shared.inner).ports.len(), 1);
    }
}
