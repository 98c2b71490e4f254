//! The master side of the tests: the driver (`driver::CanopenArm` on `canopen::SocketCanBus`,
//! the wall clock), waits on its state with deadlines, a log of every state it publishes,
//! and simple timed joint moves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use arm::{ArmConfig, ArmModel, Joints};
use canopen::SystemClock;
use driver::{
    Arm, ArmState, CanopenArm, ControllerOptions, Phase, Trajectory, TrajectoryPoint, wait_until,
};

use crate::{E2eError, arm_config_path, vcan};

/// How often waits poll the arm's state.
const POLL: Duration = Duration::from_millis(1);

/// Consecutive cycles without a drive's TPDO that stop the arm in these tests: 15 (60 ms at
/// 250 Hz), the same tolerance as the drives' heartbeat timeout in config/arm/manfred.toml,
/// rather than the driver's default 5 (20 ms). Both processes run on a general-purpose kernel
/// (in the QEMU guest, under emulation, on a shared 2-core machine), where the simulator's
/// process was measured silent for 30-190 ms at times; a real-time host keeps the default.
/// Losing the drives is still detected well within the 100 ms the fault test asks for.
pub const STALE_CYCLES: u32 = 15;

/// The master's timeout for each drive's heartbeat (20 ms period) in these tests: 80 ms
/// instead of manfred.toml's 60 ms, so that, like [`STALE_CYCLES`], it tolerates the
/// simulator's process being silent for 60 ms (a beat is due every 20 ms, so 60 ms of
/// silence can end 80 ms after the last beat). Lost drives are reported by the stale process
/// data first, 60 ms after they went silent.
pub const DRIVE_HEARTBEAT_TIMEOUT: Duration = Duration::from_millis(80);

/// The controller tuning of the tests: the defaults with [`STALE_CYCLES`].
pub fn options() -> ControllerOptions {
    ControllerOptions {
        stale_cycles: STALE_CYCLES,
        ..ControllerOptions::default()
    }
}

/// The driver on the test interface.
pub struct Master {
    pub arm: Arc<CanopenArm>,
    pub clock: Arc<SystemClock>,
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

fn arm_err(e: impl std::fmt::Display) -> E2eError {
    E2eError::Arm {
        message: e.to_string(),
    }
}

impl Master {
    /// Loads config/arm/manfred.toml and starts the control thread on the interface.
    pub fn start(options: ControllerOptions) -> Result<Master, E2eError> {
        let path = arm_config_path();
        let mut config = ArmConfig::load(&path).map_err(arm_err)?;
        config.heartbeat.drive_timeout = DRIVE_HEARTBEAT_TIMEOUT;
        let model = ArmModel::from_config(&config).map_err(arm_err)?;
        let driver_model = ArmModel::from_config(&config).map_err(arm_err)?;
        let bus = vcan::open()?;
        let clock = Arc::new(SystemClock::new());
        let arm =
            CanopenArm::spawn_with(Box::new(bus), clock.clone(), &config, driver_model, options)
                .map_err(arm_err)?;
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

    /// Bring-up, then enable: returns the first state holding the pose.
    pub fn bring_up_and_hold(&self, timeout: Duration) -> Result<ArmState, E2eError> {
        self.arm.bring_up().map_err(arm_err)?;
        self.wait("bring-up (phase disabled)", timeout, |s| {
            s.phase == Phase::Disabled || matches!(s.phase, Phase::QuickStopped { .. })
        })
        .and_then(|s| match s.phase {
            Phase::QuickStopped { reason } => Err(arm_err(format!("bring-up failed: {reason}"))),
            _ => Ok(s),
        })?;
        self.arm.enable().map_err(arm_err)?;
        self.wait("enable (phase holding)", timeout, |s| {
            s.phase == Phase::Holding || matches!(s.phase, Phase::QuickStopped { .. })
        })
        .and_then(|s| match s.phase {
            Phase::QuickStopped { reason } => Err(arm_err(format!("enable failed: {reason}"))),
            _ => Ok(s),
        })
    }

    /// Streams `trajectory` and waits for its end (back to holding), failing on a stop.
    pub fn track(&self, trajectory: Trajectory, timeout: Duration) -> Result<ArmState, E2eError> {
        let len = trajectory.len();
        self.arm.track(trajectory).map_err(arm_err)?;
        let s = self.wait("the trajectory's end", timeout, |s| {
            matches!(s.phase, Phase::QuickStopped { .. })
                || (s.phase != Phase::Tracking && s.track.is_some_and(|t| t.len == len && t.done()))
                || s.last_refusal.is_some_and(|r| r.request == "track")
        })?;
        match s.phase {
            Phase::QuickStopped { reason } => {
                Err(arm_err(format!("stopped while tracking: {reason}")))
            }
            _ if s.track.is_none_or(|t| t.len != len) => Err(arm_err(format!(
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
