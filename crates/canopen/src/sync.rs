//! SYNC (CiA 301 7.2.5): the frame, with its optional counter, and the producer the master
//! runs once per control cycle.

use std::time::Duration;

use crate::decode::DecodeError;
use crate::frame::CanFrame;
use crate::id::CobId;

/// A SYNC frame: no data, or one counter byte 1..=240.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sync {
    /// The counter, when the producer runs one (0x1019 > 1).
    pub counter: Option<u8>,
}

impl Sync {
    /// The frame on `cob` (normally [`CobId::SYNC`]).
    pub fn to_frame(self, cob: CobId) -> CanFrame {
        match self.counter {
            Some(c) => CanFrame::with_data(cob, [c]),
            None => CanFrame::with_data(cob, []),
        }
    }

    /// Parses the data of a frame received on the SYNC COB-ID.
    pub fn decode(frame: &CanFrame) -> Result<Sync, DecodeError> {
        match *frame.data() {
            [] => Ok(Sync { counter: None }),
            [c @ 1..=240] => Ok(Sync { counter: Some(c) }),
            [c] => Err(DecodeError::Value {
                frame: *frame,
                what: "SYNC counter",
                value: u32::from(c),
            }),
            _ => Err(DecodeError::Length {
                frame: *frame,
                expected: "0 or 1",
            }),
        }
    }
}

/// A SYNC counter overflow value (0x1019) outside 0 and 2..=240.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("SYNC counter overflow {value} is invalid: use 0 (no counter) or 2..=240")]
pub struct BadSyncOverflow {
    /// The value given: 1 or 241..=255.
    pub value: u8,
}

/// Sends SYNC every communication cycle period (0x1006).
#[derive(Debug, Clone)]
pub struct SyncProducer {
    cob: CobId,
    period: Duration,
    overflow: u8,
    counter: u8,
    next: Duration,
}

impl SyncProducer {
    /// A producer on 0x080 with `period`, first SYNC at `start`, without counter.
    pub fn new(period: Duration, start: Duration) -> SyncProducer {
        SyncProducer {
            cob: CobId::SYNC,
            period,
            overflow: 0,
            counter: 1,
            next: start,
        }
    }

    /// Adds the counter: it runs 1..=`overflow` then starts over at 1 (0x1019).
    pub fn with_counter(mut self, overflow: u8) -> Result<SyncProducer, BadSyncOverflow> {
        if overflow == 1 || overflow > 240 {
            return Err(BadSyncOverflow { value: overflow });
        }
        self.overflow = overflow;
        self.counter = 1;
        Ok(self)
    }

    /// The SYNC frame when one is due at `now`. A late caller gets one SYNC, and the cycle
    /// stays on its original grid.
    pub fn poll(&mut self, now: Duration) -> Option<CanFrame> {
        if now < self.next {
            return None;
        }
        self.next = next_on_grid(self.next, self.period, now);
        Some(self.produce())
    }

    /// A SYNC now, regardless of the period (for a master that paces cycles itself).
    pub fn produce(&mut self) -> CanFrame {
        let counter = (self.overflow > 0).then_some(self.counter);
        if self.overflow > 0 {
            self.counter = if self.counter >= self.overflow {
                1
            } else {
                self.counter + 1
            };
        }
        Sync { counter }.to_frame(self.cob)
    }
}

/// The first instant of the grid `start + k * period` (k >= 1) after `now`, for a producer
/// whose slot `start <= now` just fired; computed, not stepped, so a caller that polls
/// after a long pause does not loop through every missed slot.
pub(crate) fn next_on_grid(start: Duration, period: Duration, now: Duration) -> Duration {
    let p = period.as_nanos();
    if p == 0 {
        // A zero period fires on every poll.
        return now;
    }
    let missed = now.saturating_sub(start).as_nanos() / p + 1;
    let step = missed.saturating_mul(p);
    start.saturating_add(Duration::from_nanos(
        u64::try_from(step).unwrap_or(u64::MAX),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sync_frames_are_byte_exact() {
        assert_eq!(
            Sync { counter: None }.to_frame(CobId::SYNC).to_string(),
            "080#"
        );
        assert_eq!(
            Sync { counter: Some(7) }.to_frame(CobId::SYNC).to_string(),
            "080#07"
        );
        let d = |b: &[u8]| Sync::decode(&CanFrame::from_raw(0x80, b).unwrap());
        assert_eq!(d(&[]), Ok(Sync { counter: None }));
        assert_eq!(d(&[240]), Ok(Sync { counter: Some(240) }));
        assert!(matches!(d(&[0]), Err(DecodeError::Value { .. })));
        assert!(matches!(d(&[241]), Err(DecodeError::Value { .. })));
        assert!(matches!(d(&[1, 2]), Err(DecodeError::Length { .. })));
    }

    #[test]
    fn grid_catch_up_is_computed() {
        let ms = Duration::from_millis;
        assert_eq!(next_on_grid(ms(0), ms(4), ms(0)), ms(4));
        assert_eq!(next_on_grid(ms(0), ms(4), ms(3)), ms(4));
        assert_eq!(next_on_grid(ms(0), ms(4), ms(4)), ms(8));
        assert_eq!(next_on_grid(ms(1), ms(4), ms(10)), ms(13));
        // A day late with a 1 ms period: one step, not 86 million.
        let day = Duration::from_secs(86_400);
        assert_eq!(next_on_grid(ms(0), ms(1), day), day + ms(1));
        assert_eq!(next_on_grid(ms(0), Duration::ZERO, ms(7)), ms(7));
    }

    #[test]
    fn producer_keeps_the_grid_and_wraps_the_counter() {
        let ms = Duration::from_millis;
        let mut p = SyncProducer::new(ms(4), ms(0)).with_counter(3).unwrap();
        let mut got = Vec::new();
        for t in 0..=20 {
            if let Some(f) = p.poll(ms(t)) {
                got.push((t, f.data().to_vec()));
            }
        }
        assert_eq!(
            got,
            [
                (0, vec![1]),
                (4, vec![2]),
                (8, vec![3]),
                (12, vec![1]),
                (16, vec![2]),
                (20, vec![3])
            ]
        );
        assert_eq!(
            SyncProducer::new(ms(1), ms(0)).with_counter(1).unwrap_err(),
            BadSyncOverflow { value: 1 }
        );
        assert!(SyncProducer::new(ms(1), ms(0)).with_counter(241).is_err());
        let mut plain = SyncProducer::new(ms(10), ms(5));
        assert_eq!(plain.poll(ms(4)), None);
        assert_eq!(plain.poll(ms(27)).unwrap().to_string(), "080#");
        assert_eq!(plain.poll(ms(34)), None);
        assert!(plain.poll(ms(35)).is_some());
    }
}
