//! Streaming a timed trajectory into an arm: one `track` request, then watching the arm's
//! published state until the last setpoint is done, reporting progress on the way and naming
//! why when the arm stops, refuses or drops out of tracking.
//!
//! Waiting goes through a [`Pacer`] passed in, never the wall clock directly, so the same code
//! runs against a real arm ([`WallPacer`]) and in tests on simulated time (a pacer that steps
//! a [`arm_interface::FakeArm`]).

use std::time::Duration;

use arm_interface::{
    Arm, ArmError, ArmState, Clock, Phase, StopReason, TrackProgress, TrackPush, Trajectory,
};

/// How streaming waits: the time on the arm's clock and a way to let time pass.
pub trait Pacer {
    /// Now, on the clock the arm's states are stamped with.
    fn now(&self) -> Duration;
    /// Let `dt` pass (sleep on the wall clock, or step a simulation).
    fn pause(&mut self, dt: Duration);
}

/// A [`Pacer`] on a real clock: pauses by sleeping the calling thread.
#[derive(Debug)]
pub struct WallPacer<'c, C: Clock + ?Sized> {
    /// The clock the arm stamps its states with (the one it was spawned with).
    pub clock: &'c C,
}

impl<C: Clock + ?Sized> Pacer for WallPacer<'_, C> {
    fn now(&self) -> Duration {
        self.clock.now()
    }
    fn pause(&mut self, dt: Duration) {
        std::thread::sleep(dt);
    }
}

/// Why a trajectory did not run to its end.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The arm was not in [`Phase::Holding`] when streaming began; nothing was sent.
    #[error("the arm must be holding its pose to start a replay; it is {phase}")]
    NotHolding {
        /// The phase it was in.
        phase: Phase,
    },
    /// [`Arm::track`] returned an error (the request never reached the control loop).
    #[error("the arm did not accept the trajectory: {0}")]
    Request(#[source] ArmError),
    /// The control loop refused the `track` request (a new refusal appeared in the state).
    #[error("the arm refused the trajectory: {why}")]
    Refused {
        /// The driver's reason, in operator's words.
        why: &'static str,
    },
    /// The arm quick-stopped while tracking (fault, lost drive, watchdog, operator).
    #[error("the arm stopped at setpoint {index} of {len}: {reason}")]
    Stopped {
        /// Why the driver stopped.
        reason: StopReason,
        /// 0-based index of the last setpoint sent (0 before any).
        index: usize,
        /// Setpoints in the trajectory.
        len: usize,
    },
    /// The arm went to another phase than tracking, holding or quick stop (e.g. teach,
    /// disabled), or back to holding before the last setpoint.
    #[error("the arm left tracking at setpoint {index} of {len}, now {phase}")]
    Left {
        /// The phase it went to.
        phase: Phase,
        /// 0-based index of the last setpoint sent.
        index: usize,
        /// Setpoints in the trajectory.
        len: usize,
    },
    /// A person pushed the tool off the trajectory: the arm gave way, came to rest and holds
    /// where it was left (no fault; [`crate::reactive`] plans again from there).
    #[error(
        "the tool was pushed off the trajectory at setpoint {index} of {len}; the arm holds where it was left"
    )]
    Pushed {
        /// 0-based index of the last setpoint sent before the push.
        index: usize,
        /// Setpoints in the trajectory.
        len: usize,
        /// The state that showed the arm holding after the push.
        state: Box<ArmState>,
    },
    /// The last setpoint was not done within the trajectory's duration plus a quarter plus
    /// [`GRACE`] (plus the time the arm spent giving way to a push or slowed by the speed
    /// override).
    #[error("the trajectory was not done after {after:?} (setpoint {index} of {len})")]
    Timeout {
        /// Time waited on the pacer's clock since the request.
        after: Duration,
        /// 0-based index of the last setpoint sent.
        index: usize,
        /// Setpoints in the trajectory.
        len: usize,
    },
}

/// How a streamed trajectory went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamReport {
    /// From the request to the state that showed the last setpoint done, on the arm's clock.
    pub duration: Duration,
    /// Largest `|setpoint - measured position|` over the joints and the states seen while
    /// tracking, rad.
    pub max_following_error: f64,
    /// The state that showed the last setpoint done.
    pub last: ArmState,
}

/// How long past the trajectory's own duration streaming waits before giving up: the arm's
/// loop may start a few cycles late and a loaded machine may deschedule it for a while.
pub const GRACE: Duration = Duration::from_secs(2);

/// Streams `trajectory` into `arm` (which must be holding, at the trajectory's first point)
/// and waits, polling the arm's state every `poll` on `pacer`, until its last setpoint is
/// done. `progress` sees every new [`TrackProgress`] with the state that carried it.
pub fn stream(
    arm: &dyn Arm,
    trajectory: Trajectory,
    pacer: &mut dyn Pacer,
    poll: Duration,
    progress: &mut dyn FnMut(TrackProgress, &ArmState),
) -> Result<StreamReport, StreamError> {
    let before = arm.state();
    if before.phase != Phase::Holding {
        return Err(StreamError::NotHolding {
            phase: before.phase,
        });
    }
    let len = trajectory.len();
    let duration = trajectory.duration();
    let started = pacer.now();
    let deadline = duration + GRACE + duration / 4;
    let id = arm.track(trajectory).map_err(StreamError::Request)?;
    let mut last_progress: Option<TrackProgress> = None;
    let mut max_error: f64 = 0.0;
    // Time the arm spent giving way to a push, and what a speed override below 1 (or a
    // pause) held the playback back by: both extend the deadline.
    let mut slack = Duration::ZERO;
    loop {
        let state = arm.state();
        if let Some(r) = state.last_refusal
            && r.request == id
        {
            return Err(StreamError::Refused { why: r.why });
        }
        // This trajectory's progress, once the loop has taken the request: the state names
        // the request each progress report belongs to.
        let ours = state.track.filter(|p| p.request == id);
        let index = ours.map_or(0, |p| p.index);
        match state.phase {
            Phase::Tracking if ours.is_some_and(|p| p.push == TrackPush::Yielding) => {
                // Giving way: the setpoint is a torque, and no deadline runs.
                slack += poll;
            }
            Phase::Tracking => {
                if let Some(p) = ours {
                    slack += poll.mul_f64((1.0 - p.rate).clamp(0.0, 1.0));
                }
                max_error = max_error.max((state.setpoint - state.position).amax());
            }
            Phase::QuickStopped { reason } => {
                return Err(StreamError::Stopped { reason, index, len });
            }
            Phase::Holding => {}
            phase => return Err(StreamError::Left { phase, index, len }),
        }
        if let Some(p) = ours
            && last_progress != Some(p)
        {
            progress(p, &state);
            last_progress = Some(p);
        }
        if let Some(p) = ours
            && state.phase == Phase::Holding
        {
            if p.push == TrackPush::Yielded {
                return Err(StreamError::Pushed {
                    index,
                    len,
                    state: Box::new(state),
                });
            }
            if p.done() {
                return Ok(StreamReport {
                    duration: pacer.now().saturating_sub(started),
                    max_following_error: max_error,
                    last: state,
                });
            }
            // Taken, and holding before its last setpoint: something else took over.
            return Err(StreamError::Left {
                phase: state.phase,
                index,
                len,
            });
        }
        let waited = pacer.now().saturating_sub(started);
        if waited >= deadline + slack {
            return Err(StreamError::Timeout {
                after: waited,
                index,
                len,
            });
        }
        pacer.pause(poll);
    }
}
