//! The pendant's state and its key handling: what each key does to the arm, the recorder and
//! the planning worker, and the event log. Rendering lives in `ui`.

use std::collections::{HashSet, VecDeque};
use std::path::{Path as FsPath, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use arm_interface::Clock;
use arm_interface::{Arm, ArmCommand, ArmState, BusState, Phase, Refusal, TrackPush};
use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use planner::{Demonstration, LearningParams, Path, Plan};

use crate::enabling::{EnablingKey, KeyReports};
use crate::payload::{DriftMeter, InputStep, PayloadInput};
use crate::session::{Config, SessionError};
use crate::sim::{JogDirection, SimControls};
use crate::take::{self, Take};
use crate::worker::{Job, Outcome, Setup, Worker};

/// How long the UI loop waits for a key before it refreshes the screen and samples the arm.
/// Below half the recorder's usual 20 ms period, so no sample is missed.
pub const FRAME: Duration = Duration::from_millis(8);

/// One jog key press moves the simulated hand this far (m).
pub const JOG_STEP: f64 = 0.005;

/// Lines of the event log kept.
const LOG_LINES: usize = 200;

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Quick stop every joint (Space, at any time).
    QuickStop,
    /// Clear a quick stop or fault (the drives come back disabled).
    Reset,
    /// Enable the drives when disabled; disable them otherwise.
    ToggleEnable,
    /// Home the joints whose encoders are not referenced (the arm disabled), so that it can
    /// be enabled.
    Home,
    /// Enter gravity-compensated teach mode, or leave it for hold.
    ToggleTeach,
    /// The enabling (deadman) key: teach mode floats while it is held (from press to release
    /// where the terminal reports releases, else while it repeats; see `enabling`).
    Enabling,
    /// Move the simulated hand one step.
    Jog(JogDirection),
    /// Start or stop recording a demonstration.
    ToggleRecord,
    /// Drop the last demonstration recorded or loaded from the session folder: its file is
    /// moved into `<session>/discarded/` (never deleted, never one of the task's own).
    Discard,
    /// Write the session's task file listing the demonstrations.
    Save,
    /// Reload the demonstrations: the task's, then every `demo-*.csv` in the session folder
    /// the task does not already list (compared by canonical path).
    Load,
    /// FM Learning on the demonstrations.
    Learn,
    /// Change the area of influence by this many millimetres (or task units / 1000).
    Aoi(i32),
    /// Change the saturation by this many hundredths.
    Sat(i32),
    /// Change the forgetting factor (`learning.forget`, the `flow` learner) by this many
    /// tenths, kept in 0.1 to 1.
    Forget(i32),
    /// Path from the current pose.
    Preview,
    /// Path from the current pose, streamed to the arm.
    Replay,
    /// Change the speed override by this many percent (kept in 10 % to 100 %, in 10 % steps);
    /// during a replay it also scales the running trajectory (up to the speed it was timed
    /// at).
    Speed(i32),
    /// Open the payload input (`w`): the tool's load, which the arm's g(q) counts.
    Payload,
    /// Pause the running replay on its path, or resume it (re-planned from where the arm is
    /// when it was moved in teach mode meanwhile).
    PauseReplay,
    /// Show or hide the key overlay (`?`, F1); while it is shown, any other bound key only
    /// hides it, except the quick stop, which still acts.
    ToggleHelp,
    /// Leave the UI loop (`q`, Ctrl-C); [`App::shutdown`] then finishes the recording and
    /// leaves the arm holding.
    Quit,
}

/// Which key does what; also the help overlay's content.
pub const KEYS: &[(&str, &str)] = &[
    ("Space", "QUICK STOP (always)"),
    ("c", "clear quick stop / fault"),
    ("e", "enable / disable drives"),
    ("h", "home: reference the joints (disabled)"),
    ("t", "teach mode on / off"),
    ("Enter", "enabling key: hold to float"),
    ("arrows", "sim, teach: jog hand x / z (enabling)"),
    ("PgUp/PgDn", "sim, teach: jog hand y"),
    ("r", "record start / stop"),
    ("x", "discard the last recording"),
    ("s / o", "save / load demonstrations"),
    ("l", "learn (FM Learning)"),
    ("[ ]", "aoi -/+ 5 mm (relearns)"),
    ("{ }", "sat -/+ 0.05 (relearns)"),
    ("( )", "forget -/+ 0.1 (old demos weigh less)"),
    ("p", "preview path from here"),
    ("g", "replay from here"),
    ("+ -", "speed +/- 10 % (a replay too)"),
    ("b", "pause / resume the replay"),
    ("w", "set the payload (kg[, x, y, z mm])"),
    ("?", "this help"),
    ("q", "quit"),
];

/// The key binding, as a pure function (tests and the help overlay agree with it).
pub fn action_for(key: &KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    let ctrl = key.modifiers.contains(KeyModifiers::CONTROL);
    Some(match key.code {
        KeyCode::Char(' ') => Action::QuickStop,
        KeyCode::Char('c') if ctrl => Action::Quit,
        KeyCode::Char('c') => Action::Reset,
        KeyCode::Char('e') => Action::ToggleEnable,
        KeyCode::Char('h') => Action::Home,
        KeyCode::Char('t') => Action::ToggleTeach,
        KeyCode::Enter => Action::Enabling,
        KeyCode::Left => Action::Jog(JogDirection::XMinus),
        KeyCode::Right => Action::Jog(JogDirection::XPlus),
        KeyCode::Up => Action::Jog(JogDirection::ZPlus),
        KeyCode::Down => Action::Jog(JogDirection::ZMinus),
        KeyCode::PageUp => Action::Jog(JogDirection::YPlus),
        KeyCode::PageDown => Action::Jog(JogDirection::YMinus),
        KeyCode::Char('r') => Action::ToggleRecord,
        KeyCode::Char('x') => Action::Discard,
        KeyCode::Char('s') => Action::Save,
        KeyCode::Char('o') => Action::Load,
        KeyCode::Char('l') => Action::Learn,
        KeyCode::Char('[') => Action::Aoi(-5),
        KeyCode::Char(']') => Action::Aoi(5),
        KeyCode::Char('{') => Action::Sat(-5),
        KeyCode::Char('(') => Action::Forget(-1),
        KeyCode::Char(')') => Action::Forget(1),
        KeyCode::Char('}') => Action::Sat(5),
        KeyCode::Char('p') => Action::Preview,
        KeyCode::Char('g') => Action::Replay,
        KeyCode::Char('+') | KeyCode::Char('=') => Action::Speed(10),
        KeyCode::Char('-') => Action::Speed(-10),
        KeyCode::Char('w') => Action::Payload,
        KeyCode::Char('b') => Action::PauseReplay,
        KeyCode::Char('?') | KeyCode::F(1) => Action::ToggleHelp,
        KeyCode::Char('q') => Action::Quit,
        _ => return None,
    })
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogLine {
    /// On the arm's clock.
    pub at: Duration,
    /// How the log pane marks it.
    pub level: Level,
    /// The message, one line, for the operator.
    pub text: String,
}

/// How serious a log line is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Progress and results: phase changes, learned, recorded, saved.
    Info,
    /// Something refused or skipped that the operator can act on (a refused request, a key
    /// that does nothing now, a file that cannot be read); the arm is unaffected.
    Warn,
    /// The arm stopped or something was lost: quick stops, a degraded CAN bus, a request that
    /// could not be queued, a recording that stopped.
    Fault,
}

/// The pendant session: the arm handle, the demonstrations, the plan, the recorder and the
/// event log, driven by [`App::run`] (or, in tests, [`App::apply`] and [`App::tick`]) and
/// drawn by its `Widget` impl. See the crate documentation for the key bindings.
pub struct App {
    pub(crate) arm: Arc<dyn Arm>,
    pub(crate) sim: Option<Box<dyn SimControls>>,
    pub(crate) config: Config,
    pub(crate) columns: Vec<String>,
    pub(crate) state: ArmState,
    pub(crate) demos: Vec<Demonstration>,
    pub(crate) learning: LearningParams,
    pub(crate) plan: Option<Arc<Plan>>,
    /// Largest finite D of the plan, for the heat map's scale.
    pub(crate) d_max: f64,
    pub(crate) learned_path: Option<Path>,
    /// The task's image obstacles on the planner's grid, drawn on the canvas (see `plane`).
    pub(crate) image_grid: Option<fmm::Grid<bool>>,
    pub(crate) preview: Option<Path>,
    pub(crate) recorder: Option<Take>,
    /// Set: recordings are sampled on the driver's recording thread paced by this clock.
    record_clock: Option<Arc<dyn Clock>>,
    pub(crate) speed: f64,
    /// Re-plans after pushes in the replay in progress (reactive replay), `None` when no
    /// replay of the pendant's is running.
    pub(crate) replans: Option<usize>,
    /// The running replay is paused (its override at 0), or was when it was left for teach.
    pub(crate) paused: bool,
    /// The speed the running replay was timed at, and the override it plays at.
    pub(crate) replay_speed: f64,
    pub(crate) replay_override: f64,
    pub(crate) log: VecDeque<LogLine>,
    pub(crate) help: bool,
    pub(crate) quit: bool,
    pub(crate) learning_pending: bool,
    worker: Worker,
    last_phase: Phase,
    last_refusal: Option<Refusal>,
    /// `h` asked the arm to home: the end of it is logged once every joint is referenced.
    homing_requested: bool,
    last_bus: BusState,
    next_demo: usize,
    /// The enabling keys down and how the terminal reports them.
    pub(crate) enabling: EnablingKey,
    /// When the enabling key, as the pendant last judged it, became held; `None`: not held.
    enabling_since: Option<Duration>,
    /// The simulated hand holds the tool (taken at the start of teach mode).
    gripped: bool,
    /// The payload input, while it is open (`w`).
    pub(crate) payload_input: Option<PayloadInput>,
    /// The floating tool's motion while no jog key moves the hand.
    pub(crate) drift: DriftMeter,
    /// When a jog key last moved the hand, on the arm's clock.
    last_jog: Option<Duration>,
    last_payload: arm_model::Payload,
}

impl std::fmt::Debug for App {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("App")
            .field("phase", &self.state.phase)
            .field("demos", &self.demos.len())
            .field("recording", &self.recorder.is_some())
            .finish_non_exhaustive()
    }
}

impl App {
    /// A session on `arm` (brought up at once), with jog controls when it is simulated.
    pub fn new(
        arm: Arc<dyn Arm>,
        sim: Option<Box<dyn SimControls>>,
        config: Config,
    ) -> Result<App, SessionError> {
        let learning = config
            .task
            .learning
            .clone()
            .ok_or_else(|| SessionError::NoLearning {
                task: config.task.file.clone(),
            })?;
        std::fs::create_dir_all(&config.session).map_err(|source| SessionError::Io {
            path: config.session.clone(),
            source,
        })?;
        let worker = Worker::spawn(Setup {
            task: config.task.clone(),
            model: config.model.clone(),
            limits: config.limits,
            period: config.period,
        })
        .map_err(|source| SessionError::Io {
            path: PathBuf::from("<planning thread>"),
            source,
        })?;
        let columns = config
            .task
            .space
            .axes()
            .iter()
            .map(|a| a.name.clone())
            .collect();
        let next_demo = next_free_demo(&config.session);
        let state = arm.state();
        let mut app = App {
            demos: config.task.demonstrations.clone(),
            arm,
            sim,
            columns,
            state,
            learning,
            plan: None,
            d_max: 1.0,
            learned_path: None,
            image_grid: None,
            preview: None,
            recorder: None,
            record_clock: None,
            speed: 0.5,
            replans: None,
            paused: false,
            replay_speed: 0.5,
            replay_override: 1.0,
            log: VecDeque::new(),
            help: false,
            quit: false,
            learning_pending: false,
            worker,
            last_phase: state.phase,
            last_refusal: state.last_refusal,
            homing_requested: false,
            last_bus: state.bus,
            next_demo,
            enabling: EnablingKey::new(
                KeyReports::RepeatTiming,
                config.repeat_grace,
                config.teach.enabling_timeout,
            ),
            enabling_since: None,
            gripped: false,
            payload_input: None,
            drift: DriftMeter::default(),
            last_jog: None,
            last_payload: state.payload,
            config,
        };
        app.info(format!(
            "task {} ({}); session folder {}",
            file_name(&app.config.task.file),
            count(app.demos.len(), "demonstration"),
            file_name(&app.config.session)
        ));
        match crate::plane::image_grid(&app.config.task) {
            Ok(grid) => app.image_grid = grid,
            Err(e) => app.log(Level::Warn, format!("cannot draw the image obstacles: {e}")),
        }
        app.recover_leftovers();
        app.request(ArmCommand::BringUp, "bring-up");
        app.tick();
        Ok(app)
    }

    /// Takes the recordings' samples on the driver's recording thread, paced by `clock`,
    /// instead of once per UI tick: the file writes and their periodic `sync_data` leave the
    /// UI thread, and a slow frame costs no sample. For an arm on the wall clock (the binary);
    /// an arm whose time is stepped by its caller is sampled per tick.
    pub fn record_on_thread(&mut self, clock: Arc<dyn Clock>) {
        self.record_clock = Some(clock);
    }

    /// A killed session leaves its recording as `demo-NNN.csv.part`: finish it now (the
    /// driver's `recover`: a torn last line dropped, atomic rename) and say so.
    fn recover_leftovers(&mut self) {
        for result in take::recover_leftovers(&self.config.session) {
            match result {
                Ok(r) => {
                    let torn = if r.dropped_bytes > 0 {
                        format!(
                            ", a torn last line of {} dropped",
                            count(r.dropped_bytes, "byte")
                        )
                    } else {
                        String::new()
                    };
                    self.log(
                        Level::Warn,
                        format!(
                            "recovered {} from a killed session: {}{torn} (o loads it)",
                            file_name(&r.path),
                            count(r.samples, "sample")
                        ),
                    );
                }
                Err(e) => self.log(Level::Warn, format!("cannot recover a recording: {e}")),
            }
        }
        self.next_demo = next_free_demo(&self.config.session);
    }

    /// The UI loop: draw, wait a frame for keys, sample the arm, until quit. The caller owns
    /// the terminal (see [`crate::run`]).
    pub fn run(&mut self, terminal: &mut ratatui::DefaultTerminal) -> std::io::Result<()> {
        while !self.quit {
            self.tick();
            terminal.draw(|frame| frame.render_widget(&*self, frame.area()))?;
            if event::poll(FRAME)? {
                loop {
                    let ev = event::read()?;
                    self.handle_event(&ev);
                    if self.quit || !event::poll(Duration::ZERO)? {
                        break;
                    }
                }
            }
        }
        self.shutdown();
        Ok(())
    }

    /// How the terminal reports keys: [`crate::run`] says so once it has asked the terminal
    /// (the default is [`KeyReports::RepeatTiming`]); logged, and named on the status bar.
    pub fn set_key_reports(&mut self, reports: KeyReports) {
        self.enabling = EnablingKey::new(reports, self.enabling.grace(), self.enabling.gap());
        let text = match reports {
            KeyReports::PressRelease => {
                "keys: press/release events: teach mode floats from the enabling key's press to its release"
                    .to_owned()
            }
            KeyReports::RepeatTiming => format!(
                "keys: repeat-timing (the terminal reports no releases): teach mode floats {} ms \
                 past a first press of the enabling key, then {} ms past each repeat",
                self.enabling.grace().as_millis(),
                self.enabling.gap().as_millis()
            ),
        };
        self.info(text);
    }

    /// How the terminal reports keys, as last set by [`App::set_key_reports`].
    pub fn key_reports(&self) -> KeyReports {
        self.enabling.reports()
    }

    /// Handles one terminal event: a key press or repeat becomes its [`Action`] (see
    /// [`action_for`]); a key release lets go of that enabling key, and a lost focus of every
    /// one (a terminal does not report the release of a key held while it is away); other
    /// events are ignored.
    pub fn handle_event(&mut self, event: &Event) {
        match event {
            Event::FocusLost => {
                self.state = self.arm.state();
                self.enabling.release_all();
                self.sync_enabling();
            }
            Event::Key(key) if key.kind == KeyEventKind::Release => {
                self.state = self.arm.state();
                self.enabling.event(key.code, key.kind, self.state.time);
                self.sync_enabling();
            }
            // Presses go to the payload input while it is open, but for Space (the quick
            // stop); releases above still reach the enabling key.
            Event::Key(key) if self.payload_input.is_some() && key.code != KeyCode::Char(' ') => {
                self.payload_key(key);
            }
            Event::Key(key) => {
                let Some(action) = action_for(key) else {
                    return;
                };
                if self.help && !matches!(action, Action::QuickStop | Action::ToggleHelp) {
                    self.help = false;
                    return;
                }
                self.act(action, Some((key.code, key.kind)));
            }
            _ => {}
        }
    }

    /// Refreshes the arm's enabling while the enabling key counts as held, and releases it
    /// once it does not; outside teach mode it forgets the keys. Also takes hold of the tool
    /// with the simulated hand when teach mode starts and lets go when it ends.
    fn sync_enabling(&mut self) {
        let teaching = matches!(self.state.phase, Phase::Teaching { .. });
        if teaching && !self.gripped && self.sim.is_some() {
            // Wherever a hand was left, it takes hold where the tool is now.
            if let Some(sim) = &mut self.sim {
                sim.grip();
            }
            self.gripped = true;
        } else if !teaching && self.gripped {
            self.release_hand();
        }
        if !teaching {
            self.enabling.release_all();
            self.enabling_since = None;
            return;
        }
        let now = self.state.time;
        let held = self.enabling.update(now);
        match (held, self.enabling_since) {
            (true, _) => {
                self.enabling_since.get_or_insert(now);
                self.request(ArmCommand::RefreshEnabling, "enabling");
            }
            (false, Some(since)) => {
                self.enabling_since = None;
                self.request(ArmCommand::ReleaseEnabling, "enabling");
                self.info(format!(
                    "enabling key let go after {:.2} s ({})",
                    now.saturating_sub(since).as_secs_f64(),
                    self.enabling.reports()
                ));
            }
            (false, None) => {}
        }
    }

    /// Samples the arm, records, logs changes and collects the worker's results. Called once
    /// per frame; never blocks.
    pub fn tick(&mut self) {
        self.state = self.arm.state();
        let state = self.state;
        // The bus first: when it stops the arm, the cause reads before the stop.
        if state.bus != self.last_bus {
            let (level, text) = match state.bus {
                BusState::ErrorActive => (Level::Info, "CAN bus error-active again"),
                BusState::ErrorWarning => (
                    Level::Warn,
                    "CAN bus error-warning: error counters above 96, frames still pass",
                ),
                BusState::ErrorPassive => (
                    Level::Fault,
                    "CAN bus error-passive: a powered arm is stopped; enabling waits for error-active",
                ),
                BusState::BusOff => (Level::Fault, "CAN bus-off"),
            };
            self.log(level, text.to_owned());
            self.last_bus = state.bus;
        }
        if state.phase != self.last_phase {
            match state.phase {
                Phase::QuickStopped { reason } => {
                    self.log(Level::Fault, format!("QUICK STOP: {reason}"));
                }
                p => self.info(format!("arm {p}")),
            }
            let pushed = matches!(self.last_phase, Phase::Tracking)
                && state.phase == Phase::Holding
                && state.track.is_some_and(|t| t.push == TrackPush::Yielded);
            if pushed && let Some(n) = self.replans {
                self.replanned_after_push(n);
            } else if matches!(self.last_phase, Phase::Tracking)
                && let Some(t) = state.track
            {
                if !self.paused {
                    self.replans = None;
                }
                self.info(format!(
                    "replay ended at {:.0} % ({} of {})",
                    t.fraction() * 100.0,
                    t.index + 1,
                    count(t.len, "setpoint")
                ));
            }
            self.last_phase = state.phase;
        }
        if self.homing_requested
            && state.phase == Phase::Disabled
            && state.referenced.iter().all(|&r| r)
        {
            self.homing_requested = false;
            self.log(
                Level::Info,
                "homed: every joint is referenced (e enables)".to_owned(),
            );
        }
        if state.last_refusal != self.last_refusal {
            if let Some(r) = state.last_refusal {
                if r.command == "home" {
                    self.homing_requested = false;
                }
                self.log(Level::Warn, r.to_string());
            }
            self.last_refusal = state.last_refusal;
        }
        if state.payload != self.last_payload {
            self.info(format!(
                "payload in effect: {}",
                crate::payload::describe(&state.payload)
            ));
            self.last_payload = state.payload;
        }
        self.sync_enabling();
        // The drift: the tool's own motion while it floats and no jog moved the hand for a
        // drift window (the simulated hand takes that long to settle on its new point).
        let jogged = self
            .last_jog
            .is_some_and(|t| state.time.saturating_sub(t) < crate::payload::DRIFT_MIN_SPAN);
        let quiet = state.phase == (Phase::Teaching { floating: true }) && !jogged;
        let p = state.tool.translation.vector;
        self.drift.observe(state.time, [p.x, p.y, p.z], quiet);
        if let Some(rec) = &mut self.recorder {
            match rec.tick(&state) {
                Ok(true) => {}
                Ok(false) => {
                    if let Some(rec) = self.recorder.take() {
                        let what = match rec.finish() {
                            Ok(path) => format!("ended early as {}", file_name(&path)),
                            Err(e) => e.to_string(),
                        };
                        self.log(Level::Fault, format!("recording stopped: {what}"));
                    }
                }
                Err(e) => {
                    // The `.part` keeps what was written; the next start recovers it.
                    self.log(Level::Fault, format!("recording stopped: {e}"));
                    self.recorder = None;
                }
            }
        }
        while let Some(outcome) = self.worker.poll() {
            self.collect(outcome);
        }
    }

    fn collect(&mut self, outcome: Outcome) {
        match outcome {
            Outcome::Learned {
                plan,
                demos,
                params,
                path,
            } => {
                self.d_max = plan
                    .d()
                    .data()
                    .iter()
                    .copied()
                    .filter(|d| d.is_finite())
                    .fold(0.0, f64::max)
                    .max(f64::MIN_POSITIVE);
                self.plan = Some(plan);
                self.learned_path = path;
                self.preview = None;
                if self.worker.busy() == 0 {
                    self.learning_pending = false;
                }
                let forgetting = if params.forget < 1.0 {
                    format!(
                        ", forget {:.1}: weights {}",
                        params.forget,
                        weights_text(&params.weights(demos))
                    )
                } else {
                    String::new()
                };
                self.info(format!(
                    "learned from {} (aoi {:.3}, sat {:.2}{forgetting})",
                    count(demos, "demonstration"),
                    params.aoi,
                    params.sat
                ));
            }
            Outcome::Previewed {
                path,
                trajectory,
                replay,
            } => {
                let secs = trajectory.duration().as_secs_f64();
                let len = path.length();
                let file = self.config.session.join("path.csv");
                let mut out = fileio::OutputSet::new([]);
                let written = out
                    .write(&file, |w| path.write_csv(w))
                    .and_then(|()| out.commit());
                if let Err(e) = written {
                    self.log(Level::Warn, e.to_string());
                }
                self.preview = Some(path);
                if replay {
                    self.replay_speed = self.speed;
                    self.replay_override = 1.0;
                    self.paused = false;
                    if self.request(ArmCommand::Track(trajectory), "replay") {
                        self.info(format!(
                            "replay: {len:.3} along the path, {secs:.1} s at {:.0} % speed",
                            self.speed * 100.0
                        ));
                    }
                } else {
                    self.info(format!(
                        "preview: {len:.3} along the path, {secs:.1} s at {:.0} % speed",
                        self.speed * 100.0
                    ));
                }
            }
            Outcome::Failed { job, message } => {
                if job == "learn" && self.worker.busy() == 0 {
                    self.learning_pending = false;
                }
                self.log(Level::Warn, format!("{job} failed: {message}"));
            }
        }
    }

    /// Carry out one action (an enabling or jog key as a press of a key that is not repeating).
    pub fn apply(&mut self, action: Action) {
        self.act(action, None);
    }

    /// Carry out one action; `key` is the key event it came from, for the enabling key.
    fn act(&mut self, action: Action, key: Option<(KeyCode, KeyEventKind)>) {
        // Decide on the arm's latest state, not the one drawn last frame.
        self.state = self.arm.state();
        let key = key.unwrap_or((KeyCode::Null, KeyEventKind::Press));
        match action {
            Action::QuickStop => {
                self.request(ArmCommand::QuickStop, "quick stop");
                self.release_hand();
            }
            Action::Reset => {
                self.request(ArmCommand::FaultReset, "reset");
            }
            Action::ToggleEnable => match self.state.phase {
                Phase::Offline => {
                    self.request(ArmCommand::BringUp, "bring-up");
                }
                Phase::Disabled => {
                    self.request(ArmCommand::Enable, "enable");
                }
                Phase::QuickStopped { .. } => {
                    self.log(
                        Level::Warn,
                        "quick-stopped: clear it with c first".to_owned(),
                    );
                }
                Phase::BringingUp { step: "homing", .. } => {
                    self.log(
                        Level::Warn,
                        "homing in progress: wait for it to end".to_owned(),
                    );
                }
                Phase::BringingUp { .. } => {
                    self.log(Level::Warn, "still bringing the drives up".to_owned());
                }
                Phase::Holding | Phase::Teaching { .. } | Phase::Tracking => {
                    self.request(ArmCommand::Disable, "disable");
                }
            },
            Action::Home => {
                self.homing_requested = self.request(ArmCommand::Home, "home");
            }
            Action::ToggleTeach => match self.state.phase {
                Phase::Teaching { .. } => {
                    self.request(ArmCommand::Hold, "hold");
                    self.release_hand();
                }
                _ => {
                    self.request(ArmCommand::Teach(self.config.teach.clone()), "teach");
                }
            },
            Action::Enabling => {
                let code = if key.0 == KeyCode::Null {
                    KeyCode::Enter
                } else {
                    key.0
                };
                self.enabling(code, key.1);
            }
            Action::Jog(dir) => {
                if self.sim.is_none() {
                    self.log(
                        Level::Warn,
                        "jog keys move the simulated hand; this arm is real".to_owned(),
                    );
                    return;
                }
                if !matches!(self.state.phase, Phase::Teaching { .. }) {
                    // A hand moved while the arm cannot follow would yank it when it floats.
                    self.log(
                        Level::Warn,
                        format!(
                            "jog: the hand moves the arm in teach mode only (t); it is {}",
                            self.state.phase
                        ),
                    );
                    return;
                }
                self.sync_enabling();
                self.last_jog = Some(self.state.time);
                if let Some(sim) = &mut self.sim
                    && let Err(e) = sim.jog(dir.delta(JOG_STEP))
                {
                    self.log(Level::Warn, format!("jog: {e}"));
                }
                // A terminal can repeat only one held key, so in simulation the hand on the arm
                // is also the hand on the enabling switch.
                self.enabling(key.0, key.1);
            }
            Action::ToggleRecord => self.toggle_record(),
            Action::Discard => self.discard(),
            Action::Save => self.save(),
            Action::Load => self.load(),
            Action::Learn => self.learn(),
            Action::Aoi(mm) => {
                let aoi = (self.learning.aoi + f64::from(mm) * 1e-3).max(1e-3);
                self.learning.aoi = aoi;
                self.info(format!("aoi {aoi:.3}"));
                self.relearn();
            }
            Action::Sat(hundredths) => {
                let sat = (self.learning.sat + f64::from(hundredths) * 0.01).clamp(0.05, 1.0);
                self.learning.sat = sat;
                self.info(format!("sat {sat:.2}"));
                self.relearn();
            }
            Action::Forget(tenths) => {
                if self.learning.method == planner::Method::Paper {
                    self.log(
                        Level::Warn,
                        "forget: the paper's learner has no weight per demonstration \
                         (learning.method = \"flow\" has)"
                            .to_owned(),
                    );
                    return;
                }
                let forget = self.learning.forget + f64::from(tenths) * 0.1;
                let forget = ((forget * 10.0).round() / 10.0).clamp(0.1, 1.0);
                self.learning.forget = forget;
                self.info(format!(
                    "forget {forget:.1}: weights {}",
                    weights_text(&self.learning.weights(self.demos.len()))
                ));
                self.relearn();
            }
            Action::Preview => self.preview(false),
            Action::Replay => {
                self.replans = Some(0);
                self.preview(true);
            }
            Action::Speed(pct) => {
                self.speed = (self.speed + f64::from(pct) / 100.0).clamp(0.1, 1.0);
                self.speed = (self.speed * 10.0).round() / 10.0;
                if self.replaying() {
                    self.replay_override = (self.speed / self.replay_speed).min(1.0);
                    if !self.paused {
                        self.request(ArmCommand::SetOverride(self.replay_override), "override");
                    }
                    self.info(format!(
                        "replay override {:.0} % of its timing ({:.0} % speed{})",
                        self.replay_override * 100.0,
                        self.replay_speed * self.replay_override * 100.0,
                        if self.paused { ", on resume" } else { "" }
                    ));
                }
            }
            Action::Payload => {
                self.payload_input = Some(PayloadInput::new(&self.state.payload));
            }
            Action::PauseReplay => self.pause_or_resume(),
            Action::ToggleHelp => self.help = !self.help,
            Action::Quit => self.quit = true,
        }
    }

    /// A key while the payload input is open: it edits, sets or cancels (Space, the quick
    /// stop, never comes here; Ctrl-C still quits).
    fn payload_key(&mut self, key: &KeyEvent) {
        if key.kind == KeyEventKind::Release {
            return;
        }
        if key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL) {
            self.payload_input = None;
            self.act(Action::Quit, None);
            return;
        }
        let Some(input) = &mut self.payload_input else {
            return;
        };
        match input.key(key.code) {
            InputStep::Editing => {}
            InputStep::Cancel => self.payload_input = None,
            InputStep::Invalid(why) => self.log(Level::Warn, format!("payload: {why}")),
            InputStep::Submit(payload) => {
                self.payload_input = None;
                self.state = self.arm.state();
                if self.request(ArmCommand::SetPayload(payload), "payload") {
                    self.info(format!(
                        "payload {} requested",
                        crate::payload::describe(&payload)
                    ));
                }
            }
        }
    }

    /// The simulated hand lets go, so it does not pull against a held or replaying arm.
    fn release_hand(&mut self) {
        if let Some(sim) = &mut self.sim {
            sim.release();
        }
        self.gripped = false;
    }

    /// A press or repeat of an enabling key (`code`: Enter, or a jog key in simulation).
    fn enabling(&mut self, code: KeyCode, kind: KeyEventKind) {
        if matches!(self.state.phase, Phase::Teaching { .. }) {
            self.enabling.event(code, kind, self.state.time);
            self.sync_enabling();
        } else {
            self.log(
                Level::Warn,
                "the enabling key works in teach mode (t)".to_owned(),
            );
        }
    }

    fn toggle_record(&mut self) {
        if let Some(rec) = self.recorder.take() {
            let samples = rec.samples();
            match rec.finish() {
                Ok(path) => match Demonstration::read(&path, &self.config.task.space) {
                    Ok(demo) => {
                        self.info(format!(
                            "recorded {} ({})",
                            file_name(&path),
                            count(samples, "sample")
                        ));
                        self.demos.push(demo);
                    }
                    Err(e) => self.log(
                        Level::Warn,
                        format!("recorded {} but cannot use it: {e}", file_name(&path)),
                    ),
                },
                Err(e) => self.log(Level::Fault, format!("recording lost: {e}")),
            }
            return;
        }
        let name = take::demo_name(self.next_demo);
        match Take::start(
            &self.config.session,
            &name,
            self.config.sample_period,
            &self.arm,
            &self.state,
            self.record_clock.as_ref(),
        ) {
            Ok(rec) => {
                self.next_demo += 1;
                self.info(format!(
                    "recording {} every {} ms",
                    file_name(rec.target()),
                    self.config.sample_period.as_millis()
                ));
                self.recorder = Some(rec);
            }
            Err(e) => {
                // Skip a name taken meanwhile, so the next press tries a fresh one.
                self.next_demo = next_free_demo(&self.config.session);
                self.log(Level::Fault, format!("cannot record: {e}"));
            }
        }
    }

    /// Moves the last demonstration's file into `<session>/discarded/` (a rename, so it is
    /// either still in place or wholly moved) and drops it from the list.
    fn discard(&mut self) {
        if self.recorder.is_some() {
            self.log(
                Level::Warn,
                "recording: stop it (r) before discarding".to_owned(),
            );
            return;
        }
        let from_task = self.config.task.demonstrations.len();
        let Some(demo) = self.demos.last().filter(|_| self.demos.len() > from_task) else {
            self.log(
                Level::Warn,
                "nothing to discard: no demonstration recorded or loaded in this session"
                    .to_owned(),
            );
            return;
        };
        let file = demo.file.clone();
        let name = file_name(&file);
        match take::discard(&self.config.session, &file) {
            Ok(to) => {
                self.demos.pop();
                let relearn = if self.plan.is_some() {
                    "; l relearns without it"
                } else {
                    ""
                };
                self.info(format!(
                    "discarded {name} (moved to discarded/{}); {} left{relearn}",
                    file_name(&to),
                    count(self.demos.len(), "demonstration")
                ));
            }
            Err(e) => self.log(Level::Warn, format!("cannot discard {name}: {e}")),
        }
    }

    fn learn(&mut self) {
        if self.demos.is_empty() {
            self.log(
                Level::Warn,
                "nothing to learn from: record a demonstration (r) first".to_owned(),
            );
            return;
        }
        if self.worker.submit(Job::Learn {
            demos: self.demos.clone(),
            params: self.learning.clone(),
        }) {
            self.learning_pending = true;
            self.info(format!(
                "learning from {}…",
                count(self.demos.len(), "demonstration")
            ));
        } else {
            self.log(Level::Fault, "the planning thread is gone".to_owned());
        }
    }

    fn relearn(&mut self) {
        if !self.demos.is_empty() {
            self.learn();
        }
    }

    /// A replay of this pendant's is streaming.
    fn replaying(&self) -> bool {
        self.replans.is_some() && self.state.phase == Phase::Tracking
    }

    fn pause_or_resume(&mut self) {
        match (self.state.phase, self.paused) {
            (Phase::Tracking, false) if self.replans.is_some() => {
                if self.request(ArmCommand::SetOverride(0.0), "pause") {
                    self.paused = true;
                    self.info("replay paused: the arm stops on its path (b resumes)".to_owned());
                }
            }
            (Phase::Tracking, true) => {
                if self.request(ArmCommand::SetOverride(self.replay_override), "resume") {
                    self.paused = false;
                    self.info(format!(
                        "replay resumed at {:.0} % of its timing",
                        self.replay_override * 100.0
                    ));
                }
            }
            (Phase::Holding, true) if self.replans.is_some() => {
                // Left for teach while paused: the arm may be anywhere now.
                self.paused = false;
                self.info("replay resumed: re-planned from where the arm is".to_owned());
                self.preview(true);
            }
            (phase, true) => self.log(
                Level::Warn,
                format!("resume needs the arm holding (t off) or the paused replay; it is {phase}"),
            ),
            (_, false) => self.log(Level::Warn, "no replay to pause".to_owned()),
        }
    }

    /// Reactive replay: the arm gave way to a push and holds where it was left; plan again
    /// from there (a new descent of D) and go on, at most [`planner::reactive::MAX_REPLANS`]
    /// times in one replay.
    fn replanned_after_push(&mut self, done: usize) {
        let t = self.state.track;
        let at = t.map_or(0.0, |t| t.fraction() * 100.0);
        if done >= planner::reactive::MAX_REPLANS {
            self.replans = None;
            self.log(
                Level::Warn,
                format!("replay pushed off its path {done} times: it stops here, holding"),
            );
            return;
        }
        self.replans = Some(done + 1);
        self.info(format!(
            "replay pushed off its path at {at:.0} %: re-plan {} from here",
            done + 1
        ));
        self.preview(true);
    }

    fn preview(&mut self, replay: bool) {
        if replay && !matches!(self.state.phase, Phase::Holding) {
            self.log(
                Level::Warn,
                format!(
                    "replay needs the arm holding (e, then t off); it is {}",
                    self.state.phase
                ),
            );
            return;
        }
        if !self.worker.submit(Job::Preview {
            start: self.state.position,
            speed: self.speed,
            replay,
        }) {
            self.log(Level::Fault, "the planning thread is gone".to_owned());
        }
    }

    fn save(&mut self) {
        let path = self.config.session.join("task.toml");
        match self.config.save_task(&path, &self.demos, &self.learning) {
            Ok(()) => self.info(format!(
                "saved {} with {}",
                file_name(&path),
                count(self.demos.len(), "demonstration")
            )),
            // An output error names the file already.
            Err(planner::TaskEditError::Output(e)) => self.log(Level::Fault, e.to_string()),
            Err(e) => self.log(Level::Fault, format!("cannot save {}: {e}", path.display())),
        }
    }

    fn load(&mut self) {
        let mut files: Vec<PathBuf> = match std::fs::read_dir(&self.config.session) {
            Ok(dir) => dir
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().is_some_and(|x| x == "csv") && file_name(p).starts_with("demo-")
                })
                .collect(),
            Err(e) => {
                self.log(
                    Level::Warn,
                    format!("cannot read {}: {e}", self.config.session.display()),
                );
                return;
            }
        };
        files.sort();
        let mut demos = self.config.task.demonstrations.clone();
        // A session started from its own saved task.toml lists the very files the folder
        // holds: each file counts once, however it is named (relative, via a symlink).
        let canonical = |p: &FsPath| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
        let known: HashSet<PathBuf> = demos.iter().map(|d| canonical(&d.file)).collect();
        files.retain(|f| !known.contains(&canonical(f)));
        for f in &files {
            match Demonstration::read(f, &self.config.task.space) {
                Ok(d) => demos.push(d),
                Err(e) => self.log(Level::Warn, format!("skipped {e}")),
            }
        }
        self.info(format!(
            "loaded {} ({} from the task, {} from {})",
            count(demos.len(), "demonstration"),
            self.config.task.demonstrations.len(),
            demos.len() - self.config.task.demonstrations.len(),
            file_name(&self.config.session)
        ));
        self.demos = demos;
    }

    /// Finishes the recording and leaves the arm holding (not floating, not streaming).
    pub fn shutdown(&mut self) {
        if self.recorder.is_some() {
            self.toggle_record();
        }
        if matches!(self.state.phase, Phase::Teaching { .. } | Phase::Tracking) {
            self.request(ArmCommand::Hold, "hold");
        }
        if let Some(sim) = &mut self.sim {
            sim.release();
        }
    }

    /// Queue a request; a refusal to queue it is logged. True when it was queued.
    fn request(&mut self, command: ArmCommand, what: &str) -> bool {
        match self.arm.request(command) {
            Ok(_) => true,
            Err(e) => {
                self.log(Level::Fault, format!("{what}: {e}"));
                false
            }
        }
    }

    fn info(&mut self, text: String) {
        self.log(Level::Info, text);
    }

    fn log(&mut self, level: Level, text: String) {
        if self.log.len() == LOG_LINES {
            self.log.pop_front();
        }
        self.log.push_back(LogLine {
            at: self.state.time,
            level,
            text,
        });
    }

    // Read access for the binary, tests and the renderer.

    /// The arm's state as of the last [`App::tick`] or action.
    pub fn state(&self) -> &ArmState {
        &self.state
    }
    /// The demonstrations learning uses: the task file's, then those recorded or loaded in
    /// this session, in that order.
    pub fn demonstrations(&self) -> &[Demonstration] {
        &self.demos
    }
    /// The current area of influence and saturation (the task's, as changed with `[` `]`
    /// `{` `}`).
    pub fn learning(&self) -> &LearningParams {
        &self.learning
    }
    /// The plan of the last successful learn, if any.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_deref()
    }
    /// The path of the last preview or replay, in the task's planning space; cleared by a new
    /// learn.
    pub fn preview_path(&self) -> Option<&Path> {
        self.preview.as_ref()
    }
    /// The speed override for previews and replays, 0.1 to 1.0 (starts at 0.5).
    pub fn speed(&self) -> f64 {
        self.speed
    }
    /// Whether a demonstration is being recorded.
    pub fn is_recording(&self) -> bool {
        self.recorder.is_some()
    }
    /// Whether quit was asked for; [`App::run`] returns once it is.
    pub fn should_quit(&self) -> bool {
        self.quit
    }
    /// Whether the key overlay is shown.
    pub fn help_shown(&self) -> bool {
        self.help
    }
    /// The payload input's text while it is open (`w`).
    pub fn payload_input(&self) -> Option<&str> {
        self.payload_input.as_ref().map(PayloadInput::text)
    }
    /// The floating tool's drift while no jog key moves the hand, once measured.
    pub fn drift(&self) -> Option<crate::payload::Drift> {
        self.drift.drift()
    }
    /// The event log, oldest first; the last 200 lines are kept.
    pub fn log_lines(&self) -> impl Iterator<Item = &LogLine> {
        self.log.iter()
    }

    /// Jobs sent to the planning worker whose results have not arrived.
    pub fn planning(&self) -> usize {
        self.worker.busy()
    }

    /// Waits (up to `timeout`) for every planning job to finish and collects the results.
    /// For tests and scripted use; the UI loop never calls it.
    pub fn settle(&mut self, timeout: Duration) -> bool {
        while self.worker.busy() > 0 {
            match self.worker.wait(timeout) {
                Some(o) => self.collect(o),
                None => return false,
            }
        }
        self.tick();
        true
    }
}

/// `n` and `noun`, plural unless `n` is 1: "1 demonstration", "2 demonstrations".
pub(crate) fn count<N: std::fmt::Display + PartialEq + From<u8>>(n: N, noun: &str) -> String {
    if n == N::from(1) {
        format!("{n} {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// Demonstration weights, oldest first, as the screen shows them: two decimals each, the
/// forgotten ones (below [`planner::task::FORGOTTEN`]) as `-`, and at most the newest eight
/// after an ellipsis.
pub(crate) fn weights_text(weights: &[f64]) -> String {
    const SHOWN: usize = 8;
    let skip = weights.len().saturating_sub(SHOWN);
    let mut parts: Vec<String> = weights[skip..]
        .iter()
        .map(|&w| {
            if w < planner::task::FORGOTTEN {
                "-".to_owned()
            } else {
                format!("{w:.2}")
            }
        })
        .collect();
    if skip > 0 {
        parts.insert(0, "…".to_owned());
    }
    parts.join(" ")
}

fn file_name(p: &FsPath) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn next_free_demo(dir: &FsPath) -> usize {
    (1..10_000)
        .find(|k| {
            let name = take::demo_name(*k);
            !dir.join(format!("{name}.csv")).exists()
                && !dir.join(format!("{name}.csv.part")).exists()
        })
        .unwrap_or(10_000)
}
