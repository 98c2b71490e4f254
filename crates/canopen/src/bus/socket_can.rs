//! The SocketCAN transport (Linux raw CAN sockets through `socketcan` 4), for any interface:
//! `can0` on real drives, `vcan0` against the simulated arm. Controller error frames become
//! the [`BusState`]; they never reach protocol code as frames.

use std::io;
use std::time::{Duration, Instant};

use socketcan::errors::ControllerProblems;
use socketcan::{
    CanDataFrame, CanError, CanFilter, CanSocket, EmbeddedFrame, ErrorCause, Id, Socket,
    SocketOptions, StandardId,
};

use super::{BusError, BusState, CanBus, Filter};
use crate::frame::CanFrame;

// linux/can/error.h: error classes we subscribe to.
const CAN_ERR_CRTL: u32 = 0x0000_0004;
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
// linux/can.h: flags in a filter's id/mask that select standard data frames only.
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;

/// A raw CAN socket bound to one interface.
///
/// Like every raw socket it does not see its own frames (no echo), while other sockets on the
/// same interface (candump, the simulated arm) do. Remote and 29-bit frames are skipped.
/// The receive deadline is measured on the wall clock: a socket cannot wait on simulated time.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
    state: BusState,
}

impl SocketCanBus {
    /// Opens a raw CAN socket on `iface` and subscribes to controller-state error frames.
    pub fn open(iface: &str) -> Result<SocketCanBus, BusError> {
        let socket = CanSocket::open(iface).map_err(|source| {
            // if_nametoindex fails with ENODEV for a missing interface.
            if source.raw_os_error() == Some(19) || source.kind() == io::ErrorKind::NotFound {
                BusError::NoSuchInterface {
                    iface: iface.to_owned(),
                    source,
                }
            } else {
                BusError::Io {
                    iface: iface.to_owned(),
                    op: "open",
                    source,
                }
            }
        })?;
        socket
            .set_error_filter(CAN_ERR_CRTL | CAN_ERR_BUSOFF | CAN_ERR_RESTARTED)
            .map_err(|source| BusError::Io {
                iface: iface.to_owned(),
                op: "set error filter",
                source,
            })?;
        Ok(SocketCanBus {
            socket,
            iface: iface.to_owned(),
            state: BusState::ErrorActive,
        })
    }

    fn io(&self, op: &'static str, source: io::Error) -> BusError {
        BusError::Io {
            iface: self.iface.clone(),
            op,
            source,
        }
    }
}

/// The controller state after the error frame `err`, starting from `current`. Public so the
/// mapping can be tested without a controller that produces error frames.
pub fn bus_state_after_error(current: BusState, err: &CanError) -> BusState {
    if err.is_bus_off() {
        return BusState::BusOff;
    }
    let mut state = current;
    if err.is_restarted() {
        state = BusState::ErrorActive;
    }
    for cause in err.causes() {
        if let ErrorCause::Controller(p) = cause {
            if p.contains(ControllerProblems::ACTIVE) {
                state = BusState::ErrorActive;
            } else if p.intersects(ControllerProblems::RX_PASSIVE | ControllerProblems::TX_PASSIVE)
            {
                state = BusState::ErrorPassive;
            } else if p.intersects(ControllerProblems::RX_WARNING | ControllerProblems::TX_WARNING)
            {
                state = BusState::ErrorWarning;
            }
        }
    }
    state
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let id = StandardId::new(frame.id().raw()).ok_or_else(|| {
            self.io(
                "send",
                io::Error::new(io::ErrorKind::InvalidInput, format!("bad id in {frame}")),
            )
        })?;
        let raw = CanDataFrame::new(id, frame.data()).ok_or_else(|| {
            self.io(
                "send",
                io::Error::new(io::ErrorKind::InvalidInput, format!("bad frame {frame}")),
            )
        })?;
        self.socket.write_frame(&raw).map_err(|e| {
            if self.state == BusState::BusOff {
                BusError::BusOff {
                    iface: self.iface.clone(),
                }
            } else {
                self.io("send", e)
            }
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        // A timeout too large for Instant (Duration::MAX) means "a very long time".
        let start = Instant::now();
        let deadline = start
            .checked_add(timeout)
            .unwrap_or(start + Duration::from_secs(86_400 * 365));
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            // poll() counts whole milliseconds; round up so a short wait is not a busy loop.
            let wait = Duration::from_millis(remaining.as_micros().div_ceil(1000) as u64);
            let raw = match self.socket.read_frame_timeout(wait) {
                Ok(f) => f,
                Err(e)
                    if e.kind() == io::ErrorKind::TimedOut
                        || e.kind() == io::ErrorKind::WouldBlock =>
                {
                    return Ok(None);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.io("recv", e)),
            };
            match raw {
                socketcan::CanFrame::Data(d) => {
                    if let Id::Standard(sid) = d.id()
                        && let Ok(f) = CanFrame::from_raw(u32::from(sid.as_raw()), d.data())
                    {
                        return Ok(Some(f));
                    }
                }
                socketcan::CanFrame::Remote(_) => {}
                socketcan::CanFrame::Error(e) => {
                    self.state = bus_state_after_error(self.state, &e.into_error());
                    if self.state == BusState::BusOff {
                        return Err(BusError::BusOff {
                            iface: self.iface.clone(),
                        });
                    }
                }
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), BusError> {
        let result = if filters.is_empty() {
            self.socket.set_filter_drop_all()
        } else {
            let raw: Vec<CanFilter> = filters
                .iter()
                .map(|f| {
                    CanFilter::new(
                        u32::from(f.id & 0x7FF),
                        u32::from(f.mask & 0x7FF) | CAN_EFF_FLAG | CAN_RTR_FLAG,
                    )
                })
                .collect();
            self.socket.set_filters(&raw)
        };
        result.map_err(|e| self.io("set filters", e))
    }

    fn state(&self) -> BusState {
        self.state
    }

    fn name(&self) -> &str {
        &self.iface
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::CanErrorFrame;

    fn err(bits: u32, data: &[u8]) -> CanError {
        CanErrorFrame::new_error(bits, data).unwrap().into_error()
    }

    #[test]
    fn error_frames_map_to_bus_states() {
        use BusState::*;
        // data[1] is the controller status byte (CAN_ERR_CRTL_*).
        let check = |from, bits, data: &[u8], to| {
            assert_eq!(
                bus_state_after_error(from, &err(bits, data)),
                to,
                "{bits:#x} {data:?}"
            );
        };
        check(ErrorActive, CAN_ERR_CRTL, &[0, 0x04], ErrorWarning); // RX warning
        check(ErrorActive, CAN_ERR_CRTL, &[0, 0x08], ErrorWarning); // TX warning
        check(ErrorWarning, CAN_ERR_CRTL, &[0, 0x10], ErrorPassive); // RX passive
        check(ErrorWarning, CAN_ERR_CRTL, &[0, 0x20], ErrorPassive); // TX passive
        check(ErrorPassive, CAN_ERR_CRTL, &[0, 0x40], ErrorActive); // back to active
        // The kernel reports the new state, also on the way down: passive -> warning.
        check(ErrorPassive, CAN_ERR_CRTL, &[0, 0x08], ErrorWarning);
        check(ErrorPassive, CAN_ERR_BUSOFF, &[], BusOff);
        check(BusOff, CAN_ERR_RESTARTED, &[], ErrorActive);
        check(ErrorPassive, CAN_ERR_CRTL, &[0, 0x01], ErrorPassive); // overflow: unchanged
    }

    #[test]
    fn opening_a_missing_interface_names_it() {
        let e = SocketCanBus::open("nosuchcan7").unwrap_err();
        assert!(e.to_string().contains("nosuchcan7"), "{e}");
    }
}
