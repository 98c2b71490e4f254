use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use anyhow::Context;
use canopen::{
    BusError, BusState, CanBus, CanFrame, Clock, Filter, InProcessBus, InProcessEndpoint,
    SocketCanBus, SystemClock,
};
use driver::CanopenArm;
use sim::{HandTarget, SimArm, SimConfig};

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
            // The embedded stack: the simulated arm in lockstep with the driver's control
            // loop on an in-process bus (see `Lockstep`).
            let bus = InProcessBus::new(Arc::clone(&clock));
            let sim_config = SimConfig::from_arm(&config.arm, &model)
                .context("cannot configure the simulated arm")?;
            let sim_arm =
                SimArm::new(sim_config, &model).context("cannot build the simulated arm")?;
            let tool = sim_arm.tool_position();
            let hand = Arc::new(Mutex::new(HandSlot {
                pending: None,
                tool: [tool.x, tool.y, tool.z],
            }));
            let lockstep = Lockstep {
                driver: bus.endpoint(),
                drives: bus.endpoint(),
                sim: sim_arm,
                hand: Arc::clone(&hand),
                clock: Arc::clone(&clock),
            };
            let hand: Box<dyn pendant::SimControls> = Box::new(SimHand {
                slot: hand,
                target: None,
            });
            (Box::new(lockstep), Some(hand))
        }
    };
    // The driver's own watchdog bounds on both stacks: in lockstep the simulated drives
    // answer every SYNC in the cycle that sends it, as drives on a bus do, so a stale TPDO
    // means a drive that stopped answering, never a descheduled simulator thread.
    let options = driver::ControllerOptions::default();
    let arm = CanopenArm::spawn_with(bus, Arc::clone(&dyn_clock), &config.arm, model, options)
        .context("cannot start the arm's control loop")?;
    let arm: Arc<dyn driver::Arm> = Arc::new(arm);
    let mut app = pendant::App::new(arm, sim, config).context("cannot start the pendant")?;
    // The arm's time is this wall clock: sample on the driver's recording thread.
    app.record_on_thread(dyn_clock);
    pendant::run(&mut app).context("terminal")?;
    Ok(())
}

/// Longest the driver's `recv` waits between two steps of the simulated arm: the drives'
/// own time-driven traffic (boot-up, heartbeats, SDO answers) is at most this late.
const LOCKSTEP_POLL: Duration = Duration::from_millis(1);

/// The embedded simulated arm stepped by the driver's control thread itself: every frame the
/// driver sends, and every look it takes at the bus, first runs the simulated drives up to
/// the clock's now (the plant integrated in its own physics periods), so they answer a SYNC
/// at once.
///
/// Why not a thread of its own (`sim::spawn`): the simulator and the driver both ran on the
/// wall clock, scheduled independently, and the stale-data watchdog counts the driver's
/// cycles. On a loaded machine (measured on the 2-core build machine at load 8 to 9, from
/// `/proc/<pid>/task/*/schedstat`: the simulator thread, which wakes 1000 times a second,
/// waited on the run queue up to 15 ms at a time within 10 s, the control thread up to 12
/// ms) a simulator still queued while the control thread ran missed the SYNCs of several
/// 4 ms cycles in a row and tripped the watchdog's 5 cycles, which had been loosened to 50
/// cycles for the embedded mode. In lockstep the drives cannot fall behind the driver, so
/// the driver's default bounds hold. What remains is the control thread's own lateness,
/// which a real bus has too: under heavier overload (4 more CPU hogs, load 12) it waited up
/// to 147 ms, past the drives' heartbeat consumer time for the host (150 ms with a 50 ms
/// producer), and the simulated drives stopped the arm with EMCY 0x8130, as real ones
/// would. Only real-time scheduling of the control thread helps there.
struct Lockstep {
    /// The driver's side of the in-process bus.
    driver: InProcessEndpoint,
    /// The simulated drives' side.
    drives: InProcessEndpoint,
    sim: SimArm,
    hand: Arc<Mutex<HandSlot>>,
    clock: Arc<SystemClock>,
}

/// What the jog keys and the simulated arm exchange. The control thread only `try_lock`s it:
/// a UI thread descheduled while holding it must not stall the control loop.
struct HandSlot {
    /// A new hand request, applied at the next step.
    pending: Option<Grip>,
    /// The tool's position at the latest step (m, base frame).
    tool: [f64; 3],
}

/// What the hand is asked to do.
#[derive(Debug, Clone, Copy)]
enum Grip {
    /// Hold the tool at this point (m, base frame).
    Hold([f64; 3]),
    Free,
}

impl Lockstep {
    fn step_drives(&mut self) -> Result<(), BusError> {
        if let Ok(mut slot) = self.hand.try_lock() {
            let tool = self.sim.tool_position();
            match slot.pending.take() {
                Some(Grip::Hold(at)) => {
                    let mut point = tool;
                    (point.x, point.y, point.z) = (at[0], at[1], at[2]);
                    self.sim.set_hand_target(HandTarget::Hold(point));
                }
                Some(Grip::Free) => self.sim.set_hand_target(HandTarget::Free),
                None => {}
            }
            slot.tool = [tool.x, tool.y, tool.z];
        }
        let now = self.clock.now();
        self.sim
            .step(&mut self.drives, now)
            .map_err(|e| BusError::Io {
                iface: self.driver.name().to_owned(),
                op: "step the simulated drives",
                source: std::io::Error::other(e.to_string()),
            })
    }
}

impl CanBus for Lockstep {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        self.driver.send(frame)?;
        self.step_drives()
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let deadline = self.clock.now() + timeout;
        loop {
            self.step_drives()?;
            let left = deadline.saturating_sub(self.clock.now());
            if let Some(f) = self.driver.recv(left.min(LOCKSTEP_POLL))? {
                return Ok(Some(f));
            }
            if self.clock.now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), BusError> {
        self.driver.set_filters(filters)
    }

    fn state(&self) -> BusState {
        self.driver.state()
    }

    fn name(&self) -> &str {
        self.driver.name()
    }
}

/// The jog keys on the embedded simulator: each press moves the hand's grip point (a
/// spring-damper on the tool) one step from where it was, or from the tool when it was off.
struct SimHand {
    slot: Arc<Mutex<HandSlot>>,
    target: Option<[f64; 3]>,
}

impl pendant::SimControls for SimHand {
    fn jog(&mut self, delta: [f64; 3]) -> Result<(), pendant::JogError> {
        let mut slot = self.slot.lock().unwrap_or_else(PoisonError::into_inner);
        let from = self.target.unwrap_or(slot.tool);
        let to = [from[0] + delta[0], from[1] + delta[1], from[2] + delta[2]];
        slot.pending = Some(Grip::Hold(to));
        self.target = Some(to);
        Ok(())
    }

    fn release(&mut self) {
        self.target = None;
        self.slot
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .pending = Some(Grip::Free);
    }
}
