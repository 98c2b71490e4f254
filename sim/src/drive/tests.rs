//! The refresh shortcuts (`write_actuals` putting only what changed, `handle_frame` skipping
//! the refresh when nothing happened) and the loop's copy of its dictionary entries leave the
//! dictionary, the frames and the state exactly as refreshing every entry on every call and
//! reading the dictionary in every substep did.

use std::time::Duration;

use canopen::{CanFrame, CobId};

use super::*;
use crate::config::SimConfig;

const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/arm/manfred.toml");

/// The same drive twice: `fast` as the sim runs it, `full` with its refresh state forgotten
/// before every call (every entry written every time, no frame skipped) and no copy of the
/// loop's entries (the dictionary read each time).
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
        let (mut config, _) = SimConfig::load(CONFIG).unwrap();
        // Absolute: the software limits this exercises are on from power-up.
        config.joints[0].encoder = arm_model::Encoder::Absolute;
        Pair {
            fast: Drive::new(&config, 0).unwrap(),
            full: Drive::new(&config, 0).unwrap(),
            calls: 0,
            skipped_puts: false,
            states: Vec::new(),
        }
    }

    /// Makes `call` on both, compares them, returns the frames they sent.
    fn run(&mut self, what: &str, call: impl Fn(&mut Drive)) -> Vec<CanFrame> {
        self.full.written = None;
        self.full.fresh = None;
        self.full.entries = None;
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
        frames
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

/// An expedited SDO download of `value` (little endian, 1 to 4 bytes) to `addr` of `node`.
fn download(node: u16, addr: ObjectAddr, value: &[u8]) -> CanFrame {
    let n = u8::try_from(4 - value.len()).unwrap();
    let [lo, hi] = addr.index.0.to_le_bytes();
    let mut data = [0x23 | (n << 2), lo, hi, addr.sub.0, 0, 0, 0, 0];
    data[4..4 + value.len()].copy_from_slice(value);
    frame(0x600 + node, &data)
}

/// Every entry the loop keeps a copy of, written by SDO (between the RPDOs that write some
/// of them) in CST, CSV and CSP, with a reset node between, and a quick stop whose torque
/// bias comes from the RPDO applied at the same SYNC: the drive acts as one that reads the
/// dictionary in every substep. Fails if a write or a reset does not reach the copy before
/// the drive reads it.
#[test]
fn the_loop_follows_every_write_to_its_entries() {
    let mut p = Pair::new();
    let node = u16::from(p.fast.node_id().get());
    let m0 = reading(0);
    p.run("boot", |d| d.boot(Duration::ZERO, &m0));
    let sdo = |ms| match ms {
        // CST: the torque limit, the offset, the setpoint.
        100 => Some(download(node, obj::MAX_TORQUE, &20u16.to_le_bytes())),
        120 => Some(download(node, obj::TORQUE_OFFSET, &15i16.to_le_bytes())),
        141 => Some(download(node, obj::TARGET_TORQUE, &(-30i16).to_le_bytes())),
        // CSV: the setpoint, then a lower position limit above the joint (a fault).
        200 => Some(download(node, obj::TARGET_VELOCITY, &5000i32.to_le_bytes())),
        250 => Some(download(
            node,
            obj::SOFTWARE_LIMIT_MIN,
            &5000i32.to_le_bytes(),
        )),
        // After a reset, CSV again: an upper limit below the joint.
        400 => Some(download(
            node,
            obj::SOFTWARE_LIMIT_MAX,
            &1000i32.to_le_bytes(),
        )),
        // After another, CSP: a following error window and timeout that trip.
        600 => Some(download(
            node,
            obj::FOLLOWING_ERROR_WINDOW,
            &5u32.to_le_bytes(),
        )),
        610 => Some(download(
            node,
            obj::FOLLOWING_ERROR_TIMEOUT,
            &2u16.to_le_bytes(),
        )),
        _ => None,
    };
    let mut acks = 0;
    let mut torques = Vec::new();
    let mut errors = Vec::new();
    for ms in 0..900u64 {
        let now = Duration::from_millis(ms);
        // Moving at 1 rad/s for the quick stop: its ramp (10 rad/s^2) lasts 100 ms.
        let m = match ms {
            770.. => Measured {
                qd: 1.0,
                ..reading(ms)
            },
            _ => reading(ms),
        };
        p.run("control", |d| {
            d.control(now, &m);
        });
        torques.push((ms, p.fast.torque()));
        let mut frames = Vec::new();
        match ms {
            1 | 302 | 502 | 702 => frames.push(frame(0x000, &[0x01, 0x00])),
            300 | 500 | 700 => {
                errors.push(p.fast.error_code());
                frames.push(frame(0x000, &[0x81, node as u8]));
            }
            _ => {}
        }
        frames.extend(sdo(ms));
        if ms.is_multiple_of(4) {
            // Each phase enables the drive from its start (the boot, each reset).
            let since = ms
                - [0, 302, 502, 702]
                    .into_iter()
                    .filter(|&t| t <= ms)
                    .max()
                    .unwrap();
            let cw: u16 = match since {
                0..=20 => 0x06,
                21..=40 => 0x07,
                // The last phase ends in a quick stop.
                _ if ms >= 780 => 0x02,
                _ => 0x0F,
            };
            let mode: u8 = match ms {
                0..150 | 700.. => 10,
                150..500 => 9,
                _ => 8,
            };
            let mut r1 = [0u8; 7];
            r1[..2].copy_from_slice(&cw.to_le_bytes());
            r1[2] = mode;
            r1[3..].copy_from_slice(&reading(ms + 40).increments.to_le_bytes());
            let torque = i16::try_from(ms % 97).unwrap() - 40;
            let mut r2 = [0u8; 8];
            r2[..2].copy_from_slice(&torque.to_le_bytes());
            let offset = i16::try_from(ms % 11).unwrap() - 5;
            r2[2..4].copy_from_slice(&offset.to_le_bytes());
            r2[4..].copy_from_slice(&(-2000i32).to_le_bytes());
            frames.push(frame(0x080, &[]));
            frames.push(frame(0x200 + node, &r1));
            frames.push(frame(0x300 + node, &r2));
        }
        for f in &frames {
            let sent = p.run("frame", |d| d.handle_frame(f, now, &m));
            acks += sent
                .iter()
                .filter(|r| r.id().raw() == 0x580 + node && r.data()[0] == 0x60)
                .count();
        }
        p.run("poll", |d| d.poll(now, &m));
        p.run("refresh", |d| d.write_actuals(&m));
    }
    assert_eq!(acks, 8, "every download taken");
    // The SDO limit held the torque to 20 per mille from its write to the end of CST.
    let limit = p.fast.params.scale.torque_from_drive(20);
    let between = |a, b| torques.iter().filter(move |(ms, _)| (a..b).contains(ms));
    assert!(between(101, 150).all(|(_, t)| t.abs() <= limit + 1e-12));
    assert!(between(101, 150).any(|(_, t)| (t.abs() - limit).abs() < 1e-12));
    assert!(between(60, 100).any(|(_, t)| t.abs() > limit));
    errors.push(p.fast.error_code());
    let limit_fault = emcy::code::POSITION_LIMIT;
    assert_eq!(
        errors,
        [limit_fault, limit_fault, emcy::code::FOLLOWING_ERROR, 0]
    );
    use PowerState::*;
    let cycle = [
        SwitchOnDisabled,
        ReadyToSwitchOn,
        SwitchedOn,
        OperationEnabled,
        FaultReactionActive,
        Fault,
    ];
    let stop = [QuickStopActive, SwitchOnDisabled];
    assert_eq!(
        p.states,
        [&cycle[..], &cycle, &cycle, &cycle[..4], &stop].concat()
    );
}
