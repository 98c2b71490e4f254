//! The arm a command drives: SocketCAN to real drives (or `marcha sim` on vcan), or the
//! embedded stack (the simulated arm on its own thread on an in-process bus), each behind the
//! driver's `CanopenArm` on the wall clock. Shared by the commands that move the arm.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use arm_model::{ArmConfig, ArmModel};
use canopen::{CanBus, Clock, InProcessBus, SocketCanBus, SystemClock};
use driver::{CanopenArm, ControllerOptions};
use sim::{SimArm, SimConfig};

/// Cycles without fresh process data before the embedded simulator counts as lost (0.2 s at
/// 250 Hz), against the driver's 5 on a real bus.
///
/// Why so loose: the simulator and the driver's control loop are two ordinary (SCHED_OTHER)
/// threads on the same wall clock, scheduled independently, and the watchdog counts the
/// driver's cycles. The simulator wakes 1000 times a second (its physics period); each wake
/// waits on the run queue behind whatever else the machine runs. Measured on the 2-core
/// build machine at load 8 to 9 (`/proc/<pid>/task/*/schedstat`, sampled every 0.5 ms): the
/// simulator thread's longest run-queue wait was 15 ms within 10 s, nearly the default's
/// 5 cycles (20 ms), and recordings showed the control loop itself late by a whole 20 ms
/// period a few times in 3 s; with 4 more CPU hogs (load 12) the control thread waited up
/// to 147 ms. Sleep granularity is not the cause (a plain thread sleeping 1 ms was at most
/// 8 ms late in 10 s on the same machine). A bound that tight needs real-time scheduling of
/// both threads (SCHED_FIFO, which needs privileges the pendant cannot count on).
///
/// Tried and dropped: stepping the simulated drives from the control thread itself on each
/// send and recv (lockstep, so the drives can never lag the driver). It took the stale
/// watchdog out of play, but the control thread, now doing the physics too (10 % of a core
/// instead of 1 %), waited longer on the run queue (40 ms within 5 s), and the drives'
/// consumer of the host's heartbeat (150 ms) stopped the arm with EMCY 0x8130 in 2 of 5
/// runs of the tmux session test; the threaded simulator with this bound passed every run.
pub const EMBEDDED_STALE_CYCLES: u32 = 50;

/// Heartbeat consumer times on the embedded stack, both ways (the driver watching the drives,
/// the drives watching the driver): for the same reason, half a second instead of a bus's
/// few beats (`marcha replay` on the embedded arm lost a drive's heartbeat after 60 ms at
/// load 9; the drives' 150 ms consumer of the host's beat stopped the pendant's lockstep
/// trial). Losing a thread altogether is still caught.
pub const EMBEDDED_HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(500);

/// A running arm and what it runs on. Fields drop in order: the arm's control loop stops
/// before the simulator it talks to.
pub struct ArmStack {
    /// The driver, its control thread running; offline until brought up.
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
