//! FM², saturated FM² and FM Learning (the paper's sections II and III), driven by task files,
//! with the pictures that show them, and the replay of a path on the arm.
//!
//! The pipeline, each stage its own call so a caller can time or show it:
//! [`Task::load`] (task file and demonstrations) → [`Environment::from_task`] (obstacles,
//! enlargement, first wave W) → [`learn()`] (FM Learning, steps 1-6) or
//! [`Environment::saturated`] (plain FM²) → [`Plan::new`] (second wave D) →
//! [`Plan::path_from`] (gradient descent) → [`joint_path`] (inverse kinematics from the arm's
//! configuration) → [`time_scale`] (jerk-limited timing under the joint limits), the two
//! together [`trajectory_from_path`] → [`stream()`] (one setpoint per control cycle into any
//! `arm_interface::Arm`).

#![warn(missing_docs)]

pub mod approach;
pub mod demo;
pub mod descent;
pub mod error;
pub mod filter;
pub mod flow;
pub mod fm2;
pub mod learn;
pub mod margin;
pub mod occupancy;
pub mod orientation;
pub mod output;
pub mod path;
pub mod picture;
pub mod plan;
pub mod reactive;
pub mod recorder;
pub mod space;
pub mod stream;
pub mod task;
pub mod task_edit;
pub mod timing;

pub use approach::{ApproachError, ApproachMove, approach};
pub use demo::Demonstration;
pub use descent::Field;
pub use error::{InputError, PlanError, Problem};
pub use fm2::Environment;
pub use learn::{Learned, LearnedMap, Stage, learn, learn_map};
pub use orientation::OrientationModel;
pub use path::Path;
pub use plan::{
    Plan, learn_map_only, learn_only, learn_task, plan_task, plan_task_until, task_goal,
};
pub use reactive::{
    Planned, ReactiveError, ReactiveEvent, ReactiveOptions, ReactiveReport, Replan, ReplanError,
    replay_reactive,
};
pub use space::{Axis, Space, Unit};
pub use stream::{Pacer, StreamError, StreamReport, WallPacer, stream};
pub use task::{
    Approach, Connect, LearningParams, Method, PathParams, ReplayParams, Task, ToolOrientation,
};
pub use task_edit::{TaskEdit, TaskEditError};
pub use timing::{
    ReplayError, TimingLimits, ToolSpeed, joint_path, peak_tool_speed, time_scale, time_scale_on,
    trajectory_from_path,
};
