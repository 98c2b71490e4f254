//! CANopen (CiA 301 communication and the CiA 402 drive profile), both the master side used
//! by the driver and the device side used by the simulated arm, over any [`CanBus`].
//!
//! Protocol logic is sans-IO: state machines are fed frames and the time, and return frames
//! to send and events, so a master and its devices can run in one thread on a
//! [`SimClock`]. Blocking wrappers over `&mut dyn CanBus` + `&dyn Clock` sit on top for
//! callers that own a thread and a real bus.
//!
//! Map: [`bus`] (transports), [`Clock`] (re-exported), [`frame`] and [`id`] (types), [`message`]
//! (classifying frames), [`decode`] (the decoders' one error), [`nmt`] (NMT + heartbeat),
//! [`sync`], [`emcy`], [`sdo`], [`od`]
//! (dictionary, communication area, EDS), [`pdo`], [`node`] (a whole device), [`cia402`]
//! (drive profile, device and master side). Every decoder returns a `Result`; no frame can
//! make this crate panic.

#![warn(missing_docs)]

pub mod bus;
pub mod cia402;
pub mod decode;
pub mod emcy;
pub mod frame;
pub mod id;
pub mod message;
pub mod nmt;
pub mod node;
pub mod od;
pub mod pdo;
pub mod sdo;
pub mod sync;

pub use bus::{BusError, BusState, CanBus, Filter, InProcessBus, InProcessEndpoint, SocketCanBus};
/// Time passed in, from the `clock` crate: re-exported so protocol code and its users name one
/// clock.
pub use clock::{Clock, SimClock, SystemClock};
pub use decode::DecodeError;
pub use frame::{CanFrame, FrameError};
pub use id::{CobId, FunctionCode, Index, NodeId, ObjectAddr, SubIndex};
pub use message::{Message, PdoDirection};
pub use nmt::{NmtCommand, NmtFrame, NmtState, NmtTarget};
pub use node::{DeviceNode, NodeEvent, Outbox, WriteSource};
pub use od::{Access, DataType, Entry, Object, ObjectAccess, ObjectDictionary, ObjectKind, Value};
pub use sdo::{AbortCode, SdoClient, SdoError, SdoServer, SdoStep};
