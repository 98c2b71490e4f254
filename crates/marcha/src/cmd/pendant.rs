use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use canopen::{CanBus, Clock, InProcessBus, SocketCanBus, SystemClock};
use driver::{CanopenArm, ControllerOptions};

use sim::{HandTarget, SimArm, SimConfig};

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
const EMBEDDED_STALE_CYCLES: u32 = 50;

/// The terminal teach pendant: teach the arm by hand, record, learn, preview and replay.
///
/// With no options it starts a simulated arm inside this process (on an in-process CAN bus)
/// and the default task `config/tasks/default.toml`, so it works on any machine. Give
/// `--iface can0` to drive a real arm, or `--iface vcan0` to drive `marcha sim` on vcan.
///
/// Keys: Space quick stop (always), e enable/disable, t teach, Enter enabling key (hold),
/// arrows jog the simulated hand, r record, l learn, [ ] aoi, { } sat, p preview, g replay,
/// + - speed, s/o save/load, ? help, q quit.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// SocketCAN interface of the arm's bus (for example `can0` or `vcan0`). Without it the
    /// pendant drives the embedded simulated arm.
    #[arg(long, value_name = "IFACE")]
    pub iface: Option<String>,
    /// Task file (TOML): planning space, obstacles, goal, aoi, sat, smoothing.
    #[arg(long, value_name = "FILE", default_value = "config/tasks/default.toml")]
    pub task: PathBuf,
    /// Arm description (bus and drive settings; it names its URDF).
    #[arg(long, value_name = "FILE", default_value = "config/arm/manfred.toml")]
    pub arm: PathBuf,
    /// Folder for this session's recordings (`demo-NNN.csv`) and its saved task (`task.toml`).
    #[arg(long, value_name = "DIR", default_value = "marcha-session")]
    pub session: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = pendant::Config::load(&args.task, &args.arm, &args.session)
        .context("cannot start the pendant")?;
    let model = config.model.clone();
    let clock = Arc::new(SystemClock::new());
    let dyn_clock: Arc<dyn Clock> = clock.clone();
    let (bus, sim): (Box<dyn CanBus>, Option<Box<dyn pendant::SimControls>>) = match &args.iface {
        Some(iface) => {
            let bus = SocketCanBus::open(iface)
                .with_context(|| format!("cannot open the CAN interface {iface}"))?;
            (Box::new(bus), None)
        }
        None => {
            // The embedded stack: an in-process bus, the simulated arm on its own thread on one
            // endpoint, the driver's CANopen backend on another.
            let bus = InProcessBus::new(Arc::clone(&clock));
            let sim_config = SimConfig::from_arm(&config.arm, &model)
                .context("cannot configure the simulated arm")?;
            let sim_arm =
                SimArm::new(sim_config, &model).context("cannot build the simulated arm")?;
            let handle = sim::spawn(bus.endpoint(), Arc::clone(&clock), sim_arm)
                .context("cannot start the simulated arm")?;
            let hand: Box<dyn pendant::SimControls> = Box::new(SimHand {
                handle,
                target: None,
            });
            (Box::new(bus.endpoint()), Some(hand))
        }
    };
    // The embedded simulator shares this machine's cores with the UI and the planner: a
    // descheduled simulator thread must not read as a dead drive. A real bus keeps the
    // driver's defaults.
    let options = if args.iface.is_none() {
        ControllerOptions {
            stale_cycles: EMBEDDED_STALE_CYCLES,
            ..ControllerOptions::default()
        }
    } else {
        ControllerOptions::default()
    };
    let arm = CanopenArm::spawn_with(bus, Arc::clone(&dyn_clock), &config.arm, model, options)
        .context("cannot start the arm's control loop")?;
    let arm: Arc<dyn driver::Arm> = Arc::new(arm);
    let mut app = pendant::App::new(arm, sim, config).context("cannot start the pendant")?;
    // The arm's time is this wall clock: sample on the driver's recording thread.
    app.record_on_thread(dyn_clock);
    pendant::run(&mut app).context("terminal")?;
    Ok(())
}

/// The jog keys on the embedded simulator: each press moves the hand's grip point (a
/// spring-damper on the tool) one step from where it was, or from the tool when it was off.
#[derive(Debug)]
struct SimHand {
    handle: sim::SimHandle,
    target: Option<[f64; 3]>,
}

impl pendant::SimControls for SimHand {
    fn jog(&mut self, delta: [f64; 3]) -> Result<(), pendant::JogError> {
        let from = self.target.unwrap_or_else(|| {
            let p = self.handle.snapshot().tool_position;
            [p.x, p.y, p.z]
        });
        let to = [from[0] + delta[0], from[1] + delta[1], from[2] + delta[2]];
        let mut point = self.handle.snapshot().tool_position;
        (point.x, point.y, point.z) = (to[0], to[1], to[2]);
        self.handle
            .set_hand_target(HandTarget::Hold(point))
            .map_err(|e| pendant::JogError(e.to_string()))?;
        self.target = Some(to);
        Ok(())
    }

    fn release(&mut self) {
        self.target = None;
        // Only fails when the simulator thread is gone, which the arm's watchdogs report.
        let _ = self.handle.release_hand();
    }
}
