//! The SocketCAN transport on a real kernel vcan interface, and interplay with can-utils.
//!
//! Runs only with `--features vcan`, on a machine (or the tests/vcan QEMU guest) where the
//! interface exists: `ip link add dev vcan0 type vcan && ip link set up vcan0`. The interface
//! name comes from `MARCHA_VCAN_IFACE` (default `vcan0`). A missing interface or missing
//! can-utils FAILS these tests with a message saying what to do; they never skip.

// A test file: failing loudly is the point.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use canopen::bus::conformance;
use canopen::{BusError, CanBus, CanFrame, CobId, Filter, SocketCanBus};

/// Every test here shares one interface: run them one at a time so none sees another's
/// frames.
static IFACE_LOCK: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    IFACE_LOCK.lock().unwrap_or_else(PoisonError::into_inner)
}

fn iface() -> String {
    std::env::var("MARCHA_VCAN_IFACE").unwrap_or_else(|_| "vcan0".to_owned())
}

fn open() -> SocketCanBus {
    let name = iface();
    match SocketCanBus::open(&name) {
        Ok(bus) => bus,
        Err(e @ BusError::NoSuchInterface { .. }) => panic!(
            "the vcan tests need the CAN interface {name:?}, which does not exist ({e}).\n\
             Create it with `ip link add dev {name} type vcan && ip link set up {name}` \
             (needs a kernel with CAN; where the host has none, run these tests in the \
             tests/vcan QEMU harness), or set MARCHA_VCAN_IFACE. These tests never skip."
        ),
        Err(e) => panic!("opening {name:?} failed: {e}"),
    }
}

/// Spawns a can-utils tool, failing with a clear message when it is not installed.
fn spawn(tool: &str, args: &[&str]) -> Child {
    Command::new(tool)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot run `{tool}` ({e}): install can-utils (apt-get install can-utils)")
        })
}

/// Waits for `child` at most `limit`, killing it when it overstays; returns (exited in time,
/// stdout, stderr).
fn wait_bounded(mut child: Child, limit: Duration) -> (bool, String, String) {
    let deadline = Instant::now() + limit;
    let exited = loop {
        match child.try_wait() {
            Ok(Some(_)) => break true,
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                break false;
            }
        }
    };
    let mut out = String::new();
    let mut err = String::new();
    if let Some(mut s) = child.stdout.take() {
        let _ = s.read_to_string(&mut out);
    }
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut err);
    }
    (exited, out, err)
}

#[test]
fn transport_suite_passes_on_vcan() {
    let _g = serial();
    let mut a = open();
    let mut b = open();
    conformance::run_all(&mut a, &mut b, Duration::from_secs(2)).unwrap();
}

#[test]
fn a_frame_sent_by_cansend_is_received() {
    let _g = serial();
    let mut bus = open();
    bus.set_filters(&[Filter::exact(CobId::new(0x123).unwrap())])
        .unwrap();
    let child = spawn("cansend", &[&iface(), "123#DEADBEEF01"]);
    let (exited, _out, err) = wait_bounded(child, Duration::from_secs(10));
    assert!(exited, "cansend did not finish within 10 s: {err}");
    let got = bus.recv(Duration::from_secs(2)).unwrap();
    let want = CanFrame::new(CobId::new(0x123).unwrap(), &[0xDE, 0xAD, 0xBE, 0xEF, 0x01]).unwrap();
    assert_eq!(got, Some(want), "cansend stderr: {err}");
}

#[test]
fn our_frames_are_seen_by_candump() {
    let _g = serial();
    let mut bus = open();
    let name = iface();
    // candump exits after 3 frames with id 0x7E5; `-L` prints `(time) iface 7E5#...`.
    let filter = format!("{name},7E5:7FF");
    let child = spawn("candump", &["-L", "-n", "3", &filter]);
    // candump needs a moment to bind; keep sending numbered frames until it has seen three.
    let id = CobId::new(0x7E5).unwrap();
    let start = Instant::now();
    let mut child = Some(child);
    let mut seq: u8 = 0;
    let mut result = None;
    while start.elapsed() < Duration::from_secs(10) {
        let f = CanFrame::new(id, &[seq, 0xA5, seq.wrapping_mul(3)]).unwrap();
        bus.send(&f).unwrap();
        seq = seq.wrapping_add(1);
        std::thread::sleep(Duration::from_millis(50));
        if let Some(c) = child.as_mut()
            && let Ok(Some(_)) = c.try_wait()
        {
            result = child
                .take()
                .map(|c| wait_bounded(c, Duration::from_secs(1)));
            break;
        }
    }
    let (exited, out, err) = match (result, child) {
        (Some(r), _) => r,
        (None, Some(c)) => wait_bounded(c, Duration::ZERO),
        (None, None) => unreachable!(),
    };
    assert!(
        exited,
        "candump did not see 3 frames within 10 s; stderr: {err}"
    );
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 3, "candump output:\n{out}");
    // The three frames candump saw are consecutive frames of ours, byte for byte.
    let payloads: Vec<String> = lines
        .iter()
        .map(|l| {
            let field = l.split_whitespace().nth(2).unwrap_or("");
            let (fid, data) = field.split_once('#').unwrap_or(("", ""));
            assert_eq!(fid, "7E5", "line {l:?}");
            assert!(l.contains(&name), "line {l:?} names the interface");
            data.to_owned()
        })
        .collect();
    let first = u8::from_str_radix(&payloads[0][..2], 16).unwrap();
    for (k, p) in payloads.iter().enumerate() {
        let s = first.wrapping_add(k as u8);
        assert_eq!(*p, format!("{:02X}A5{:02X}", s, s.wrapping_mul(3)));
    }
}

/// A CiA 402 device node in a thread on one socket, the master's blocking helpers on
/// another: segmented SDO and the bring-up to operation enabled over the kernel's bus.
#[test]
fn sdo_and_bring_up_over_vcan() {
    use canopen::cia402::device::{self as drive, Drive402};
    use canopen::cia402::master::enable_operation;
    use canopen::cia402::{Mode, obj};
    use canopen::od::comm::{self, CommProfile};
    use canopen::{Clock, DeviceNode, NodeId, Outbox, SdoClient, SystemClock};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    let _g = serial();
    let id = NodeId::new(9).unwrap();
    let name = "vcan drive nine, segmented";
    let mut dev_bus = open();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let device = std::thread::spawn(move || {
        let clock = SystemClock::new();
        let od = drive::dictionary(
            id,
            &CommProfile {
                device_name: name.into(),
                ..CommProfile::default()
            },
            &[Mode::CyclicSyncPosition],
            1000,
        );
        let mut node = DeviceNode::new(id, od);
        node.set_write_guard(drive::write_guard());
        let mut drive = Drive402::new();
        let mut out = Outbox::new();
        node.start(clock.now(), &mut out);
        drive.machine().init_complete();
        drive.update(node.od_mut());
        while !stop2.load(Ordering::Acquire) {
            if let Some(f) = dev_bus.recv(Duration::from_millis(5)).unwrap() {
                node.handle_frame(&f, clock.now(), &mut out);
            }
            drive.update(node.od_mut());
            node.poll(clock.now(), &mut out);
            for f in out.frames.drain(..) {
                dev_bus.send(&f).unwrap();
            }
            out.events.clear();
        }
    });
    let mut master = open();
    let clock = SystemClock::new();
    // Emulated guests are slow: allow generous SDO timeouts.
    let mut sdo = SdoClient::new(id).with_timeout(Duration::from_secs(2));
    let got = sdo.read_string(&mut master, &clock, comm::DEVICE_NAME);
    let enabled = enable_operation(&mut master, &clock, &mut sdo, Duration::from_secs(10));
    let sw = sdo.read::<u16>(&mut master, &clock, obj::STATUSWORD);
    stop.store(true, Ordering::Release);
    device.join().unwrap();
    assert_eq!(got.unwrap(), name);
    enabled.unwrap();
    assert_eq!(sw.unwrap() & 0x6F, 0x27);
}
