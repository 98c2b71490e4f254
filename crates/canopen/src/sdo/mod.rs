//! SDO (service data objects, CiA 301 7.2.4): abort codes, the frame codec, and the client
//! (master) and server (device) state machines, expedited, segmented and block (with CRC),
//! both directions.

mod abort;
mod block_client;
mod client;
mod codec;
mod server;
#[cfg(test)]
mod tests;

pub use abort::AbortCode;
pub use block_client::{BlockStep, SdoBlockClient};
pub use client::{DEFAULT_CLIENT_TIMEOUT, MAX_UPLOAD, SdoClient, SdoStep};
pub use codec::{
    BlockSegment, InitPayload, MAX_BLKSIZE, SdoFrameError, SdoRequest, SdoResponse, Segment, crc16,
    is_abort,
};
pub use server::{DEFAULT_SERVER_TIMEOUT, MAX_DOWNLOAD, SdoServer};

use std::time::Duration;

use crate::bus::BusError;
use crate::id::{NodeId, ObjectAddr};

/// An SDO transfer failed. Every variant names the node and the object.
#[derive(Debug, thiserror::Error)]
pub enum SdoError {
    /// The server aborted the transfer.
    #[error("SDO {addr} on {node}: server aborted with {code}")]
    ServerAbort {
        /// Server node.
        node: NodeId,
        /// Object of the transfer.
        addr: ObjectAddr,
        /// The server's reason.
        code: AbortCode,
    },
    /// No response in time; the client sent abort 0x05040000.
    #[error("SDO {addr} on {node}: no response within {timeout:?} (client sent abort 0x05040000)")]
    Timeout {
        /// Server node.
        node: NodeId,
        /// Object of the transfer.
        addr: ObjectAddr,
        /// The per-response timeout.
        timeout: Duration,
    },
    /// The server broke the protocol (bad toggle, unexpected or malformed response, wrong
    /// size); the client aborted with `code`.
    #[error("SDO {addr} on {node}: {reason} (client sent abort {code})")]
    Protocol {
        /// Server node.
        node: NodeId,
        /// Object of the transfer.
        addr: ObjectAddr,
        /// The abort code the client sent.
        code: AbortCode,
        /// What was wrong.
        reason: String,
    },
    /// A transfer is already open on this client.
    #[error("SDO client of {node} is busy with {addr}")]
    Busy {
        /// Server node.
        node: NodeId,
        /// Object of the open transfer.
        addr: ObjectAddr,
    },
    /// A download needs at least one byte.
    #[error("SDO {addr} on {node}: nothing to download")]
    EmptyDownload {
        /// Server node.
        node: NodeId,
        /// Object of the transfer.
        addr: ObjectAddr,
    },
    /// More than 4 GiB to download.
    #[error("SDO {addr} on {node}: {len} bytes do not fit an SDO transfer")]
    TooLarge {
        /// Server node.
        node: NodeId,
        /// Object of the transfer.
        addr: ObjectAddr,
        /// Offered length.
        len: usize,
    },
    /// A typed read got the wrong number of bytes.
    #[error("SDO {addr} on {node}: expected {expected} bytes, got {got}")]
    WrongLength {
        /// Server node.
        node: NodeId,
        /// Object read.
        addr: ObjectAddr,
        /// Size of the requested type.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// The bus failed during the transfer.
    #[error("SDO {addr} on {node}: {source}")]
    Bus {
        /// Server node.
        node: NodeId,
        /// Object of the transfer.
        addr: ObjectAddr,
        /// The transport error.
        #[source]
        source: BusError,
    },
}

impl SdoError {
    /// The abort code behind this error, if there is one.
    pub fn abort_code(&self) -> Option<AbortCode> {
        match self {
            SdoError::ServerAbort { code, .. } | SdoError::Protocol { code, .. } => Some(*code),
            SdoError::Timeout { .. } => Some(AbortCode::Timeout),
            _ => None,
        }
    }
}
