//! The master side of CiA 402 bring-up: from whatever state a drive reports, the
//! controlwords that take it to operation enabled, with a deadline and an error that names
//! the node and the state where it stuck. Sans-IO ([`Enabler`]: feed statuswords from SDO
//! or TPDOs, send the controlwords by SDO or RPDO) plus a blocking SDO wrapper.

use std::time::Duration;

use super::{State, cw, obj};
use crate::Clock;
use crate::bus::CanBus;
use crate::id::NodeId;
use crate::sdo::{SdoClient, SdoError};

/// Bring-up of one drive to operation enabled failed; the message names the drive, the
/// state it stuck in and its last statusword (and 0x603F when non-zero).
#[derive(Debug, thiserror::Error)]
pub enum EnableError {
    /// The deadline passed before operation enabled.
    #[error("{node} did not reach operation enabled within {timeout:?}: stuck in {}{}", state_name(*.state), sw_text(*.statusword, *.error_code))]
    Stuck {
        /// The drive being enabled.
        node: NodeId,
        /// The last state it reported (`None`: never answered or an undefined statusword).
        state: Option<State>,
        /// The last statusword (0x6041) it reported, `None` when none arrived.
        statusword: Option<u16>,
        /// 0x603F at the end, when it could be read.
        error_code: Option<u16>,
        /// The time allowed from the first step, as given to [`Enabler::new`].
        timeout: Duration,
    },
    /// An SDO transfer failed during bring-up.
    #[error("bring-up of {node}: {source}")]
    Sdo {
        /// The drive being enabled.
        node: NodeId,
        /// The failed transfer (it names the object: 0x6041 read or 0x6040 written).
        #[source]
        source: SdoError,
    },
}

fn state_name(s: Option<State>) -> String {
    s.map_or_else(|| "no known state".to_owned(), |s| s.to_string())
}

fn sw_text(sw: Option<u16>, code: Option<u16>) -> String {
    // 0x603F is worth showing even when no statusword came (a drive that answers SDO reads
    // of its error code but never sends 0x6041 still says why it is stuck).
    let parts: Vec<String> = [
        sw.map(|sw| format!("statusword 0x{sw:04X}")),
        code.filter(|c| *c != 0)
            .map(|c| format!("error code 0x{c:04X}")),
    ]
    .into_iter()
    .flatten()
    .collect();
    if parts.is_empty() {
        String::new()
    } else {
        format!(" ({})", parts.join(", "))
    }
}

/// What to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnableStep {
    /// Write this controlword, then report the next statusword.
    Send(u16),
    /// The drive is busy (initialising, fault reaction): report the next statusword.
    Wait,
    /// Operation enabled.
    Done,
}

/// The bring-up sequencer of one drive.
#[derive(Debug, Clone)]
pub struct Enabler {
    node: NodeId,
    timeout: Duration,
    start: Option<Duration>,
    last_sw: Option<u16>,
    last_cw: Option<u16>,
}

impl Enabler {
    /// Bring-up of `node`, giving up `timeout` after the first step.
    pub fn new(node: NodeId, timeout: Duration) -> Enabler {
        Enabler {
            node,
            timeout,
            start: None,
            last_sw: None,
            last_cw: None,
        }
    }

    /// The drive this sequencer enables.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// The next step for the latest statusword (`None` if none arrived since the last
    /// step). Fails once the deadline has passed.
    pub fn step(
        &mut self,
        statusword: Option<u16>,
        now: Duration,
    ) -> Result<EnableStep, EnableError> {
        let start = *self.start.get_or_insert(now);
        if statusword.is_some() {
            self.last_sw = statusword;
        }
        let state = self.last_sw.and_then(State::from_statusword);
        if state == Some(State::OperationEnabled) {
            return Ok(EnableStep::Done);
        }
        if now.saturating_sub(start) >= self.timeout {
            return Err(self.stuck(None));
        }
        let word = match state {
            None | Some(State::NotReadyToSwitchOn | State::FaultReactionActive) => {
                return Ok(EnableStep::Wait);
            }
            // Fault reset acts on the rising edge of bit 7: drop it first if it is high.
            Some(State::Fault) => {
                if self.last_cw.is_some_and(|c| c & cw::FAULT_RESET != 0) {
                    cw::DISABLE_VOLTAGE
                } else {
                    cw::FAULT_RESET
                }
            }
            Some(State::SwitchOnDisabled) => cw::SHUTDOWN,
            Some(State::ReadyToSwitchOn) => cw::SWITCH_ON,
            Some(State::SwitchedOn) => cw::ENABLE_OPERATION,
            // Leave quick stop through switch on disabled, valid for every 0x605A option.
            Some(State::QuickStopActive) => cw::DISABLE_VOLTAGE,
            Some(State::OperationEnabled) => return Ok(EnableStep::Done),
        };
        self.last_cw = Some(word);
        Ok(EnableStep::Send(word))
    }

    /// The error for the current situation (for callers that give up on their own).
    pub fn stuck(&self, error_code: Option<u16>) -> EnableError {
        EnableError::Stuck {
            node: self.node,
            state: self.last_sw.and_then(State::from_statusword),
            statusword: self.last_sw,
            error_code,
            timeout: self.timeout,
        }
    }
}

/// Blocking bring-up over SDO: reads 0x6041, writes 0x6040 until operation enabled or
/// `timeout`. On failure it reads 0x603F for the message. Clock rules as for
/// [`SdoClient::upload`].
pub fn enable_operation(
    bus: &mut dyn CanBus,
    clock: &dyn Clock,
    sdo: &mut SdoClient,
    timeout: Duration,
) -> Result<(), EnableError> {
    let node = sdo.server();
    let mut e = Enabler::new(node, timeout);
    let wrap = |source| EnableError::Sdo { node, source };
    loop {
        let sw = sdo.read::<u16>(bus, clock, obj::STATUSWORD).map_err(wrap)?;
        match e.step(Some(sw), clock.now()) {
            Ok(EnableStep::Done) => return Ok(()),
            Ok(EnableStep::Send(word)) => {
                sdo.write(bus, clock, obj::CONTROLWORD, word)
                    .map_err(wrap)?;
            }
            Ok(EnableStep::Wait) => {
                // Give the drive a moment without flooding the bus.
                let until = clock.now() + Duration::from_millis(1);
                let _ = bus.recv(until.saturating_sub(clock.now()));
            }
            Err(EnableError::Stuck { .. }) => {
                let code = sdo.read::<u16>(bus, clock, obj::ERROR_CODE).ok();
                return Err(e.stuck(code));
            }
            Err(other) => return Err(other),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cia402::device::PowerStateMachine;

    fn n() -> NodeId {
        NodeId::new(4).unwrap()
    }

    /// The sequencer against the device machine: from every reachable state to enabled.
    #[test]
    fn reaches_operation_enabled_from_every_state() {
        let ms = Duration::from_millis;
        let starts: Vec<PowerStateMachine> = {
            let mut v = Vec::new();
            let mut m = PowerStateMachine::new();
            m.init_complete();
            v.push(m.clone());
            m.controlword(cw::SHUTDOWN);
            v.push(m.clone());
            m.controlword(cw::SWITCH_ON);
            v.push(m.clone());
            m.controlword(cw::ENABLE_OPERATION);
            let enabled = m.clone();
            v.push(enabled.clone());
            let mut q = enabled.clone();
            q.set_quick_stop_option(6).unwrap();
            q.controlword(cw::QUICK_STOP);
            v.push(q);
            let mut f = enabled.clone();
            f.fault(0x8611);
            f.fault_reaction_complete();
            f.clear_fault();
            v.push(f);
            v
        };
        for mut m in starts {
            let from = m.state();
            let mut e = Enabler::new(n(), ms(100));
            let mut t = ms(0);
            let mut words = Vec::new();
            loop {
                match e.step(Some(m.statusword()), t).unwrap() {
                    EnableStep::Done => break,
                    EnableStep::Send(w) => {
                        words.push(w);
                        m.controlword(w);
                    }
                    EnableStep::Wait => {}
                }
                t += ms(1);
                assert!(words.len() < 10, "{from}: {words:x?}");
            }
            assert_eq!(m.state(), State::OperationEnabled, "from {from}");
            if from == State::Fault {
                assert_eq!(words, [0x80, 0x06, 0x07, 0x0F]);
            }
        }
    }

    #[test]
    fn a_drive_stuck_in_fault_is_reported_with_node_and_state() {
        let ms = Duration::from_millis;
        let mut m = PowerStateMachine::new();
        m.init_complete();
        m.fault(0x8611);
        m.fault_reaction_complete(); // cause never cleared
        let mut e = Enabler::new(n(), ms(20));
        let mut t = ms(0);
        let err = loop {
            match e.step(Some(m.statusword()), t) {
                Ok(EnableStep::Send(w)) => {
                    m.controlword(w);
                }
                Ok(_) => {}
                Err(err) => break err,
            }
            t += ms(1);
        };
        assert_eq!(t, ms(20));
        assert!(matches!(
            err,
            EnableError::Stuck {
                state: Some(State::Fault),
                ..
            }
        ));
        assert_eq!(
            e.stuck(Some(0x8611)).to_string(),
            "node 4 did not reach operation enabled within 20ms: stuck in fault (statusword 0x0008, error code 0x8611)"
        );
        // A drive that never answered.
        let mut silent = Enabler::new(n(), ms(5));
        assert_eq!(silent.step(None, ms(0)).unwrap(), EnableStep::Wait);
        let err = silent.step(None, ms(5)).unwrap_err();
        assert_eq!(
            err.to_string(),
            "node 4 did not reach operation enabled within 5ms: stuck in no known state"
        );
        // No statusword ever, but 0x603F could be read: the code is kept.
        assert_eq!(
            silent.stuck(Some(0x7500)).to_string(),
            "node 4 did not reach operation enabled within 5ms: stuck in no known state (error code 0x7500)"
        );
    }
}
