//! The master-side PDO configurator: the SDO writes that remap a PDO of a device in the
//! order CiA 301 prescribes, and [`SdoBatch`], which runs a list of SDO writes over one
//! [`SdoClient`] sans-IO (or blocking, with [`SdoBatch::run_blocking`]).

use std::collections::VecDeque;
use std::time::Duration;

use super::{MappingEntry, Pdo, PdoCobId, PdoDirection, TransmissionType};
use crate::Clock;
use crate::bus::CanBus;
use crate::frame::CanFrame;
use crate::id::{CobId, NodeId, ObjectAddr};
use crate::sdo::{SdoClient, SdoError, SdoStep};

/// How the master wants one PDO of a device to be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PdoSetup {
    /// Which PDO, in the device's view (an RPDO carries setpoints to it).
    pub pdo: Pdo,
    /// Its identifier; `None` for the predefined one of the node.
    pub cob_id: Option<CobId>,
    /// Sub 2 of the communication parameter: synchronous (every n-th SYNC) or event-driven.
    pub transmission: TransmissionType,
    /// TPDO inhibit time in 100 µs (written for TPDOs only).
    pub inhibit_100us: u16,
    /// TPDO event timer in ms, 0 = off (written for TPDOs only).
    pub event_timer_ms: u16,
    /// Mapped objects, in frame order.
    pub mapping: Vec<MappingEntry>,
}

/// One SDO download: where and what.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SdoWrite {
    /// The object written (a communication or mapping parameter entry of the PDO).
    pub addr: ObjectAddr,
    /// The value as the SDO carries it: little-endian, the entry's size (1, 2 or 4 bytes).
    pub data: Vec<u8>,
}

impl SdoWrite {
    fn u8(addr: ObjectAddr, v: u8) -> SdoWrite {
        SdoWrite {
            addr,
            data: vec![v],
        }
    }
    fn u16(addr: ObjectAddr, v: u16) -> SdoWrite {
        SdoWrite {
            addr,
            data: v.to_le_bytes().to_vec(),
        }
    }
    fn u32(addr: ObjectAddr, v: u32) -> SdoWrite {
        SdoWrite {
            addr,
            data: v.to_le_bytes().to_vec(),
        }
    }
}

/// No identifier for a PDO: a PDO past the fourth needs an explicit COB-ID.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{pdo} of {node} has no predefined COB-ID: give one")]
pub struct NoCobId {
    /// The PDO to remap, number 5 or above.
    pub pdo: Pdo,
    /// The device it belongs to.
    pub node: NodeId,
}

/// The SDO writes that remap `setup.pdo` on `node`: disable (bit 31), mapping sub 0 = 0,
/// the entries, sub 0 = N, transmission type (and for TPDOs inhibit time and event
/// timer), then enable with the identifier. TPDO COB-IDs carry "no RTR" (bit 30, see
/// [`PdoCobId::for_pdo`]): the master never sends remote requests.
pub fn remap_writes(node: NodeId, setup: &PdoSetup) -> Result<Vec<SdoWrite>, NoCobId> {
    let pdo = setup.pdo;
    let id = setup
        .cob_id
        .or_else(|| pdo.default_cob_id(node))
        .ok_or(NoCobId { pdo, node })?;
    let comm = |s| ObjectAddr::new(pdo.comm_index(), s);
    let map = |s| ObjectAddr::new(pdo.mapping_index(), s);
    let mut w = vec![
        SdoWrite::u32(comm(1), PdoCobId::for_pdo(pdo, id, false).to_u32()),
        SdoWrite::u8(map(0), 0),
    ];
    for (i, e) in (1u8..).zip(&setup.mapping) {
        w.push(SdoWrite::u32(map(i), e.to_u32()));
    }
    let n = u8::try_from(setup.mapping.len()).unwrap_or(u8::MAX);
    w.push(SdoWrite::u8(map(0), n));
    w.push(SdoWrite::u8(comm(2), setup.transmission.code()));
    if pdo.direction == PdoDirection::Tx {
        w.push(SdoWrite::u16(comm(3), setup.inhibit_100us));
        w.push(SdoWrite::u16(comm(5), setup.event_timer_ms));
    }
    w.push(SdoWrite::u32(
        comm(1),
        PdoCobId::for_pdo(pdo, id, true).to_u32(),
    ));
    Ok(w)
}

/// The writes that disable a PDO (bit 31 set, identifier kept).
pub fn disable_writes(
    node: NodeId,
    pdo: Pdo,
    cob_id: Option<CobId>,
) -> Result<Vec<SdoWrite>, NoCobId> {
    let id = cob_id
        .or_else(|| pdo.default_cob_id(node))
        .ok_or(NoCobId { pdo, node })?;
    Ok(vec![SdoWrite::u32(
        ObjectAddr::new(pdo.comm_index(), 1),
        PdoCobId::for_pdo(pdo, id, false).to_u32(),
    )])
}

/// What the batch wants next.
#[derive(Debug)]
pub enum BatchStep {
    /// Waiting for a response.
    Pending,
    /// Send this frame.
    Send(CanFrame),
    /// Every write was acknowledged.
    Done,
    /// A write failed; the rest were not attempted. Send `abort` if present.
    Failed {
        /// Index of the failed write in the batch.
        index: usize,
        /// The SDO error (names node and object).
        error: SdoError,
        /// Abort frame the client owes the server.
        abort: Option<CanFrame>,
    },
}

/// A list of SDO downloads run one after another on one client, sans-IO.
#[derive(Debug)]
pub struct SdoBatch {
    client: SdoClient,
    todo: VecDeque<SdoWrite>,
    done: usize,
}

impl SdoBatch {
    /// A batch of `writes` for the server of `client`.
    pub fn new(client: SdoClient, writes: Vec<SdoWrite>) -> SdoBatch {
        SdoBatch {
            client,
            todo: writes.into(),
            done: 0,
        }
    }

    /// Writes acknowledged so far.
    pub fn completed(&self) -> usize {
        self.done
    }

    /// Gives the client back (e.g. after the batch is done).
    pub fn into_client(self) -> SdoClient {
        self.client
    }

    /// Starts the next write: its first frame, or `Done` when none is left.
    pub fn start(&mut self, now: Duration) -> BatchStep {
        let Some(w) = self.todo.front() else {
            return BatchStep::Done;
        };
        match self.client.start_download(w.addr, &w.data, now) {
            Ok(f) => BatchStep::Send(f),
            Err(error) => BatchStep::Failed {
                index: self.done,
                error,
                abort: None,
            },
        }
    }

    fn step(&mut self, s: SdoStep, now: Duration) -> BatchStep {
        match s {
            SdoStep::Pending => BatchStep::Pending,
            SdoStep::Send(f) => BatchStep::Send(f),
            SdoStep::Downloaded | SdoStep::Uploaded(_) => {
                self.todo.pop_front();
                self.done += 1;
                self.start(now)
            }
            SdoStep::Failed { error, abort } => BatchStep::Failed {
                index: self.done,
                error,
                abort,
            },
        }
    }

    /// Feeds a received frame.
    pub fn handle_frame(&mut self, frame: &CanFrame, now: Duration) -> BatchStep {
        let s = self.client.handle_frame(frame, now);
        self.step(s, now)
    }

    /// Checks the response timeout.
    pub fn poll(&mut self, now: Duration) -> BatchStep {
        let s = self.client.poll(now);
        self.step(s, now)
    }

    /// Runs the whole batch on `bus` (see [`SdoClient::upload`] for the rules on clocks
    /// and unrelated frames).
    pub fn run_blocking(
        &mut self,
        bus: &mut dyn CanBus,
        clock: &dyn Clock,
    ) -> Result<(), SdoError> {
        while let Some(w) = self.todo.front().cloned() {
            self.client.download(bus, clock, w.addr, &w.data)?;
            self.todo.pop_front();
            self.done += 1;
        }
        Ok(())
    }
}
