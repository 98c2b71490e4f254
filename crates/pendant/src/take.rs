//! The demonstration being recorded, through the planner's recorder (`planner::recorder`): the
//! file format, durability, the atomic rename and the recovery of a killed session's leftovers
//! all live there; this module only chooses who samples and finds the leftovers.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use arm_interface::Clock;
use arm_interface::{Arm, ArmState};
use planner::recorder::Recovered;
use planner::recorder::{Recorder, RecorderError, Recording, recover};

/// Who takes the samples.
#[derive(Debug)]
enum Sampler {
    /// The UI loop, once per tick: for an arm whose time moves only when the caller steps it
    /// (the app's tests), where a thread on the wall clock would miss the stepped samples.
    Tick(Recorder),
    /// The driver's recording thread: the file writes and their periodic `sync_data` stay off
    /// the UI thread, and a slow frame does not cost a sample.
    Thread(Recording),
}

/// One recording in progress.
#[derive(Debug)]
pub(crate) struct Take {
    sampler: Sampler,
    /// The arm's time when it started, for the elapsed time on the status bar.
    started: Duration,
    target: PathBuf,
}

impl Take {
    /// Starts `dir/NAME.csv.part`, sampled every `period` of the arm's time from `state`
    /// (written at once as the first row). With a `clock`, on the driver's recording thread.
    pub(crate) fn start(
        dir: &Path,
        name: &str,
        period: Duration,
        arm: &Arc<dyn Arm>,
        state: &ArmState,
        clock: Option<&Arc<dyn Clock>>,
    ) -> Result<Take, RecorderError> {
        let mut recorder = Recorder::create(dir, name, period)?;
        let target = recorder.target_path().to_path_buf();
        let sampler = match clock {
            Some(clock) => Sampler::Thread(Recording::start(
                Arc::clone(arm),
                Arc::clone(clock),
                recorder,
            )?),
            None => {
                recorder.sample(state)?;
                Sampler::Tick(recorder)
            }
        };
        Ok(Take {
            sampler,
            started: state.time,
            target,
        })
    }

    /// Called once per UI tick with the arm's latest state. `Ok(false)` when the recording
    /// thread has stopped by itself: [`Take::finish`] then returns its error.
    pub(crate) fn tick(&mut self, state: &ArmState) -> Result<bool, RecorderError> {
        match &mut self.sampler {
            Sampler::Tick(r) => r.sample(state).map(|_| true),
            Sampler::Thread(r) => Ok(r.is_running()),
        }
    }

    pub(crate) fn samples(&self) -> u64 {
        match &self.sampler {
            Sampler::Tick(r) => r.samples(),
            Sampler::Thread(r) => r.samples(),
        }
    }

    /// The `.csv` the recording becomes.
    pub(crate) fn target(&self) -> &Path {
        &self.target
    }

    /// Time recorded so far, on the arm's clock.
    pub(crate) fn elapsed(&self, now: Duration) -> Duration {
        now.saturating_sub(self.started)
    }

    /// Stops sampling, syncs and renames `NAME.csv.part` to `NAME.csv`.
    pub(crate) fn finish(self) -> Result<PathBuf, RecorderError> {
        match self.sampler {
            Sampler::Tick(r) => r.finish(),
            Sampler::Thread(r) => r.finish(),
        }
    }
}

/// The pendant's recordings are `demo-NNN.csv`.
pub(crate) fn demo_name(k: usize) -> String {
    format!("demo-{k:03}")
}

/// Why a demonstration could not be discarded.
#[derive(Debug, thiserror::Error)]
pub(crate) enum DiscardError {
    /// Only the session folder's own recordings are moved: a task's file is the user's.
    #[error("it is not a file of the session folder {0}")]
    NotInSession(PathBuf),
    /// A directory, a FIFO, a symbolic link or the like: left alone.
    #[error("it is not a regular file")]
    NotAFile,
    /// The move itself failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder at fault.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}

/// Moves `file`, a regular file directly in `session`, to `session/discarded/` under its own
/// name (`NAME.1.csv`, `NAME.2.csv`, ... when a discarded file has it already), by a rename:
/// the file is in one place or the other, whole. Returns where it went.
pub(crate) fn discard(session: &Path, file: &Path) -> Result<PathBuf, DiscardError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DiscardError::Io { path, source }
    };
    let dir = std::fs::canonicalize(session).map_err(io(session))?;
    let parent = file
        .parent()
        .map(std::fs::canonicalize)
        .transpose()
        .map_err(io(file))?;
    let (Some(parent), Some(name)) = (parent, file.file_name()) else {
        return Err(DiscardError::NotInSession(session.to_path_buf()));
    };
    if parent != dir {
        return Err(DiscardError::NotInSession(session.to_path_buf()));
    }
    let from = dir.join(name);
    if !std::fs::symlink_metadata(&from)
        .map_err(io(&from))?
        .file_type()
        .is_file()
    {
        return Err(DiscardError::NotAFile);
    }
    let aside = dir.join("discarded");
    std::fs::create_dir_all(&aside).map_err(io(&aside))?;
    let stem = from
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let to = (0..10_000)
        .map(|k| match k {
            0 => aside.join(name),
            k => aside.join(format!("{stem}.{k}.csv")),
        })
        .find(|p| std::fs::symlink_metadata(p).is_err())
        .ok_or_else(|| DiscardError::Io {
            path: aside.clone(),
            source: std::io::Error::new(std::io::ErrorKind::AlreadyExists, "no free name"),
        })?;
    std::fs::rename(&from, &to).map_err(io(&from))?;
    Ok(to)
}

/// Recovers every `demo-*.csv.part` a killed session left in `dir` (each becomes its `.csv`,
/// a torn last line dropped); one result per file, in name order. A file that cannot be
/// recovered is left as it is and its error names it.
pub(crate) fn recover_leftovers(dir: &Path) -> Vec<Result<Recovered, RecorderError>> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut parts: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("demo-") && n.ends_with(".csv.part"))
        })
        .collect();
    parts.sort();
    parts.iter().map(|p| recover(p)).collect()
}
