//! The shared transport suite: what every [`CanBus`] implementation must do, written once and
//! run on the in-process bus in the unit tests and on SocketCAN (`vcan0`) in `tests/vcan.rs`.
//! It returns errors instead of panicking so it can live in the library and serve other
//! transports too.

use std::time::Duration;

use super::{BusState, CanBus, Filter};
use crate::frame::CanFrame;
use crate::id::CobId;

/// One check of the suite failed.
#[derive(Debug, thiserror::Error)]
#[error("transport check `{check}` failed on {a} -> {b}: {detail}")]
pub struct ConformanceError {
    /// Name of the failed check.
    pub check: &'static str,
    /// Name of the sending endpoint.
    pub a: String,
    /// Name of the receiving endpoint.
    pub b: String,
    /// What was expected and what was seen.
    pub detail: String,
}

/// A check over two endpoints on the same bus. `wait` bounds every receive that expects a
/// frame; a simulated-clock bus returns at once anyway.
pub type Check = fn(&mut dyn CanBus, &mut dyn CanBus, Duration) -> Result<(), String>;

/// Every check, by name.
pub const CHECKS: [(&str, Check); 8] = [
    ("delivers a frame to the other endpoint", delivers),
    ("never echoes to the sender", no_echo),
    ("keeps order over 100 frames", keeps_order),
    ("carries every length 0..=8 exactly", every_length),
    ("works in both directions", both_directions),
    ("acceptance filters select frames", filters),
    ("an empty filter list receives nothing", empty_filter_list),
    ("polls and times out without error", polls_and_times_out),
];

/// Runs every check on the pair `a`, `b` (two endpoints of one otherwise quiet bus).
pub fn run_all(
    a: &mut dyn CanBus,
    b: &mut dyn CanBus,
    wait: Duration,
) -> Result<(), ConformanceError> {
    for (name, check) in CHECKS {
        drain(a)
            .and_then(|()| drain(b))
            .and_then(|()| check(a, b, wait))
            .map_err(|detail| ConformanceError {
                check: name,
                a: a.name().to_owned(),
                b: b.name().to_owned(),
                detail,
            })?;
        // Leave the pair as the next check expects it.
        let reset = [Filter::ACCEPT_ALL];
        a.set_filters(&reset).map_err(|e| e.to_string()).ok();
        b.set_filters(&reset).map_err(|e| e.to_string()).ok();
    }
    Ok(())
}

/// How long to listen when no frame should come: short, the frame would be there by then.
fn quiet(wait: Duration) -> Duration {
    wait.min(Duration::from_millis(30))
}

fn drain(bus: &mut dyn CanBus) -> Result<(), String> {
    for _ in 0..10_000 {
        match bus.recv(Duration::ZERO) {
            Ok(Some(_)) => {}
            Ok(None) => return Ok(()),
            Err(e) => return Err(format!("draining: {e}")),
        }
    }
    Err("bus never went quiet while draining".to_owned())
}

fn frame(id: u16, data: &[u8]) -> Result<CanFrame, String> {
    let id = CobId::new(id).ok_or_else(|| format!("bad test id {id:#x}"))?;
    CanFrame::new(id, data).map_err(|e| e.to_string())
}

fn send(bus: &mut dyn CanBus, f: &CanFrame) -> Result<(), String> {
    bus.send(f).map_err(|e| format!("sending {f}: {e}"))
}

fn expect_frame(bus: &mut dyn CanBus, want: &CanFrame, wait: Duration) -> Result<(), String> {
    match bus.recv(wait) {
        Ok(Some(got)) if got == *want => Ok(()),
        Ok(Some(got)) => Err(format!("expected {want}, received {got}")),
        Ok(None) => Err(format!("expected {want}, received nothing within {wait:?}")),
        Err(e) => Err(format!("expected {want}, recv failed: {e}")),
    }
}

fn expect_nothing(bus: &mut dyn CanBus, wait: Duration, why: &str) -> Result<(), String> {
    match bus.recv(quiet(wait)) {
        Ok(None) => Ok(()),
        Ok(Some(got)) => Err(format!("{why}, but received {got}")),
        Err(e) => Err(format!("{why}, recv failed: {e}")),
    }
}

fn delivers(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    let f = frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF])?;
    send(a, &f)?;
    expect_frame(b, &f, wait)?;
    if a.state() != BusState::ErrorActive {
        return Err(format!("sender reports {} on a healthy bus", a.state()));
    }
    Ok(())
}

fn no_echo(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    let f = frame(0x124, &[1])?;
    send(a, &f)?;
    expect_frame(b, &f, wait)?;
    expect_nothing(a, wait, "the sender must not see its own frame")
}

fn keeps_order(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    let frames: Vec<CanFrame> = (0..100u16)
        .map(|i| {
            // Identifiers go down while the sequence goes up: arbitration order must not
            // reorder frames sent one after another from one node.
            let id = 0x700 - i;
            let len = usize::from(i % 9);
            let data: Vec<u8> = (0..len).map(|k| (i as u8).wrapping_add(k as u8)).collect();
            frame(id, &data)
        })
        .collect::<Result<_, _>>()?;
    for f in &frames {
        send(a, f)?;
    }
    for (i, f) in frames.iter().enumerate() {
        expect_frame(b, f, wait).map_err(|e| format!("frame #{i}: {e}"))?;
    }
    expect_nothing(b, wait, "exactly 100 frames were sent")
}

fn every_length(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    let payload = [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88];
    for len in 0..=8 {
        let f = frame(0x7FF, &payload[..len])?;
        send(a, &f)?;
        expect_frame(b, &f, wait)?;
    }
    Ok(())
}

fn both_directions(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    let fa = frame(0x601, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0])?;
    let fb = frame(0x581, &[0x4B, 0x41, 0x60, 0, 0x37, 0x02, 0, 0])?;
    send(a, &fa)?;
    expect_frame(b, &fa, wait)?;
    send(b, &fb)?;
    expect_frame(a, &fb, wait)
}

fn filters(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    b.set_filters(&[
        Filter {
            id: 0x181,
            mask: 0x7FF,
        },
        // Every heartbeat: 0x700..=0x77F.
        Filter {
            id: 0x700,
            mask: 0x780,
        },
    ])
    .map_err(|e| format!("set_filters: {e}"))?;
    let sent = [
        frame(0x181, &[1])?,
        frame(0x182, &[2])?,
        frame(0x705, &[0x05])?,
        frame(0x601, &[3])?,
        frame(0x77F, &[0x7F])?,
        frame(0x080, &[])?,
    ];
    for f in &sent {
        send(a, f)?;
    }
    expect_frame(b, &sent[0], wait)?;
    expect_frame(b, &sent[2], wait)?;
    expect_frame(b, &sent[4], wait)?;
    expect_nothing(b, wait, "0x182, 0x601 and 0x080 do not pass the filters")?;
    b.set_filters(&[Filter::ACCEPT_ALL])
        .map_err(|e| format!("set_filters: {e}"))?;
    send(a, &sent[5])?;
    expect_frame(b, &sent[5], wait)
}

fn empty_filter_list(a: &mut dyn CanBus, b: &mut dyn CanBus, wait: Duration) -> Result<(), String> {
    b.set_filters(&[])
        .map_err(|e| format!("set_filters: {e}"))?;
    send(a, &frame(0x100, &[9])?)?;
    expect_nothing(b, wait, "an empty filter list receives nothing")
}

fn polls_and_times_out(
    a: &mut dyn CanBus,
    b: &mut dyn CanBus,
    wait: Duration,
) -> Result<(), String> {
    match b.recv(Duration::ZERO) {
        Ok(None) => {}
        other => return Err(format!("poll of an empty queue gave {other:?}")),
    }
    expect_nothing(b, wait, "nothing was sent")?;
    // A frame sent after a timed-out wait is still delivered.
    let f = frame(0x200, &[7, 7])?;
    send(a, &f)?;
    expect_frame(b, &f, wait)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::InProcessBus;
    use crate::{SimClock, SystemClock};

    #[test]
    fn in_process_bus_passes_on_simulated_time() {
        let bus = InProcessBus::new(SimClock::new());
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        // A third listener must not disturb anything.
        let _c = bus.endpoint();
        run_all(&mut a, &mut b, Duration::from_secs(1)).unwrap();
    }

    #[test]
    fn in_process_bus_passes_on_wall_clock_with_latency() {
        let bus = InProcessBus::new(SystemClock::new());
        bus.set_latency(Duration::from_micros(200));
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        run_all(&mut a, &mut b, Duration::from_secs(1)).unwrap();
    }

    #[test]
    fn the_suite_catches_a_lossy_bus() {
        let bus = InProcessBus::new(SimClock::new());
        bus.set_loss(0.5, 1);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        let err = run_all(&mut a, &mut b, Duration::from_millis(10)).unwrap_err();
        assert!(err.to_string().contains("inproc0 -> inproc1"), "{err}");
    }
}
