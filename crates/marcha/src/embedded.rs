//! The arm a command drives: SocketCAN to real drives (or `marcha sim` on vcan), or the
//! embedded stack (the simulated arm on its own thread on an in-process bus), each behind the
//! driver's `CanopenArm` on the wall clock. Shared by the commands that move the arm.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use arm::{ArmConfig, ArmModel};
use canopen::{CanBus, Clock, InProcessBus, SocketCanBus, SystemClock};
use driver::{CanopenArm, ControllerOptions};
use sim::{SimArm, SimConfig};

/// Cycles without fresh process data before the embedded simulator counts as lost (0.2 s at
/// 250 Hz). The embedded simulator shares this machine's cores with the UI and the planner: a
/// descheduled simulator thread must not read as a dead drive. A real bus keeps the driver's
/// defaults.
pub const EMBEDDED_STALE_CYCLES: u32 = 50;

/// Heartbeat consumer times on the embedded stack, both ways (the driver watching the drives,
/// the drives watching the driver): for the same reason, half a second instead of a bus's
/// few beats. Losing a thread altogether is still caught.
pub const EMBEDDED_HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(500);

/// A running arm and what it runs on. Fields drop in order: the arm's control loop stops
/// before the simulator it talks to.
pub struct ArmStack {
    pub arm: CanopenArm,
    /// The embedded simulator (its hand, its snapshots), when there is one.
    pub sim: Option<sim::SimHandle>,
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
    ) -> anyhow::Result<Self> {
        let mut config = config.clone();
        if iface.is_none() {
            let hb = &mut config.heartbeat;
            hb.drive_timeout = hb.drive_timeout.max(EMBEDDED_HEARTBEAT_TIMEOUT);
            hb.master_timeout = hb.master_timeout.max(EMBEDDED_HEARTBEAT_TIMEOUT);
        }
        let config = &config;
        let clock = Arc::new(SystemClock::new());
        let dyn_clock: Arc<dyn Clock> = clock.clone();
        let (bus, sim): (Box<dyn CanBus>, Option<sim::SimHandle>) = match iface {
            Some(iface) => {
                let bus = SocketCanBus::open(iface)
                    .with_context(|| format!("cannot open the CAN interface {iface}"))?;
                (Box::new(bus), None)
            }
            None => {
                let bus = InProcessBus::new(Arc::clone(&clock));
                let sim_config = SimConfig::from_arm(config, model)
                    .context("cannot configure the simulated arm")?;
                let sim_arm =
                    SimArm::new(sim_config, model).context("cannot build the simulated arm")?;
                let handle = sim::spawn(bus.endpoint(), Arc::clone(&clock), sim_arm)
                    .context("cannot start the simulated arm")?;
                (Box::new(bus.endpoint()), Some(handle))
            }
        };
        let options = if iface.is_none() {
            ControllerOptions {
                stale_cycles: EMBEDDED_STALE_CYCLES,
                ..ControllerOptions::default()
            }
        } else {
            ControllerOptions::default()
        };
        let arm = CanopenArm::spawn_with(bus, dyn_clock, config, model.clone(), options)
            .context("cannot start the arm's control loop")?;
        Ok(ArmStack { arm, sim, clock })
    }
}
