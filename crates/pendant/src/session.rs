//! A session's set-up: the task, the arm description and its model, and the folder the
//! recordings and the saved task go to; why a session cannot start; and Save, which edits the
//! task file through the planner so the person's comments and layout stay.

use std::path::{Path as FsPath, PathBuf};
use std::time::Duration;

use arm_interface::TeachParams;
use planner::timing::TimingLimits;
use planner::{Demonstration, LearningParams, Task, TaskEdit, TaskEditError};

/// A session that cannot start: [`Config::load`] or [`crate::App::new`] failed.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The task file cannot be used (the planner's error names the file, line and key).
    #[error(transparent)]
    Task(#[from] planner::InputError),
    /// The arm config cannot be used (the error names the file, line and field).
    #[error(transparent)]
    Arm(#[from] arm_model::ConfigError),
    /// The URDF the arm config names cannot be made into a model.
    #[error("{path}: {source}")]
    Urdf {
        /// The URDF file, resolved against the arm config's folder.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: Box<arm_model::UrdfError>,
    },
    /// The arm config does not give timing limits for every joint.
    #[error(transparent)]
    Timing(#[from] planner::ReplayError),
    /// The task has no `[learning]` table, so relearning with `[` `]` `{` `}` would have no
    /// starting values.
    #[error("task {task}: learning parameters are missing ([learning] with aoi and sat)")]
    NoLearning {
        /// The task file.
        task: PathBuf,
    },
    /// Reading the task file's text, creating the session folder or starting the planning
    /// thread failed.
    #[error("{path}: {source}")]
    Io {
        /// The task file, the session folder, or `<planning thread>`.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}

/// Everything a session is set up from.
#[derive(Debug, Clone)]
pub struct Config {
    /// The arm description (bus, drives, teach and recorder settings).
    pub arm: arm_model::ArmConfig,
    /// The task: planning space, obstacles, demonstrations listed in the file, learning
    /// parameters.
    pub task: Task,
    /// The task file's text, rewritten by Save.
    pub task_text: String,
    /// The kinematic and dynamic model built from the arm config's URDF.
    pub model: arm_model::ArmModel,
    /// Teach mode settings from the config's `[teach]` (damping, friction compensation,
    /// enabling timeout), sent with every `t`.
    pub teach: TeachParams,
    /// The recorder's sample period, from `[recorder]`.
    pub sample_period: Duration,
    /// Joint limits for timing previews and replays, from the config's joints.
    pub limits: TimingLimits,
    /// The arm's control cycle: replayed trajectories have one setpoint per cycle.
    pub period: Duration,
    /// Where recordings and the saved task go.
    pub session: PathBuf,
    /// On a terminal that reports no key releases, how long the enabling key counts as held
    /// after a first press before its first auto-repeat must arrive (after that, the teach
    /// `enabling_timeout` past each repeat). [`crate::DEFAULT_REPEAT_GRACE`] unless set.
    pub repeat_grace: Duration,
}

impl Config {
    /// Reads the task and the arm description (and its URDF).
    pub fn load(task: &FsPath, arm: &FsPath, session: &FsPath) -> Result<Config, SessionError> {
        let arm_config = arm_model::ArmConfig::load(arm)?;
        let (task, task_text) = Config::load_task(task)?;
        Config::new(arm_config, task, task_text, session)
    }

    /// Reads a task file: the task (and the demonstrations it names) and its text, which Save
    /// edits.
    pub fn load_task(task: &FsPath) -> Result<(Task, String), SessionError> {
        // Loaded first: the task's input policy (a regular file within its bound) holds
        // before its text is read again for the session.
        let loaded = Task::load(task)?;
        let task_text = std::fs::read_to_string(task).map_err(|source| SessionError::Io {
            path: task.to_path_buf(),
            source,
        })?;
        Ok((loaded, task_text))
    }

    /// A session from an arm description and a task already read (from files, or from text
    /// built into the binary: `marcha pendant` without `--arm` or `--task`); `task_text` is
    /// the task's text, which Save edits.
    pub fn new(
        arm_config: arm_model::ArmConfig,
        task: Task,
        task_text: String,
        session: &FsPath,
    ) -> Result<Config, SessionError> {
        let model =
            arm_model::ArmModel::from_config(&arm_config).map_err(|source| SessionError::Urdf {
                path: arm_config.urdf_path(),
                source: Box::new(source),
            })?;
        let mut damping = arm_model::Joints::zeros();
        for (d, v) in damping.iter_mut().zip(&arm_config.teach.damping) {
            *d = *v;
        }
        Ok(Config {
            arm: arm_config.clone(),
            task,
            task_text,
            model,
            teach: TeachParams {
                damping,
                friction_compensation: arm_config.teach.friction_compensation,
                enabling_timeout: arm_config.teach.enable_timeout,
            },
            sample_period: arm_config.recorder.sample_period,
            limits: TimingLimits::from_config(&arm_config)?,
            period: arm_config.cycle_period(),
            session: session.to_path_buf(),
            repeat_grace: crate::enabling::DEFAULT_REPEAT_GRACE,
        })
    }

    /// Writes the session's task to `dest`: the task file's text with `[learning]`'s `aoi`,
    /// `sat` and `demonstrations` set to `learning` and `demos`, everything else kept. It
    /// never writes over a demonstration or an image the task reads; it may replace the task
    /// file itself, which is how a session started from its own `task.toml` saves.
    pub fn save_task(
        &self,
        dest: &FsPath,
        demos: &[Demonstration],
        learning: &LearningParams,
    ) -> Result<(), TaskEditError> {
        let mut edit = TaskEdit::parse(&self.task_text, &self.task.file)?;
        edit.set_learning(learning, demos, &self.session);
        let own = fileio::FileId::of_path(&self.task.file);
        let inputs = (self.task.inputs.iter().copied())
            .filter(|id| Some(*id) != own)
            .chain(
                demos
                    .iter()
                    .filter_map(|d| fileio::FileId::of_path(&d.file)),
            );
        edit.save(dest, inputs)?;
        Ok(())
    }
}
