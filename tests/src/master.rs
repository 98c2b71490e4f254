//! The master side of the tests: the driver (`driver::CanopenArm` on `canopen::SocketCanBus`,
//! the wall clock), waits on its state with deadlines, a log of every state it publishes,
//! and simple timed joint moves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use arm_model::{ArmConfig, ArmModel, Joints};
use canopen::SystemClock;
use driver::{
    Arm, ArmState, CanopenArm, ControllerOptions, Phase, TrackPush, Trajectory, TrajectoryPoint,
    home_if_needed, wait_until,
};

use crate::{E2eError, arm_config_path, vcan};

/// How often waits poll the arm's state.
const POLL: Duration = Duration::from_millis(1);

/// The drives' consumer time for the master's heartbeat (0x1016, written at bring-up), in
/// every test instead of config/arm/manfred.toml's 150 ms: a busy host stalls the whole guest
/// for 200 ms and more at times (every heartbeat on the bus 223 ms apart, once), and the
/// drives then fault with EMCY 0x8130 before any test checks what it is about. No test over
/// vcan is about that reaction; sim/tests/safety.rs and crates/driver/tests check it on
/// simulated time.
pub const DRIVES_MASTER_TIMEOUT: Duration = Duration::from_secs(1);

/// How soon the tests' master gives up on a silent drive.
///
/// Both ends run as ordinary processes on a general-purpose kernel (in the QEMU guest, under
/// emulation, on a shared 2-core machine). Under SCHED_FIFO in the guest they keep the 250 Hz
/// bus on a quiet host, but when the host itself is busy it deschedules the guest's CPUs and
/// the simulator was measured silent for 60-240 ms at times. So the watchdogs are set per test
/// by what the test is about.
#[derive(Debug, Clone, Copy)]
pub struct Watchdogs {
    /// Consecutive cycles without a drive's TPDOs that stop the arm.
    pub stale_cycles: u32,
    /// The master's timeout for each drive's heartbeat (20 ms period).
    pub drive_heartbeat_timeout: Duration,
}

impl Watchdogs {
    /// For the fault test, whose subject is the stop: 15 cycles (60 ms at 250 Hz, the drives'
    /// own heartbeat tolerance in config/arm/manfred.toml) rather than the driver's default 5,
    /// and an 80 ms heartbeat timeout (60 ms of silence can end 80 ms after the last beat).
    /// A lost simulator is still reported well within the 100 ms the issue asks for.
    pub const FAULT_DETECTION: Watchdogs = Watchdogs {
        stale_cycles: 15,
        drive_heartbeat_timeout: Duration::from_millis(80),
    };

    /// For the tests whose subject is not the watchdogs (the frames, the bus state, the
    /// teach-learn-replay loop): 250 cycles (1 s) and a 1 s heartbeat timeout, so a busy
    /// host's stall is not taken for a lost drive (the simulator was seen silent for 250 ms
    /// with a build running beside the guest, and for 300 ms under a load of 4.8). The
    /// watchdogs' reactions themselves are tested deterministically in crates/driver/tests
    /// and over vcan by the fault test.
    pub const TOLERANT: Watchdogs = Watchdogs {
        stale_cycles: 250,
        drive_heartbeat_timeout: Duration::from_secs(1),
    };

    /// The controller tuning: the defaults with these stale cycles.
    pub fn options(&self) -> ControllerOptions {
        ControllerOptions {
            stale_cycles: self.stale_cycles,
            ..ControllerOptions::default()
        }
    }
}

/// The driver on the test interface.
pub struct Master {
    /// The driver, its control thread running on the interface.
    pub arm: Arc<CanopenArm>,
    /// The wall clock the driver runs on; states' time stamps are on it.
    pub clock: Arc<SystemClock>,
    /// config/arm/manfred.toml as loaded, with the test's drive heartbeat timeout applied.
    pub config: ArmConfig,
    /// The arm's model, for kinematics in the test (the driver has its own copy).
    pub model: ArmModel,
}

impl std::fmt::Debug for Master {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Master")
            .field("arm", &self.arm)
            .finish_non_exhaustive()
    }
}

/// The driver's control thread's name (crates/driver/src/canopen_arm.rs).
const CONTROL_THREAD: &str = "marcha-control";

/// Puts the driver's control thread on the CPUs in `$MARCHA_E2E_MASTER_CPUS` (and at SCHED_FIFO
/// `$MARCHA_E2E_LOOP_PRIO`) when that is set: tests/vcan/run-each.sh does (one CPU per sender
/// keeps each sender's frames in order; the loop above candump and the tests' threads).
fn pin_control_thread() -> Result<(), E2eError> {
    let Ok(cpus) = std::env::var("MARCHA_E2E_MASTER_CPUS") else {
        return Ok(());
    };
    // The thread names itself once it runs, a moment after the spawn returned.
    let deadline = Instant::now() + Duration::from_secs(2);
    let tid = loop {
        if let Some(tid) = thread_named(CONTROL_THREAD)? {
            break tid;
        }
        if Instant::now() >= deadline {
            return Err(E2eError::Arm {
                message: format!("no thread named {CONTROL_THREAD} in this process to pin"),
            });
        }
        std::thread::sleep(POLL);
    };
    run_tool("taskset", &["-p", "-c", &cpus, &tid])?;
    if let Ok(prio) = std::env::var("MARCHA_E2E_LOOP_PRIO") {
        run_tool("chrt", &["-f", "-p", &prio, &tid])?;
    }
    Ok(())
}

/// The id of this process's thread called `name`, if it has one.
fn thread_named(name: &str) -> Result<Option<String>, E2eError> {
    for dir in crate::sched::threads(std::process::id())? {
        let comm = std::fs::read_to_string(dir.join("comm")).unwrap_or_default();
        if comm.trim_end() == name {
            return Ok(dir
                .file_name()
                .map(|tid| tid.to_string_lossy().into_owned()));
        }
    }
    Ok(None)
}

/// Runs `program args` (a short system tool) and fails unless it exits 0.
fn run_tool(program: &str, args: &[&str]) -> Result<(), E2eError> {
    let mut command = std::process::Command::new(program);
    command.args(args);
    let mut p = crate::process::Process::spawn(command)?;
    let status = p.wait(Duration::from_secs(10))?;
    if status.success() {
        Ok(())
    } else {
        Err(E2eError::Exited {
            program: p.program().to_owned(),
            status: status.to_string(),
            what: "a zero exit status".into(),
            output: p.output().join("\n"),
        })
    }
}

fn arm_err(e: impl std::fmt::Display) -> E2eError {
    E2eError::Arm {
        message: e.to_string(),
    }
}

impl Master {
    /// Loads config/arm/manfred.toml and starts the control thread on the interface with
    /// these watchdogs.
    pub fn start(watchdogs: Watchdogs) -> Result<Master, E2eError> {
        let config = ArmConfig::load(arm_config_path()).map_err(arm_err)?;
        Master::start_with(config, watchdogs)
    }

    /// Starts the control thread on the interface with `config` (a test's changes to
    /// config/arm/manfred.toml: a slower cycle for a slow peer) and these watchdogs.
    pub fn start_with(mut config: ArmConfig, watchdogs: Watchdogs) -> Result<Master, E2eError> {
        let options = watchdogs.options();
        config.heartbeat.drive_timeout = watchdogs.drive_heartbeat_timeout;
        config.heartbeat.master_timeout = DRIVES_MASTER_TIMEOUT;
        let model = ArmModel::from_config(&config).map_err(arm_err)?;
        let driver_model = ArmModel::from_config(&config).map_err(arm_err)?;
        let bus = vcan::open()?;
        let clock = Arc::new(SystemClock::new());
        let arm =
            CanopenArm::spawn_with(Box::new(bus), clock.clone(), &config, driver_model, options)
                .map_err(arm_err)?;
        pin_control_thread()?;
        Ok(Master {
            arm: Arc::new(arm),
            clock,
            config,
            model,
        })
    }

    /// The control period (the SYNC period).
    pub fn period(&self) -> Duration {
        self.config.cycle_period()
    }

    /// Waits until `done`; the error names `what`, the phase and the last refusal.
    pub fn wait(
        &self,
        what: &str,
        timeout: Duration,
        done: impl FnMut(&ArmState) -> bool,
    ) -> Result<ArmState, E2eError> {
        wait_until(&*self.arm, &*self.clock, timeout, POLL, what, done).map_err(|e| {
            let s = self.arm.state();
            E2eError::Arm {
                message: format!(
                    "{e}; drives {:?}, last refusal {:?}",
                    s.drives,
                    s.last_refusal.map(|r| r.to_string())
                ),
            }
        })
    }

    /// Bring-up, homing where a joint's encoder is incremental (`marcha sim` with the shipped
    /// description: every joint), then enable: returns the first state holding the pose.
    pub fn bring_up_and_hold(&self, timeout: Duration) -> Result<ArmState, E2eError> {
        self.arm.bring_up().map_err(arm_err)?;
        self.wait("bring-up (phase disabled)", timeout, |s| {
            s.phase == Phase::Disabled || matches!(s.phase, Phase::QuickStopped { .. })
        })
        .and_then(|s| match s.phase {
            Phase::QuickStopped { reason } => Err(arm_err(format!("bring-up failed: {reason}"))),
            _ => Ok(s),
        })?;
        home_if_needed(&*self.arm, &*self.clock, timeout, POLL).map_err(arm_err)?;
        self.arm.enable().map_err(arm_err)?;
        self.wait("enable (phase holding)", timeout, |s| {
            s.phase == Phase::Holding || matches!(s.phase, Phase::QuickStopped { .. })
        })
        .and_then(|s| match s.phase {
            Phase::QuickStopped { reason } => Err(arm_err(format!("enable failed: {reason}"))),
            _ => Ok(s),
        })
    }

    /// Streams `trajectory` and returns the first state that has tracked at least `fraction`
    /// of it, or the first stopped one (the tests that stop the arm mid-move check which).
    pub fn track_until(
        &self,
        trajectory: Trajectory,
        fraction: f64,
        timeout: Duration,
    ) -> Result<ArmState, E2eError> {
        let len = trajectory.len();
        self.arm.track(trajectory).map_err(arm_err)?;
        self.wait(
            &format!("{:.0} % of the trajectory", fraction * 100.0),
            timeout,
            |s| {
                matches!(s.phase, Phase::QuickStopped { .. })
                    || (s.phase == Phase::Tracking
                        && s.track
                            .is_some_and(|t| t.len == len && t.fraction() >= fraction))
            },
        )
    }

    /// Streams `trajectory` and waits for its end (back to holding), failing on a stop.
    pub fn track(&self, trajectory: Trajectory, timeout: Duration) -> Result<ArmState, E2eError> {
        let id = self.arm.track(trajectory).map_err(arm_err)?;
        let s = self.wait("the trajectory's end", timeout, |s| {
            matches!(s.phase, Phase::QuickStopped { .. })
                || (s.phase != Phase::Tracking
                    && s.track.is_some_and(|t| {
                        t.request == id && (t.done() || t.push == TrackPush::Yielded)
                    }))
                || s.last_refusal.is_some_and(|r| r.request == id)
        })?;
        match s.phase {
            Phase::QuickStopped { reason } => {
                Err(arm_err(format!("stopped while tracking: {reason}")))
            }
            _ if s
                .track
                .is_some_and(|t| t.request == id && t.push == TrackPush::Yielded && !t.done()) =>
            {
                Err(arm_err(format!(
                    "the track ended yielding to a push at setpoint {:?} (the external-torque \
                     estimate of [push] lasted at {:.0} % of its threshold)",
                    s.track.map(|t| (t.index, t.len)),
                    s.track.map_or(0.0, |t| t.push_estimate_peak) * 1e2
                )))
            }
            _ if s.track.is_none_or(|t| t.request != id) => Err(arm_err(format!(
                "the trajectory was not taken: {:?}",
                s.last_refusal.map(|r| r.to_string())
            ))),
            _ => Ok(s),
        }
    }
}

/// A smooth rest-to-rest joint move (minimum-jerk profile) of `duration`, sampled every
/// `period`, for moving the arm to a start pose.
pub fn joint_move(
    from: &Joints,
    to: &Joints,
    duration: Duration,
    period: Duration,
) -> Result<Trajectory, E2eError> {
    let t_end = duration.as_secs_f64();
    let dt = period.as_secs_f64();
    let n = (t_end / dt).ceil().max(1.0) as usize;
    let d = to - from;
    let points = (0..=n)
        .map(|k| {
            let tau = (k as f64 * dt / t_end).min(1.0);
            let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
            let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / t_end;
            TrajectoryPoint {
                position: from + d * s,
                velocity: d * ds,
            }
        })
        .collect();
    Trajectory::new(period, points).map_err(arm_err)
}

/// Every distinct state (by time stamp) an arm publishes, collected by a thread that polls
/// it every millisecond, so a test can look at the whole run afterwards.
#[derive(Debug)]
pub struct StateLog {
    stop: Arc<AtomicBool>,
    states: Arc<Mutex<Vec<ArmState>>>,
    thread: Option<JoinHandle<()>>,
}

impl StateLog {
    /// Starts the polling thread on `arm`; [`StateLog::finish`] (or dropping the log) stops it.
    pub fn start(arm: Arc<dyn Arm>) -> StateLog {
        let stop = Arc::new(AtomicBool::new(false));
        let states = Arc::new(Mutex::new(Vec::with_capacity(1 << 16)));
        let (flag, shared) = (Arc::clone(&stop), Arc::clone(&states));
        let thread = std::thread::spawn(move || {
            let mut last: Option<Duration> = None;
            while !flag.load(Ordering::Acquire) {
                let s = arm.state();
                if last != Some(s.time) {
                    last = Some(s.time);
                    shared
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .push(s);
                }
                std::thread::sleep(POLL);
            }
        });
        StateLog {
            stop,
            states,
            thread: Some(thread),
        }
    }

    /// The states so far.
    pub fn snapshot(&self) -> Vec<ArmState> {
        self.states
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Stops polling; every state collected.
    pub fn finish(mut self) -> Vec<ArmState> {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.snapshot()
    }
}

impl Drop for StateLog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
