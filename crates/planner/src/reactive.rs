//! Reactive replay: a replay that goes on when a person pushes the tool off its path. The
//! driver gives way to a push and ends the track as pushed once the arm rests (the
//! `[push]` table of the arm description); the learned D is a potential over the whole
//! space, so from wherever the push left the tool the descent of D is the path again. This
//! loop streams a trajectory, and when its track ends pushed it takes the pose the arm holds,
//! has the caller plan and time a new one from there (a descent of D and
//! [`crate::trajectory_from_path`], milliseconds), and streams that, until the goal is
//! reached, a fault stops the arm, or the re-plans run out.

use std::time::Duration;

use arm_interface::{Arm, ArmState, TrackProgress, Trajectory};

use crate::stream::{Pacer, StreamError, stream};

/// A trajectory the caller planned from a pose, with its path's length.
#[derive(Debug, Clone)]
pub struct Planned {
    /// The timed trajectory from the pose the arm holds.
    pub trajectory: Trajectory,
    /// The planned path's length, in the task's coordinates (m for a tool-position task).
    pub path_length: f64,
}

/// A re-plan after a push, as reported to the caller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replan {
    /// 1 for the first re-plan of this replay.
    pub count: usize,
    /// How far the push moved the tool: from where it was when the arm began to give way to
    /// where it came to rest, m.
    pub pushed_by: f64,
    /// The new path's length (see [`Planned::path_length`]).
    pub path_length: f64,
    /// Setpoints in the new trajectory.
    pub setpoints: usize,
    /// On the arm's clock, when the new trajectory was sent.
    pub at: Duration,
}

/// What a reactive replay reports as it goes.
#[derive(Debug, Clone, Copy)]
pub enum ReactiveEvent<'a> {
    /// A new progress of the trajectory streamed now, with the state that carried it.
    Progress(TrackProgress, &'a ArmState),
    /// The tool was pushed and the replay planned again from where it rests.
    Replanned(Replan),
}

/// How a reactive replay runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReactiveOptions {
    /// Off: a push ends the replay with [`StreamError::Pushed`], as [`stream`] does.
    pub reactive: bool,
    /// The most re-plans one replay makes; one more push ends it.
    pub max_replans: usize,
    /// How often the arm's state is polled.
    pub poll: Duration,
}

impl ReactiveOptions {
    /// Reactive, at most [`MAX_REPLANS`] re-plans, polling every `poll`.
    pub fn new(poll: Duration) -> ReactiveOptions {
        ReactiveOptions {
            reactive: true,
            max_replans: MAX_REPLANS,
            poll,
        }
    }
}

/// What a re-plan may fail with: the planner's or the timing's own error.
pub type ReplanError = Box<dyn std::error::Error + Send + Sync>;

/// The default bound on re-plans in one replay.
pub const MAX_REPLANS: usize = 20;

/// Why a reactive replay did not reach its goal.
#[derive(Debug, thiserror::Error)]
pub enum ReactiveError {
    /// Streaming failed: a quick stop, a refusal, the arm left tracking, a timeout (or a
    /// push, when not reactive).
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// No path or trajectory from the pose a push left the arm in.
    #[error("cannot plan again from where the push left the tool (re-plan {count})")]
    Plan {
        /// Which re-plan failed, from 1.
        count: usize,
        /// The planner's error.
        #[source]
        source: ReplanError,
    },
    /// The tool was pushed more often than [`ReactiveOptions::max_replans`].
    #[error("the tool was pushed off the path {max} times; the replay stops here, holding")]
    TooManyReplans {
        /// The bound.
        max: usize,
    },
}

/// How a reactive replay went.
#[derive(Debug, Clone, PartialEq)]
pub struct ReactiveReport {
    /// From the first request to the state that showed the last setpoint done.
    pub duration: Duration,
    /// Every re-plan, in order.
    pub replans: Vec<Replan>,
    /// Largest following error while tracking the last trajectory streamed, rad.
    pub max_following_error: f64,
    /// The state that showed the last setpoint done.
    pub last: ArmState,
}

/// Streams `first` into `arm` (holding, at its first point) and, each time a push ends the
/// track, calls `replan` with the state of the arm holding where the push left it (plan
/// from its `setpoint`, the pose held) and streams what it returns, reporting through
/// `events`.
pub fn replay_reactive(
    arm: &dyn Arm,
    first: Trajectory,
    replan: &mut dyn FnMut(&ArmState) -> Result<Planned, ReplanError>,
    pacer: &mut dyn Pacer,
    options: ReactiveOptions,
    events: &mut dyn FnMut(ReactiveEvent<'_>),
) -> Result<ReactiveReport, ReactiveError> {
    let started = pacer.now();
    let mut replans: Vec<Replan> = Vec::new();
    let mut trajectory = first;
    loop {
        // Where the tool was when the arm last tracked, before any push.
        let mut tracked_at = arm.state().tool.translation.vector;
        let result = stream(arm, trajectory, pacer, options.poll, &mut |p, s| {
            if p.push == arm_interface::TrackPush::None {
                tracked_at = s.tool.translation.vector;
            }
            events(ReactiveEvent::Progress(p, s));
        });
        match result {
            Ok(report) => {
                return Ok(ReactiveReport {
                    duration: pacer.now().saturating_sub(started),
                    replans,
                    max_following_error: report.max_following_error,
                    last: report.last,
                });
            }
            Err(StreamError::Pushed { state, .. }) if options.reactive => {
                if replans.len() >= options.max_replans {
                    return Err(ReactiveError::TooManyReplans {
                        max: options.max_replans,
                    });
                }
                let count = replans.len() + 1;
                let planned =
                    replan(&state).map_err(|source| ReactiveError::Plan { count, source })?;
                let replan = Replan {
                    count,
                    pushed_by: (state.tool.translation.vector - tracked_at).norm(),
                    path_length: planned.path_length,
                    setpoints: planned.trajectory.len(),
                    at: pacer.now(),
                };
                events(ReactiveEvent::Replanned(replan));
                replans.push(replan);
                trajectory = planned.trajectory;
            }
            Err(e) => return Err(e.into()),
        }
    }
}
