//! The refresh shortcuts (`write_actuals` putting only what changed, `handle_frame` skipping
//! the refresh when nothing happened) leave the dictionary, the frames and the state exactly
//! as refreshing every entry on every call did.

use std::time::Duration;

use canopen::{CanFrame, CobId};

use super::*;
use crate::config::SimConfig;

const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/arm/manfred.toml");

/// The same drive twice: `fast` as the sim runs it, `full` with its refresh state forgotten
/// before every call (every entry written every time, no frame skipped).
struct Pair {
    fast: Drive,
    full: Drive,
    calls: usize,
    skipped_puts: bool,
    /// Power states the drive went through, in order, without repeats.
    states: Vec<PowerState>,
}

impl Pair {
    fn new() -> Pair {
        let (config, _) = SimConfig::load(CONFIG).unwrap();
        Pair {
            fast: Drive::new(&config, 0).unwrap(),
            full: Drive::new(&config, 0).unwrap(),
            calls: 0,
            skipped_puts: false,
            states: Vec::new(),
        }
    }

    fn run(&mut self, what: &str, call: impl Fn(&mut Drive)) {
        self.full.written = None;
        self.full.fresh = None;
        if self.fast.written.is_some() {
            self.skipped_puts = true;
        }
        call(&mut self.fast);
        call(&mut self.full);
        self.calls += 1;
        let at = format!("call {} ({what})", self.calls);
        assert_eq!(self.fast.dictionary(), self.full.dictionary(), "{at}");
        let frames: Vec<CanFrame> = self.fast.drain_frames().collect();
        let expected: Vec<CanFrame> = self.full.drain_frames().collect();
        assert_eq!(frames, expected, "{at}");
        assert_eq!(self.fast.statusword(), self.full.statusword(), "{at}");
        assert_eq!(self.fast.state(), self.full.state(), "{at}");
        assert_eq!(self.fast.torque(), self.full.torque(), "{at}");
        if self.states.last() != Some(&self.fast.state()) {
            self.states.push(self.fast.state());
        }
    }
}

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(CobId::new(id).unwrap(), data).unwrap()
}

/// Encoder reading `k` (changes only every third millisecond, as several frames arrive
/// between two physics steps).
fn reading(k: u64) -> Measured {
    let increments = i32::try_from(k / 3).unwrap() * 37 - 500;
    Measured {
        increments,
        q: f64::from(increments) * 1e-5,
        velocity_increments: 11 * (i32::try_from(k / 3).unwrap() % 5),
        qd: 1e-4,
    }
}

#[test]
fn shortcuts_match_refreshing_everything() {
    let mut p = Pair::new();
    let node = u16::from(p.fast.node_id().get());
    let other = node % 6 + 1;
    let m0 = reading(0);
    p.run("boot", |d| d.boot(Duration::ZERO, &m0));
    for ms in 0..700u64 {
        let now = Duration::from_millis(ms);
        let m = reading(ms);
        p.run("control", |d| {
            d.control(now, &m);
        });
        // Now and then a frame comes straight after the loop ran, with no refresh between.
        if !ms.is_multiple_of(5) {
            p.run("refresh", |d| d.write_actuals(&m));
        }
        let mut frames = Vec::new();
        match ms {
            1 | 420 => frames.push(frame(0x000, &[0x01, 0x00])),
            // SDO upload of 0x6041, a refused download to it, an upload of 0x6064.
            300 => frames.push(frame(0x600 + node, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0])),
            310 => frames.push(frame(0x600 + node, &[0x2B, 0x41, 0x60, 0, 0, 0, 0, 0])),
            320 => frames.push(frame(0x600 + node, &[0x40, 0x64, 0x60, 0, 0, 0, 0, 0])),
            // Reset node: the dictionary back to defaults.
            400 => frames.push(frame(0x000, &[0x81, node as u8])),
            // Two heartbeats of the master (0x7F), then none: lost in a poll at 650 ms.
            450 | 500 => frames.push(frame(0x77F, &[0x05])),
            _ => {}
        }
        if ms.is_multiple_of(4) {
            let cw: u16 = match ms % 400 {
                0..=20 => 0x06,
                21..=40 => 0x07,
                _ => 0x0F,
            };
            let mode: u8 = if ms < 200 { 10 } else { 8 };
            let target = reading(ms + 40).increments;
            let mut r1 = [0u8; 7];
            r1[..2].copy_from_slice(&cw.to_le_bytes());
            r1[2] = mode;
            r1[3..].copy_from_slice(&target.to_le_bytes());
            let torque = i16::try_from(ms % 97).unwrap() - 40;
            let mut r2 = [0u8; 8];
            r2[..2].copy_from_slice(&torque.to_le_bytes());
            frames.push(frame(0x080, &[]));
            frames.push(frame(0x200 + other, &r1));
            frames.push(frame(0x200 + node, &r1));
            frames.push(frame(0x300 + node, &r2));
            frames.push(frame(0x300 + other, &r2));
        }
        for f in &frames {
            p.run("frame", |d| d.handle_frame(f, now, &m));
        }
        p.run("poll", |d| d.poll(now, &m));
        p.run("refresh after poll", |d| d.write_actuals(&m));
        if ms == 680 {
            p.run("bus off", |d| d.bus_off(now, &m));
        }
    }
    assert_eq!(p.fast.error_code(), emcy::code::HEARTBEAT);
    p.run("power loss", |d| d.power_loss());
    let m = reading(0);
    p.run("refresh", |d| d.write_actuals(&m));
    assert!(p.skipped_puts);
    // Enabled, reset by NMT, enabled again, faulted by the master's lost heartbeat (0x6007 =
    // 1; the bus-off after it finds the drive in fault), powered off.
    use PowerState::*;
    let enable = [
        SwitchOnDisabled,
        ReadyToSwitchOn,
        SwitchedOn,
        OperationEnabled,
    ];
    let end = [FaultReactionActive, Fault, NotReadyToSwitchOn];
    assert_eq!(p.states, [&enable[..], &enable[..], &end[..]].concat());
}
