//! The arm stack a command or a test drives: SocketCAN to real drives (or `marcha sim` on
//! vcan), or the embedded stack, the simulated arm on its own thread on an in-process bus.
//! Either way the driver's [`CanopenArm`] runs on the wall clock. The binary's `pendant` and
//! `replay` and the tests that run the whole stack build it here, so they share one set of
//! watchdog bounds.

#![warn(missing_docs)]

use std::sync::Arc;
use std::time::Duration;

use arm_model::{ArmConfig, ArmModel};
use canopen::{BusError, CanBus, Clock, InProcessBus, SocketCanBus, SystemClock};
use driver::{CanopenArm, ControllerOptions, DriverError};
use sim::{SimConfig, SimError, SimHandle, Simulator};

/// Cycles without fresh process data before the embedded simulator counts as lost (0.2 s at
/// 250 Hz; 5 on a real bus). The simulator and the control loop are two ordinary threads
/// scheduled independently on a shared machine, and a run-queue wait of a few cycles is normal
/// there; a bound as tight as a real bus's would need real-time scheduling, which the pendant
/// cannot count on.
pub const EMBEDDED_STALE_CYCLES: u32 = 50;

/// Heartbeat consumer times on the embedded stack, both ways (the driver watching the drives,
/// the drives watching the driver), for the same reason: half a second instead of a bus's few
/// beats. Losing a thread altogether is still caught.
pub const EMBEDDED_HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(500);

/// Why the stack could not start.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    /// The CAN interface could not be opened.
    #[error("cannot open the CAN interface {iface}")]
    Interface {
        /// The interface name given.
        iface: String,
        /// What the transport said.
        #[source]
        source: BusError,
    },
    /// The simulated arm could not be configured or started.
    #[error("cannot start the simulated arm")]
    Sim(#[source] SimError),
    /// The driver could not be built from the arm's config, or its thread not started.
    #[error("cannot start the arm's control loop")]
    Driver(#[source] DriverError),
}

/// A running arm and what it runs on. Fields drop in order: the arm's control loop stops
/// before the simulator it talks to.
#[derive(Debug)]
pub struct ArmStack {
    /// The driver, its control thread running; offline until brought up.
    pub arm: CanopenArm,
    /// The embedded simulator (its hand, its snapshots), when there is one.
    pub sim: Option<SimHandle>,
    /// The wall clock the arm's states are stamped with.
    pub clock: Arc<SystemClock>,
}

impl ArmStack {
    /// Starts the arm on `iface` (SocketCAN), or the embedded simulated arm when `None`. The
    /// arm is offline until brought up.
    pub fn start(
        iface: Option<&str>,
        config: &ArmConfig,
        model: &ArmModel,
    ) -> Result<ArmStack, StackError> {
        ArmStack::start_with(iface, config, model, |_| {})
    }

    /// As [`ArmStack::start`], with `adjust` applied to the embedded simulated arm's settings
    /// (its true payload, say) before it starts; unused on SocketCAN.
    pub fn start_with(
        iface: Option<&str>,
        config: &ArmConfig,
        model: &ArmModel,
        adjust: impl FnOnce(&mut SimConfig),
    ) -> Result<ArmStack, StackError> {
        match iface {
            Some(iface) => ArmStack::socket_can(iface, config, model),
            None => ArmStack::embedded_with(config, model, adjust),
        }
    }

    /// The arm on the SocketCAN interface `iface`, with the driver's default bounds.
    pub fn socket_can(
        iface: &str,
        config: &ArmConfig,
        model: &ArmModel,
    ) -> Result<ArmStack, StackError> {
        let bus = SocketCanBus::open(iface).map_err(|source| StackError::Interface {
            iface: iface.to_owned(),
            source,
        })?;
        let clock = Arc::new(SystemClock::new());
        let arm = spawn(
            Box::new(bus),
            &clock,
            config,
            model,
            ControllerOptions::default(),
        )?;
        Ok(ArmStack {
            arm,
            sim: None,
            clock,
        })
    }

    /// The simulated arm on its own thread on an in-process bus, with the embedded bounds
    /// ([`EMBEDDED_STALE_CYCLES`], [`EMBEDDED_HEARTBEAT_TIMEOUT`]).
    pub fn embedded(config: &ArmConfig, model: &ArmModel) -> Result<ArmStack, StackError> {
        ArmStack::embedded_with(config, model, |_| {})
    }

    /// As [`ArmStack::embedded`], with `adjust` applied to the simulated arm's settings first
    /// (by default they follow the arm description: `SimConfig::from_arm`).
    pub fn embedded_with(
        config: &ArmConfig,
        model: &ArmModel,
        adjust: impl FnOnce(&mut SimConfig),
    ) -> Result<ArmStack, StackError> {
        let mut config = config.clone();
        let hb = &mut config.heartbeat;
        hb.drive_timeout = hb.drive_timeout.max(EMBEDDED_HEARTBEAT_TIMEOUT);
        hb.master_timeout = hb.master_timeout.max(EMBEDDED_HEARTBEAT_TIMEOUT);
        let clock = Arc::new(SystemClock::new());
        let bus = InProcessBus::new(Arc::clone(&clock));
        let mut sim_config = SimConfig::from_arm(&config, model).map_err(StackError::Sim)?;
        adjust(&mut sim_config);
        let sim_arm = Simulator::new(sim_config, model).map_err(StackError::Sim)?;
        let handle =
            sim::spawn(bus.endpoint(), Arc::clone(&clock), sim_arm).map_err(StackError::Sim)?;
        let options = ControllerOptions {
            stale_cycles: EMBEDDED_STALE_CYCLES,
            ..ControllerOptions::default()
        };
        let arm = spawn(Box::new(bus.endpoint()), &clock, &config, model, options)?;
        Ok(ArmStack {
            arm,
            sim: Some(handle),
            clock,
        })
    }
}

fn spawn(
    bus: Box<dyn CanBus>,
    clock: &Arc<SystemClock>,
    config: &ArmConfig,
    model: &ArmModel,
    options: ControllerOptions,
) -> Result<CanopenArm, StackError> {
    let clock: Arc<dyn Clock> = clock.clone();
    CanopenArm::spawn_with(bus, clock, config, model.clone(), options).map_err(StackError::Driver)
}
