//! Which interface the tests use, where it is (host or QEMU guest, as tests/vcan/run.sh says),
//! and the lock that keeps tests sharing it from running at once.

use std::sync::{Mutex, MutexGuard, PoisonError};

use canopen::{BusError, SocketCanBus};

use crate::E2eError;

/// Every test shares one bus: one simulated arm, one master at a time.
static IFACE_LOCK: Mutex<()> = Mutex::new(());

/// Holds the bus for one test (a failed test before it does not poison it for the next).
pub fn serial() -> MutexGuard<'static, ()> {
    IFACE_LOCK.lock().unwrap_or_else(PoisonError::into_inner)
}

/// `MARCHA_VCAN_IFACE`, or `vcan0`.
pub fn iface() -> String {
    std::env::var("MARCHA_VCAN_IFACE").unwrap_or_else(|_| "vcan0".to_owned())
}

/// Where the figures were measured, for the lines the tests print: `host kernel 6.8.0, vcan0`
/// or `QEMU guest (TCG) kernel 6.1.0-58-amd64, vcan0`, from what tests/vcan/run.sh exports.
pub fn place() -> String {
    let kernel = std::env::var("MARCHA_VCAN_KERNEL").unwrap_or_else(|_| "?".to_owned());
    let iface = iface();
    match std::env::var("MARCHA_VCAN_WHERE").as_deref() {
        Ok("guest") => format!("QEMU guest (TCG) kernel {kernel}, {iface}"),
        Ok("host") => format!("host kernel {kernel}, {iface}"),
        _ => format!("{iface} (not run through tests/vcan: host or guest unknown)"),
    }
}

/// Opens the interface, failing with what to do when it does not exist.
pub fn open() -> Result<SocketCanBus, E2eError> {
    let name = iface();
    SocketCanBus::open(&name).map_err(|e| match e {
        BusError::NoSuchInterface { .. } => E2eError::NoInterface {
            iface: name.clone(),
            message: e.to_string(),
        },
        other => E2eError::Bus {
            iface: name.clone(),
            message: other.to_string(),
        },
    })
}
