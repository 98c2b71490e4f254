//! Time passed in: a [`Clock`] given to every control loop and protocol state machine, so the
//! same code runs on the wall clock against real drives and on simulated time in
//! deterministic tests. No library of the workspace reads `Instant::now()` itself.

#![warn(missing_docs)]

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A source of monotonic time, measured from the clock's own epoch.
pub trait Clock: Send + Sync {
    /// Time elapsed since the clock's epoch.
    fn now(&self) -> Duration;

    /// True for a clock that moves only when someone advances it. Waiting in the current
    /// thread for such a clock to reach a deadline would never end, so transports return at
    /// once instead of blocking (as `canopen`'s in-process bus does).
    fn is_simulated(&self) -> bool {
        false
    }
}

/// The wall clock: monotonic time since the clock was created.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    epoch: Instant,
}

impl SystemClock {
    /// A clock whose epoch is now.
    pub fn new() -> SystemClock {
        SystemClock {
            epoch: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        SystemClock::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        self.epoch.elapsed()
    }
}

/// Simulated time, shared by every clone and advanced explicitly (usually by the test or
/// the simulation loop). Starts at zero. Nanosecond resolution, good for 584 years.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    nanos: Arc<AtomicU64>,
}

impl SimClock {
    /// A clock at time zero.
    pub fn new() -> SimClock {
        SimClock::default()
    }

    /// Moves time forward by `dt` for every clone; saturates instead of wrapping.
    pub fn advance(&self, dt: Duration) {
        let dt = u64::try_from(dt.as_nanos()).unwrap_or(u64::MAX);
        // fetch_update with a saturating add never fails (the closure always returns Some).
        let _ = self
            .nanos
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                Some(n.saturating_add(dt))
            });
    }

    /// Moves time to `t` if `t` is later than now; time never goes backwards.
    pub fn advance_to(&self, t: Duration) {
        let t = u64::try_from(t.as_nanos()).unwrap_or(u64::MAX);
        self.nanos.fetch_max(t, Ordering::AcqRel);
    }
}

impl Clock for SimClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::Acquire))
    }

    fn is_simulated(&self) -> bool {
        true
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now(&self) -> Duration {
        (**self).now()
    }
    fn is_simulated(&self) -> bool {
        (**self).is_simulated()
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> Duration {
        (**self).now()
    }
    fn is_simulated(&self) -> bool {
        (**self).is_simulated()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_is_shared_and_monotonic() {
        let a = SimClock::new();
        let b = a.clone();
        assert_eq!(b.now(), Duration::ZERO);
        a.advance(Duration::from_millis(3));
        assert_eq!(b.now(), Duration::from_millis(3));
        b.advance_to(Duration::from_millis(2));
        assert_eq!(a.now(), Duration::from_millis(3), "never backwards");
        b.advance_to(Duration::from_millis(10));
        assert_eq!(a.now(), Duration::from_millis(10));
        assert!(a.is_simulated());
        assert!(!SystemClock::new().is_simulated());
    }

    #[test]
    fn system_clock_moves() {
        let c = SystemClock::new();
        let t0 = c.now();
        std::thread::sleep(Duration::from_millis(2));
        assert!(c.now() >= t0 + Duration::from_millis(2));
    }
}
