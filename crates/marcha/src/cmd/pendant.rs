//! `marcha pendant`: the terminal teach pendant on a real, vcan or embedded simulated arm, and
//! the jog keys' link to the embedded simulator's hand.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use canopen::Clock;
use sim::HandTarget;

use arm_stack::ArmStack;

/// The terminal teach pendant: teach the arm by hand, record, learn, preview and replay.
///
/// With no options it starts a simulated arm inside this process (on an in-process CAN bus)
/// with the arm description and the default task `config/tasks/default.toml` built into the
/// binary, and records into `marcha-session/` under the current folder, so it works on any
/// machine and from any folder. Give
/// `--iface can0` to drive a real arm, or `--iface vcan0` to drive `marcha sim` on vcan.
///
/// Keys: Space quick stop (always), h home (the shipped arm's encoders are incremental: the
/// joints are not referenced, and e is refused, until they have homed), e enable/disable,
/// t teach, Enter enabling key (hold),
/// arrows jog the simulated hand (in teach mode), r record, x discard the last recording,
/// l learn, [ ] aoi, { } sat, p preview, g replay, + - speed, w payload, s/o save/load, ? help,
/// q quit.
///
/// On a terminal with the kitty keyboard protocol (kitty, foot, WezTerm, Ghostty, Alacritty)
/// the arm floats from the enabling key's press to its release; elsewhere from its first press
/// through its auto-repeat (see `--repeat-grace`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// SocketCAN interface of the arm's bus (for example `can0` or `vcan0`). Without it the
    /// pendant drives the embedded simulated arm.
    #[arg(long, value_name = "IFACE")]
    pub iface: Option<String>,
    /// Task file (TOML): planning space, obstacles, goal, aoi, sat, smoothing. Without it,
    /// the default task built into the binary (config/tasks/default.toml as shipped).
    #[arg(long, value_name = "FILE")]
    pub task: Option<PathBuf>,
    /// Arm description (bus and drive settings; it names its URDF). Without it, the
    /// description built into the binary (config/arm/manfred.toml as shipped).
    #[arg(long, value_name = "FILE")]
    pub arm: Option<PathBuf>,
    /// Folder for this session's recordings (`demo-NNN.csv`) and its saved task (`task.toml`),
    /// relative to the current folder.
    #[arg(long, value_name = "DIR", default_value = "marcha-session")]
    pub session: PathBuf,
    /// On a terminal that reports no key releases: how long, in milliseconds, the enabling
    /// key counts as held after its first press, waiting for the terminal's auto-repeat. Make
    /// it longer than the terminal's repeat delay (X11's default is 660 ms).
    #[arg(long, value_name = "MS", default_value_t = 700)]
    pub repeat_grace: u64,
    /// The tool's largest Cartesian speed, m/s, while you guide the arm in teach mode (above
    /// it the arm resists, well above it it quick-stops) and in its replays. Default: the arm
    /// description's `[safety] tool_speed_max` (0.25, the reduced speed, unless it says
    /// otherwise). A higher value is an explicit choice to move faster.
    #[arg(long, value_name = "M/S")]
    pub tool_speed: Option<f64>,
    /// The load the embedded simulated arm's tool really carries, kg, in place of the arm
    /// description's `[payload]` (which the driver counts): a different value makes the
    /// floating arm drift, for practising the payload setting (`w`). Without `--iface` only.
    #[arg(long, value_name = "KG", conflicts_with = "iface")]
    pub sim_payload_mass: Option<f64>,
    /// Its centre of mass in the tool frame, m, as `X,Y,Z` (with `--sim-payload-mass`).
    #[arg(long, value_name = "X,Y,Z", value_parser = super::sim::parse_com, requires = "sim_payload_mass")]
    pub sim_payload_com: Option<[f64; 3]>,
}

/// Loads the task and arm, starts the arm (embedded simulator or `--iface`), and runs the
/// terminal pendant until the operator quits.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut arm = super::builtin::arm(args.arm.as_deref())?;
    if let Some(v) = args.tool_speed {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("--tool-speed {v}: give a positive speed in m/s");
        }
        arm.safety.tool_speed_max = v;
    }
    let sim_payload = super::sim::sim_payload(
        "--sim-payload-mass",
        args.sim_payload_mass,
        args.sim_payload_com,
    )?;
    let (task, task_text) = match &args.task {
        Some(path) => pendant::Config::load_task(path).context("cannot start the pendant")?,
        None => {
            let name = std::path::Path::new(super::builtin::TASK_NAME);
            // The built-in task names no files; they would be read from the current folder.
            let task = planner::Task::parse(super::builtin::TASK, name, std::path::Path::new("."))
                .context("the built-in default task")?;
            (task, super::builtin::TASK.to_owned())
        }
    };
    let mut config = pendant::Config::new(arm, task, task_text, &args.session)
        .context("cannot start the pendant")?;
    config.repeat_grace = std::time::Duration::from_millis(args.repeat_grace);
    let model = config.model.clone();
    // The embedded stack (see `crate::embedded`) without --iface, SocketCAN with it.
    let ArmStack { arm, sim, clock } =
        ArmStack::start_with(args.iface.as_deref(), &config.arm, &model, |sim| {
            if let Some(p) = sim_payload {
                sim.payload = Some(p);
            }
        })?;
    let dyn_clock: Arc<dyn Clock> = clock;
    let sim = sim.map(|handle| -> Box<dyn pendant::SimControls> { Box::new(SimHand { handle }) });
    let arm: Arc<dyn driver::Arm> = Arc::new(arm);
    let mut app = pendant::App::new(arm, sim, config).context("cannot start the pendant")?;
    // The arm's time is this wall clock: sample on the driver's recording thread.
    app.record_on_thread(dyn_clock);
    pendant::run(&mut app).context("terminal")?;
    Ok(())
}

/// The jog keys on the embedded simulator: the hand's grip point (a spring-damper on the
/// tool) lives in the simulator, which grips where the tool is and moves the point a step per
/// press on its own thread, so no stale copy of it is kept here.
#[derive(Debug)]
struct SimHand {
    /// The embedded simulator's handle, which steers its hand.
    handle: sim::SimHandle,
}

impl pendant::SimControls for SimHand {
    fn grip(&mut self) {
        // Only fails when the simulator thread is gone, which the arm's watchdogs report.
        let _ = self.handle.set_hand_target(HandTarget::Grip);
    }

    fn jog(&mut self, delta: [f64; 3]) -> Result<(), pendant::JogError> {
        let delta = nalgebra::Vector3::new(delta[0], delta[1], delta[2]);
        self.handle
            .set_hand_target(HandTarget::Nudge(delta))
            .map_err(|e| pendant::JogError(e.to_string()))
    }

    fn release(&mut self) {
        let _ = self.handle.release_hand();
    }
}
