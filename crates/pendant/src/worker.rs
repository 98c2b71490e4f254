//! The planning worker: FM Learning, the second wave, gradient descent, IK and timing run on
//! their own thread so the UI thread never waits for them. Jobs go in over a channel; results
//! come back over another and the app picks them up with `try_recv` each frame.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, TryRecvError, channel};
use std::thread::JoinHandle;
use std::time::Duration;

use arm_interface::Trajectory;
use arm_model::{ArmModel, Joints};
use planner::{Demonstration, Environment, LearningParams, Path, Plan, Task};

use planner::timing::{TimingLimits, trajectory_from_path};

/// What the worker is asked to do.
#[derive(Debug, Clone)]
pub enum Job {
    /// FM Learning on these demonstrations with these parameters, then the second wave.
    Learn {
        /// Every demonstration to learn from, already in the task's planning space; they
        /// replace the task file's list for this job.
        demos: Vec<Demonstration>,
        /// Area of influence and saturation to learn with (replacing the task's
        /// `[learning]`).
        params: LearningParams,
    },
    /// A path from the arm's configuration `start` down the latest plan, and its timing at
    /// `speed`; `replay` says the app will stream it as soon as it arrives.
    Preview {
        /// Joint configuration to start from, rad: the arm's measured pose when asked.
        start: Joints,
        /// Speed override: the timing's `speed` factor on the limits (the pendant's `+`/`-`
        /// keep it in 0.1..=1.0).
        speed: f64,
        /// Whether the app streams the result to the arm on arrival (`g`) or only draws it
        /// (`p`).
        replay: bool,
    },
}

/// What comes back, one per job, in the order the jobs were sent.
#[derive(Debug)]
pub enum Outcome {
    /// A [`Job::Learn`] succeeded; the worker keeps this plan for later previews.
    Learned {
        /// The learned plan (both waves), shared with the worker.
        plan: Arc<Plan>,
        /// How many demonstrations it was learned from.
        demos: usize,
        /// The parameters it was learned with.
        params: LearningParams,
        /// The path from the start of the latest demonstration, the learned skill itself.
        path: Option<Path>,
    },
    /// A [`Job::Preview`] succeeded.
    Previewed {
        /// The path down the plan's D from the start pose to the goal, in the task's planning
        /// space.
        path: Path,
        /// That path in joint space, timed for the arm's control cycle at the job's speed.
        trajectory: Trajectory,
        /// The job's `replay` flag, passed back.
        replay: bool,
    },
    /// A job failed; the message names what and why.
    Failed {
        /// `"learn"`, `"preview"` or `"replay"`.
        job: &'static str,
        /// The planner's, the task space's or the timing's error message.
        message: String,
    },
}

/// The handle: send jobs, poll outcomes. Dropping it ends the thread after its current job;
/// jobs still queued are discarded (nobody is left to collect their outcomes, and a learn
/// can take seconds).
#[derive(Debug)]
pub struct Worker {
    jobs: Option<Sender<Job>>,
    outcomes: Receiver<Outcome>,
    thread: Option<JoinHandle<()>>,
    busy: usize,
    /// Set on drop: the thread takes no further job.
    closing: Arc<AtomicBool>,
}

/// Everything the worker needs that does not change during a session.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The task (planning space, obstacles, path settings); its environment is built on the
    /// first learn and kept.
    pub task: Task,
    /// The arm model, for the task-space mapping and the inverse kinematics of previews.
    pub model: ArmModel,
    /// Joint velocity, acceleration and jerk limits the timing respects at full speed.
    pub limits: TimingLimits,
    /// The arm's control cycle: a preview's trajectory has one setpoint per period.
    pub period: Duration,
}

impl Worker {
    /// Starts the worker thread (`pendant-planner`); fails only when the OS refuses a thread.
    pub fn spawn(setup: Setup) -> Result<Worker, std::io::Error> {
        let mut env: Option<Environment> = None;
        let mut plan: Option<Arc<Plan>> = None;
        Worker::spawn_with(move |job| run(&setup, &mut env, &mut plan, job))
    }

    /// The worker thread with `work` doing each job (the planner in [`Worker::spawn`]).
    fn spawn_with(
        work: impl FnMut(Job) -> Outcome + Send + 'static,
    ) -> Result<Worker, std::io::Error> {
        let (jobs, job_rx) = channel::<Job>();
        let (out_tx, outcomes) = channel::<Outcome>();
        let closing = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&closing);
        let thread = std::thread::Builder::new()
            .name("pendant-planner".to_owned())
            .spawn(move || serve(work, &job_rx, &out_tx, &flag))?;
        Ok(Worker {
            jobs: Some(jobs),
            outcomes,
            thread: Some(thread),
            busy: 0,
            closing,
        })
    }

    /// Queue a job; false when the worker thread is gone.
    pub fn submit(&mut self, job: Job) -> bool {
        let sent = self.jobs.as_ref().is_some_and(|j| j.send(job).is_ok());
        if sent {
            self.busy += 1;
        }
        sent
    }

    /// Jobs submitted whose outcome has not been collected.
    pub fn busy(&self) -> usize {
        self.busy
    }

    /// The next outcome, if one is ready.
    pub fn poll(&mut self) -> Option<Outcome> {
        match self.outcomes.try_recv() {
            Ok(o) => {
                self.busy = self.busy.saturating_sub(1);
                Some(o)
            }
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => {
                self.busy = 0;
                None
            }
        }
    }

    /// Wait up to `timeout` for the next outcome (tests and shutdown only; never the UI loop).
    /// Like [`Worker::poll`], a thread that is gone leaves nothing busy.
    pub fn wait(&mut self, timeout: Duration) -> Option<Outcome> {
        match self.outcomes.recv_timeout(timeout) {
            Ok(o) => {
                self.busy = self.busy.saturating_sub(1);
                Some(o)
            }
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => {
                self.busy = 0;
                None
            }
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.closing.store(true, Ordering::Release);
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            // The thread ends after its current job; a panic in it has been reported already.
            let _ = t.join();
        }
    }
}

/// The thread's loop: one job at a time, in order, until the handle is dropped (`closing`,
/// checked before each job, so queued jobs are discarded) or its channels close.
fn serve(
    mut work: impl FnMut(Job) -> Outcome,
    jobs: &Receiver<Job>,
    out: &Sender<Outcome>,
    closing: &AtomicBool,
) {
    while let Ok(job) = jobs.recv() {
        if closing.load(Ordering::Acquire) {
            return;
        }
        if out.send(work(job)).is_err() {
            return;
        }
    }
}

/// One job with the planner; the environment and the latest plan carry over between jobs.
fn run(
    setup: &Setup,
    env: &mut Option<Environment>,
    plan: &mut Option<Arc<Plan>>,
    job: Job,
) -> Outcome {
    let outcome = match job {
        Job::Learn { demos, params } => learn(setup, env, demos, params)
            .map(|(p, outcome)| {
                *plan = Some(p);
                outcome
            })
            .map_err(|message| Outcome::Failed {
                job: "learn",
                message,
            }),
        Job::Preview {
            start,
            speed,
            replay,
        } => match plan {
            None => Err(Outcome::Failed {
                job: "preview",
                message: "nothing learned yet: record a demonstration and learn first".to_owned(),
            }),
            Some(p) => {
                preview(setup, p, &start, speed, replay).map_err(|message| Outcome::Failed {
                    job: if replay { "replay" } else { "preview" },
                    message,
                })
            }
        },
    };
    match outcome {
        Ok(o) | Err(o) => o,
    }
}

fn learn(
    setup: &Setup,
    env: &mut Option<Environment>,
    demos: Vec<Demonstration>,
    params: LearningParams,
) -> Result<(Arc<Plan>, Outcome), String> {
    let fail = |message: String| message;
    if env.is_none() {
        *env = Some(Environment::from_task(&setup.task).map_err(|e| fail(e.to_string()))?);
    }
    let Some(environment) = env.as_ref() else {
        return Err(fail("no environment".to_owned()));
    };
    let mut task = setup.task.clone();
    task.demonstrations = demos;
    task.learning = Some(params.clone());
    let (_, plan) =
        planner::learn_task(&task, environment, &mut |_| {}).map_err(|e| fail(e.to_string()))?;
    let path = task
        .demonstrations
        .last()
        .and_then(|d| plan.path_from(d.first(), &task.path).ok());
    let plan = Arc::new(plan);
    Ok((
        plan.clone(),
        Outcome::Learned {
            plan,
            demos: task.demonstrations.len(),
            params,
            path,
        },
    ))
}

fn preview(
    setup: &Setup,
    plan: &Plan,
    start: &Joints,
    speed: f64,
    replay: bool,
) -> Result<Outcome, String> {
    let columns = setup.task.space.columns();
    let space =
        arm_model::ArmCoordinates::new(&setup.model, &columns, start).map_err(|e| e.to_string())?;
    let x = space.to_space(start);
    let path = plan
        .path_from(&x, &setup.task.path)
        .map_err(|e| e.to_string())?;
    let trajectory = trajectory_from_path(
        &setup.model,
        &setup.task.space,
        &path,
        start,
        &setup.limits,
        setup.period,
        speed,
    )
    .map_err(|e| e.to_string())?;
    Ok(Outcome::Previewed {
        path,
        trajectory,
        replay,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;
    use std::sync::mpsc::sync_channel;

    fn failed(job: &'static str) -> Outcome {
        Outcome::Failed {
            job,
            message: String::new(),
        }
    }

    fn preview() -> Job {
        Job::Preview {
            start: Joints::zeros(),
            speed: 1.0,
            replay: false,
        }
    }

    #[test]
    fn drop_finishes_the_current_job_and_discards_the_queued_ones() {
        let (started_tx, started) = sync_channel::<()>(0);
        let (release, release_rx) = sync_channel::<()>(0);
        let ran = Arc::new(Mutex::new(0));
        let count = Arc::clone(&ran);
        let mut worker = Worker::spawn_with(move |_| {
            let mut n = count.lock().unwrap();
            *n += 1;
            if *n == 1 {
                drop(n);
                started_tx.send(()).unwrap();
                release_rx.recv().unwrap();
            }
            failed("preview")
        })
        .unwrap();
        for _ in 0..3 {
            assert!(worker.submit(preview()));
        }
        started.recv().unwrap(); // the first job is running, two wait
        let closing = Arc::clone(&worker.closing);
        let releaser = std::thread::spawn(move || {
            // Lets the current job end once the handle is being dropped.
            while !closing.load(Ordering::Acquire) {
                std::thread::sleep(Duration::from_millis(1));
            }
            release.send(()).unwrap();
        });
        drop(worker);
        releaser.join().unwrap();
        assert_eq!(*ran.lock().unwrap(), 1, "queued jobs ran after the drop");
    }

    #[test]
    fn wait_clears_busy_when_the_thread_is_gone() {
        let (jobs, _job_rx) = channel::<Job>();
        let (out_tx, outcomes) = channel::<Outcome>();
        out_tx.send(failed("learn")).unwrap();
        drop(out_tx);
        let mut worker = Worker {
            jobs: Some(jobs),
            outcomes,
            thread: None,
            busy: 3,
            closing: Arc::new(AtomicBool::new(false)),
        };
        assert!(worker.wait(Duration::from_millis(10)).is_some());
        assert_eq!(worker.busy(), 2);
        assert!(worker.wait(Duration::from_millis(10)).is_none());
        assert_eq!(worker.busy(), 0, "no thread is left to answer");
    }
}
