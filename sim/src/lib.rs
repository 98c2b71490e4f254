//! The simulated Manfred-style arm: one CiA 402 drive node per joint on a `CanBus`, driving
//! a rigid-body model of the arm. It sees only CAN frames, as real drives do.
//!
//! - [`Simulator`]: the drives ([`drive`]), the plant ([`plant`]), the hand ([`hand`]) and the
//!   fault injector ([`faults`]); [`Simulator::step`] runs it up to a time on a bus endpoint
//!   (deterministic tests on `SimClock` + `InProcessBus`).
//! - [`spawn`]: the same in a wall-clock thread, for `marcha sim --iface vcan0` and the
//!   pendant's embedded mode; the [`SimHandle`] steers the hand and injects faults.
//! - [`write_eds`]: the drives' EDS files.
//!
//! Conventions shared with the driver (see ARCHITECTURE.md, "The bus contract"): node ids and scale
//! factors from `config/arm/*.toml`; power-on PDOs RPDO1 = 6040/6060/607A, RPDO2 =
//! 6071/60B2/60FF, TPDO1 = 6041/6061/6064, TPDO2 = 606C/6077/603F, all synchronous on every
//! SYNC; the drives consume the master's heartbeat (node 0x7F) from power-on.

#![warn(missing_docs)]

pub mod config;
pub mod drive;
mod eds;
mod error;
pub mod faults;
pub mod hand;
pub mod plant;
mod runner;
mod simulator;

pub use crate::simulator::{DriveSnapshot, RawSnapshot, SimSnapshot, SimStats, Simulator};
pub use config::{HandParams, JointSim, PositionGains, SimConfig};
pub use drive::PowerState;
pub use eds::{eds_text, write_eds};
pub use error::SimError;
pub use faults::{Fault, NodeFaults};
pub use hand::{Demonstration, HandScript, HandStart, HandTarget, ScriptPhase};
pub use runner::{SimHandle, SimSummary, spawn};
