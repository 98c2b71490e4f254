//! Controller error frames written onto the test interface from a raw socket of their own:
//! the frames a CAN controller's kernel driver emits when its fault-confinement state changes
//! (linux/can/error.h), so the master's SocketCAN error path runs on a real kernel.
//!
//! On vcan nothing else produces them: vcan has no controller and no error counters. The
//! kernel does not refuse such a frame from userspace (`raw_sendmsg` and `can_send` check
//! size, MTU and interface type only), and its local loopback hands it to every other raw
//! socket on the interface whose error filter (`CAN_RAW_ERR_FILTER`) selects its class.
//! Every such socket: besides the master, the simulated arm's own `SocketCanBus` sees it too
//! (on a real bus each controller reports only its own state). Sockets without an error
//! filter, `candump` without `-e` among them, never see it.

use std::time::{Duration, Instant};

use socketcan::{CanErrorFrame, CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions};

use crate::{E2eError, vcan};

/// The data frame written just before each error frame, so a `candump` log (which does not
/// show error frames) marks where it went out: not a COB-ID of the arm (node heartbeats end at
/// 0x77F, LSS is 0x7E4/0x7E5) and not [`crate::candump::MARKER_ID`].
pub const INJECTION_MARKER_ID: u32 = 0x7FE;

// linux/can/error.h: error classes (in the identifier) and the controller status byte data[1].
const CAN_ERR_CRTL: u32 = 0x0000_0004;
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
const CAN_ERR_CRTL_ACTIVE: u8 = 0x40;

/// The controller state changes the tests report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerEvent {
    /// `CAN_ERR_CRTL`, `data[1]` = `CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE`: both
    /// error counters above 127.
    ErrorPassive,
    /// `CAN_ERR_CRTL`, `data[1]` = `CAN_ERR_CRTL_ACTIVE`: back to error-active.
    ErrorActive,
    /// `CAN_ERR_BUSOFF`: the transmit error counter passed 255.
    BusOff,
    /// `CAN_ERR_RESTARTED`: the controller restarted after bus-off.
    Restarted,
}

impl ControllerEvent {
    /// The error class bits (without `CAN_ERR_FLAG`) and the payload, as the kernel's CAN
    /// device layer fills them in.
    pub fn bits_and_data(self) -> (u32, [u8; 8]) {
        match self {
            ControllerEvent::ErrorPassive => (
                CAN_ERR_CRTL,
                [
                    0,
                    CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                ],
            ),
            ControllerEvent::ErrorActive => {
                (CAN_ERR_CRTL, [0, CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0])
            }
            ControllerEvent::BusOff => (CAN_ERR_BUSOFF, [0; 8]),
            ControllerEvent::Restarted => (CAN_ERR_RESTARTED, [0; 8]),
        }
    }
}

/// A raw socket on the test interface that writes error frames (and their markers), and a
/// second one, the witness, that receives the error frames back as every other error-filtered
/// socket does. The writer receives nothing (its filter drops every frame).
///
/// The witness is there because `write` returning does not mean the frame was delivered: the
/// kernel loops a frame back through `netif_rx`, whose receive work can wait (most likely for
/// ksoftirqd, which the tests' SCHED_FIFO processes starve on a loaded guest): delivery came
/// 39 to 430 ms after the write in runs on a busy host while the master kept running. Every
/// matching socket is served in the same receive pass, so once the witness has the frame the
/// master's socket has it too.
#[derive(Debug)]
pub struct ErrorInjector {
    socket: CanSocket,
    witness: CanSocket,
    iface: String,
}

impl ErrorInjector {
    /// Opens both sockets on [`vcan::iface`].
    pub fn open() -> Result<ErrorInjector, E2eError> {
        let iface = vcan::iface();
        let bus_err = |what: &str, e: std::io::Error| E2eError::Bus {
            iface: iface.clone(),
            message: format!("{what} (error injector socket): {e}"),
        };
        let socket = CanSocket::open(&iface).map_err(|e| bus_err("open", e))?;
        socket
            .set_filter_drop_all()
            .map_err(|e| bus_err("drop every received frame", e))?;
        let witness = CanSocket::open(&iface).map_err(|e| bus_err("open the witness", e))?;
        witness
            .set_filter_drop_all()
            .map_err(|e| bus_err("drop every data frame at the witness", e))?;
        witness
            .set_error_filter(CAN_ERR_CRTL | CAN_ERR_BUSOFF | CAN_ERR_RESTARTED)
            .map_err(|e| bus_err("subscribe the witness to controller errors", e))?;
        Ok(ErrorInjector {
            socket,
            witness,
            iface,
        })
    }

    fn bus_err(&self, message: String) -> E2eError {
        E2eError::Bus {
            iface: self.iface.clone(),
            message,
        }
    }

    /// Writes the marker data frame [`INJECTION_MARKER_ID`] with `tag` as its payload, so a
    /// `candump` log (which does not show error frames) marks a point of the injection.
    pub fn mark(&self, tag: u8) -> Result<(), E2eError> {
        let marker = socketcan::StandardId::new(INJECTION_MARKER_ID as u16)
            .and_then(|id| socketcan::CanDataFrame::new(id, &[tag]))
            .ok_or_else(|| {
                self.bus_err(format!("cannot build the marker {INJECTION_MARKER_ID:03X}"))
            })?;
        self.socket
            .write_frame(&CanFrame::Data(marker))
            .map_err(|e| self.bus_err(format!("writing the marker {INJECTION_MARKER_ID:03X}: {e}")))
    }

    /// Writes the marker `tag`, then the error frame of `event`.
    pub fn send(&self, event: ControllerEvent, tag: u8) -> Result<(), E2eError> {
        self.mark(tag)?;
        let (bits, data) = event.bits_and_data();
        let frame = CanErrorFrame::new_error(bits, &data)
            .map_err(|e| self.bus_err(format!("cannot build the {event:?} error frame: {e}")))?;
        self.socket
            .write_frame(&frame)
            .map_err(|e| self.bus_err(format!("writing the {event:?} error frame: {e}")))
    }

    /// Waits at most `timeout` until the witness receives the error frame of `event` (earlier
    /// error frames it still holds are skipped).
    pub fn await_delivery(
        &self,
        event: ControllerEvent,
        timeout: Duration,
    ) -> Result<(), E2eError> {
        let (bits, data) = event.bits_and_data();
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(self.bus_err(format!(
                    "the {event:?} error frame did not come back to the witness socket within \
                     {} ms",
                    timeout.as_millis()
                )));
            }
            match self.witness.read_frame_timeout(left) {
                Ok(CanFrame::Error(e)) if e.error_bits() == bits && e.data() == data => {
                    return Ok(());
                }
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e)
                    if e.kind() == std::io::ErrorKind::TimedOut
                        || e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => {
                    return Err(self.bus_err(format!("reading the witness socket: {e}")));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use canopen::BusState;
    use canopen::bus::bus_state_after_error;

    #[test]
    fn each_event_maps_to_the_state_the_master_reads_from_it() {
        let read = |from, event: ControllerEvent| {
            let (bits, data) = event.bits_and_data();
            let frame = CanErrorFrame::new_error(bits, &data).unwrap();
            bus_state_after_error(from, &frame.into_error())
        };
        use ControllerEvent::*;
        assert_eq!(
            read(BusState::ErrorActive, ErrorPassive),
            BusState::ErrorPassive
        );
        assert_eq!(
            read(BusState::ErrorPassive, ErrorActive),
            BusState::ErrorActive
        );
        assert_eq!(read(BusState::ErrorPassive, BusOff), BusState::BusOff);
        assert_eq!(read(BusState::BusOff, Restarted), BusState::ErrorActive);
        assert_eq!(ErrorPassive.bits_and_data().1[1], 0x30);
    }
}
