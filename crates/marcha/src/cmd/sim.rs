//! `marcha sim`: the simulated arm as its own CAN node on a SocketCAN interface, with an
//! optional scripted hand, or its EDS files.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use canopen::{SocketCanBus, SystemClock};

/// The simulated Manfred-style arm as its own CAN node: six CiA 402 drives and the arm's
/// rigid-body dynamics, answering on a SocketCAN interface exactly as real drives would.
///
/// Typical use: `ip link add dev vcan0 type vcan && ip link set up vcan0`, then
/// `marcha sim --iface vcan0` in one terminal and `marcha pendant --iface vcan0` in another.
/// It runs until Ctrl-C or SIGTERM and prints a summary.
///
/// `--hand DEMO.csv` scripts the simulated operator: when teaching starts (or after a delay)
/// the hand pulls the tool along the demonstration, and it lets go when the drives leave
/// torque mode, so a separate process (an end-to-end test, a demo) can teach the arm.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// SocketCAN interface to answer on (for example `vcan0`).
    #[arg(long, value_name = "IFACE", required_unless_present = "eds")]
    pub iface: Option<String>,
    /// Arm description (bus and drive settings; it names its URDF).
    #[arg(long, value_name = "FILE", default_value = "config/arm/manfred.toml")]
    pub arm: PathBuf,
    /// Write one CiA 306 EDS file per simulated drive into DIR and exit, for CANopen tools.
    #[arg(long, value_name = "DIR")]
    pub eds: Option<PathBuf>,
    /// A demonstration for the simulated hand to pull the tool along: a CSV with columns
    /// `t`, `x`, `y`, `z` (s, m in the arm's base frame; a recording serves).
    #[arg(long, value_name = "DEMO.csv")]
    pub hand: Option<PathBuf>,
    /// When the hand takes hold: `teach` (every drive enabled in cyclic synchronous torque,
    /// the driver's teach mode) or a delay in seconds after start.
    #[arg(long, value_name = "teach|SECONDS", default_value = "teach", value_parser = parse_hand_start)]
    pub hand_start: sim::HandStart,
    /// Physics and drive-loop rate, Hz (500 to 100000). Lower costs less CPU, for slow or
    /// emulated machines; the default is the simulator's own (1000 Hz).
    #[arg(long, value_name = "HZ")]
    pub physics_rate: Option<f64>,
    /// The load the simulated tool really carries, kg, in place of the arm description's
    /// `[payload]` (which the driver's g(q) counts): a different value gives the driver a
    /// wrong payload, and the floating arm drifts in teach mode.
    #[arg(long, value_name = "KG")]
    pub payload_mass: Option<f64>,
    /// Its centre of mass in the tool frame, m, as `X,Y,Z` (with `--payload-mass`; default
    /// the tool frame's origin).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_com, requires = "payload_mass")]
    pub payload_com: Option<[f64; 3]>,
}

/// `--payload-com`: three finite numbers, comma-separated, metres.
pub(super) fn parse_com(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let values: Vec<f64> = parts
        .iter()
        .filter_map(|p| p.parse::<f64>().ok())
        .filter(|v| v.is_finite())
        .collect();
    match <[f64; 3]>::try_from(values) {
        Ok(com) if parts.len() == 3 => Ok(com),
        _ => Err(format!(
            "`{s}`: give the centre of mass as three finite numbers X,Y,Z in metres"
        )),
    }
}

/// The simulated arm's true payload from `--payload-mass` / `--payload-com` (named by
/// `flag`), checked as the arm's own `SetPayload` is: `None` when no mass was given.
pub(super) fn sim_payload(
    flag: &str,
    mass: Option<f64>,
    com: Option<[f64; 3]>,
) -> anyhow::Result<Option<arm_model::Payload>> {
    let Some(mass) = mass else {
        return Ok(None);
    };
    let payload = arm_model::Payload::point(mass, nalgebra::Vector3::from(com.unwrap_or_default()));
    driver::admission::check_payload(&payload).map_err(|e| anyhow::anyhow!("{flag}: {e}"))?;
    Ok(Some(payload))
}

/// `--hand-start`: `teach`, or a delay in seconds (finite, >= 0).
fn parse_hand_start(s: &str) -> Result<sim::HandStart, String> {
    if s == "teach" {
        return Ok(sim::HandStart::Teach);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(sim::HandStart::After(Duration::from_secs_f64(v))),
        _ => Err(format!("`{s}`: give `teach` or a delay in seconds (>= 0)")),
    }
}

/// Writes the EDS files and exits with `--eds`; otherwise answers on `--iface` until Ctrl-C
/// or SIGTERM, printing a ready line (the e2e tests wait for it), the hand's phases, and a
/// summary at the end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (mut config, model) = sim::SimConfig::load(&args.arm)
        .with_context(|| format!("loading the arm {}", args.arm.display()))?;
    if let Some(hz) = args.physics_rate {
        if !(hz.is_finite() && (500.0..=100_000.0).contains(&hz)) {
            anyhow::bail!("--physics-rate {hz}: give a rate from 500 to 100000 Hz");
        }
        config.physics_period = Duration::from_secs_f64(1.0 / hz);
    }
    if let Some(p) = sim_payload("--payload-mass", args.payload_mass, args.payload_com)? {
        config.payload = Some(p);
    }
    if let Some(dir) = &args.eds {
        // The arm description and its URDF are this run's inputs: never written over.
        let urdf = arm_model::ArmConfig::load(&args.arm)
            .map(|c| c.urdf_path())
            .ok();
        let inputs: Vec<fileio::FileId> = [Some(args.arm.as_path()), urdf.as_deref()]
            .into_iter()
            .flatten()
            .filter_map(fileio::FileId::of_path)
            .collect();
        let files = sim::write_eds(dir, &config, &inputs)?;
        for f in &files {
            println!("{}", f.display());
        }
        if args.iface.is_none() {
            return Ok(());
        }
    }
    let Some(iface) = args.iface else {
        anyhow::bail!("give --iface IFACE (or --eds DIR)");
    };
    let script = match &args.hand {
        None => None,
        Some(path) => {
            let demo = sim::Demonstration::from_csv(path)
                .with_context(|| format!("reading the hand's demonstration {}", path.display()))?;
            Some(sim::HandScript::new(demo, args.hand_start))
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("installing the Ctrl-C / SIGTERM handler")?;
    let bus = SocketCanBus::open(&iface).with_context(|| format!("opening {iface}"))?;
    let nodes: Vec<String> = config
        .joints
        .iter()
        .map(|j| j.node_id.get().to_string())
        .collect();
    let rate = 1.0 / config.physics_period.as_secs_f64();
    let arm = sim::Simulator::new(config, &model)?;
    let handle = sim::spawn(bus, SystemClock::new(), arm)?;
    if let (Some(script), Some(path)) = (script, &args.hand) {
        let when = match script.start() {
            sim::HandStart::Teach => "when teaching starts".to_owned(),
            sim::HandStart::After(d) => format!("after {:.3} s", d.as_secs_f64()),
        };
        println!(
            "marcha sim: the hand will follow {} ({:.3} s) {when}, and let go when torque mode ends",
            path.display(),
            script.demonstration().duration()
        );
        handle.script_hand(script)?;
    }
    println!(
        "marcha sim: ready on {iface}: nodes {} (CiA 402), physics at {rate:.0} Hz; Ctrl-C to stop",
        nodes.join(", ")
    );
    let mut hand = handle.hand_script();
    while !stop.load(Ordering::SeqCst) && !handle.is_finished() {
        std::thread::sleep(Duration::from_millis(5));
        let now = handle.hand_script();
        if now != hand {
            match now {
                Some(sim::ScriptPhase::Holding) => println!("marcha sim: the hand took hold"),
                Some(sim::ScriptPhase::Released) => println!("marcha sim: the hand let go"),
                _ => {}
            }
            hand = now;
        }
    }
    let last = handle.snapshot();
    let summary = handle.join()?;
    let s = summary.stats;
    println!(
        "marcha sim: stopped after {:.3} s simulated: {} physics steps, {} frames in, {} out, \
         {} dropped by faults, {} send errors, {} overruns, {:.3} s skipped",
        summary.time.as_secs_f64(),
        s.substeps,
        s.frames_in,
        s.frames_out,
        s.frames_dropped,
        s.send_errors,
        summary.overruns,
        s.skipped.as_secs_f64()
    );
    for d in &last.drives {
        println!(
            "  node {:>3}: {}, {}, statusword 0x{:04X}, error 0x{:04X}",
            d.node_id.get(),
            d.nmt,
            d.state,
            d.statusword,
            d.error_code
        );
    }
    Ok(())
}
