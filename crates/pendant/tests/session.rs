//! The pendant's state and screens, driven key by key against the driver's `FakeArm`.
//!
//! The fake's time moves only when a test steps it, so every screen is deterministic; planning
//! runs on the real worker thread and tests wait for it with `App::settle`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use arm_interface::{Arm, ArmCommand, BusState, FakeArm, Phase, StopReason};
use arm_model::{ArmModel, IkOptions, IkTarget, Joints};
use crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use pendant::{Action, App, Config, JogError, SimControls};
use ratatui::Terminal;
use ratatui::backend::TestBackend;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
const DT: Duration = Duration::from_millis(4);

/// The default task on a 1 cm grid (50 x 50 cells) so learning takes milliseconds.
fn config(session: &Path) -> Config {
    let task = PathBuf::from(ROOT).join("config/tasks/default.toml");
    let arm = PathBuf::from(ROOT).join("config/arm/manfred.toml");
    let mut c = Config::load(&task, &arm, session).unwrap();
    let text = c.task_text.replace("cell = 0.002", "cell = 0.01");
    c.task = planner::Task::parse(&text, Path::new("default.toml"), Path::new(".")).unwrap();
    c.task_text = text;
    c
}

/// A hand for the fake: each jog moves the tool `delta` over the next 0.1 s (IK to the
/// displaced target, as a joint velocity).
struct Hand {
    arm: Arc<FakeArm>,
    model: ArmModel,
    jogs: Arc<Mutex<Vec<[f64; 3]>>>,
}

impl SimControls for Hand {
    fn grip(&mut self) {
        self.arm.set_hand_velocity(Joints::zeros());
    }
    fn jog(&mut self, delta: [f64; 3]) -> Result<(), JogError> {
        self.jogs.lock().unwrap().push(delta);
        let s = self.arm.state();
        let p = s.tool.translation.vector + nalgebra::Vector3::new(delta[0], delta[1], delta[2]);
        let mut target = IkTarget::pose(s.tool);
        target.pose.translation.vector = p;
        let q = self
            .model
            .inverse_kinematics(&target, &s.position, &IkOptions::default())
            .map_err(|e| JogError(e.to_string()))?;
        self.arm.set_hand_velocity((q - s.position) / 0.1);
        Ok(())
    }
    fn release(&mut self) {
        self.arm.set_hand_velocity(Joints::zeros());
    }
}

struct Rig {
    app: App,
    arm: Arc<FakeArm>,
    jogs: Arc<Mutex<Vec<[f64; 3]>>>,
    session: PathBuf,
    _dir: tempfile::TempDir,
}

fn rig() -> Rig {
    rig_with(|_| {})
}

/// A rig whose session folder `prepare` has filled before the pendant starts.
fn rig_with(prepare: impl FnOnce(&Path)) -> Rig {
    rig_on(prepare, config)
}

/// A rig on the task file `task` as it is.
fn rig_for(task: &Path) -> Rig {
    let arm = PathBuf::from(ROOT).join("config/arm/manfred.toml");
    rig_on(|_| {}, |session| Config::load(task, &arm, session).unwrap())
}

fn rig_on(prepare: impl FnOnce(&Path), config: impl FnOnce(&Path) -> Config) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    std::fs::create_dir_all(&session).unwrap();
    prepare(&session);
    let config = config(&session);
    let home =
        Joints::from_column_slice(&[0.0, -1.2, 1.5, -1.9, -std::f64::consts::FRAC_PI_2, 0.0]);
    let arm = Arc::new(FakeArm::new(config.model.clone(), home));
    let jogs = Arc::new(Mutex::new(Vec::new()));
    let hand = Hand {
        arm: arm.clone(),
        model: config.model.clone(),
        jogs: jogs.clone(),
    };
    let app = App::new(arm.clone(), Some(Box::new(hand)), config).unwrap();
    Rig {
        app,
        arm,
        jogs,
        session,
        _dir: dir,
    }
}

impl Rig {
    fn key(&mut self, code: KeyCode) {
        let ev = Event::Key(KeyEvent::new(code, KeyModifiers::NONE));
        self.app.handle_event(&ev);
        self.app.tick();
    }
    fn ch(&mut self, c: char) {
        self.key(KeyCode::Char(c));
    }
    /// Advance the fake by `n` cycles, ticking the app each cycle (as the UI loop would).
    fn run(&mut self, n: usize) {
        for _ in 0..n {
            self.arm.step(DT);
            self.app.tick();
        }
    }
    fn screen(&self, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| f.render_widget(&self.app, f.area())).unwrap();
        t.backend().to_string()
    }
    fn log(&self) -> String {
        self.app
            .log_lines()
            .map(|l| l.text.clone())
            .collect::<Vec<_>>()
            .join("\n")
    }
    /// Teach: enable, teach mode, then jog `steps` times in `dir`, each jog followed by 0.1 s.
    fn teach_and_jog(&mut self, dir: KeyCode, steps: usize) {
        for _ in 0..steps {
            self.key(dir);
            self.run(25);
        }
        self.arm.set_hand_velocity(Joints::zeros());
    }
    fn x_z(&self) -> (f64, f64) {
        let p = self.app.state().tool.translation.vector;
        (p.x, p.z)
    }
}

#[test]
fn startup_screen() {
    let r = rig();
    assert_eq!(r.app.state().phase, Phase::Disabled, "brought up at start");
    insta::assert_snapshot!("startup", r.screen(140, 40));
}

#[test]
fn quick_stop_works_from_every_state_and_needs_a_reset() {
    let mut r = rig();
    r.ch('e');
    assert_eq!(r.app.state().phase, Phase::Holding);
    r.ch('t');
    r.key(KeyCode::Enter);
    r.ch('?');
    assert!(r.app.help_shown());
    r.ch(' ');
    assert!(
        matches!(r.app.state().phase, Phase::QuickStopped { .. }),
        "the help overlay must not swallow the stop key"
    );
    assert!(
        r.log().contains("QUICK STOP: requested by the operator"),
        "{}",
        r.log()
    );
    r.ch('?');
    r.ch('e');
    assert!(matches!(r.app.state().phase, Phase::QuickStopped { .. }));
    assert!(r.log().contains("clear it with c first"));
    insta::assert_snapshot!("quick_stopped", r.screen(140, 40));
    r.ch('c');
    assert_eq!(r.app.state().phase, Phase::Disabled);
    assert_eq!(
        r.arm
            .requests()
            .iter()
            .filter(|c| **c == ArmCommand::QuickStop)
            .count(),
        1
    );
}

#[test]
fn the_bus_state_shows_when_not_error_active_and_passive_stops_the_arm() {
    let status = |r: &Rig| r.screen(140, 40).lines().next().unwrap().to_owned();
    let mut r = rig();
    r.ch('e');
    assert_eq!(r.app.state().phase, Phase::Holding);
    assert!(!status(&r).contains("CAN"), "{}", status(&r));
    r.arm.set_bus_state(BusState::ErrorWarning);
    r.run(1);
    assert_eq!(
        r.app.state().phase,
        Phase::Holding,
        "a warning stops nothing"
    );
    assert!(
        status(&r).contains("holding   CAN bus error-warning"),
        "{}",
        status(&r)
    );
    assert!(r.log().contains("CAN bus error-warning"), "{}", r.log());
    insta::assert_snapshot!("bus_warning", r.screen(140, 40));

    r.arm.set_bus_state(BusState::ErrorPassive);
    r.run(1);
    assert_eq!(
        r.app.state().phase,
        Phase::QuickStopped {
            reason: StopReason::BusErrorPassive
        }
    );
    assert!(
        r.log().contains(
            "QUICK STOP: CAN bus error-passive: errors go unsignalled, frames may be lost"
        ),
        "{}",
        r.log()
    );
    insta::assert_snapshot!("bus_passive", r.screen(140, 40));
    // Cleared, the enable key names the bus state; once error-active it enables again.
    r.ch('c');
    assert_eq!(r.app.state().phase, Phase::Disabled);
    assert!(
        status(&r).contains("CAN bus error-passive"),
        "{}",
        status(&r)
    );
    r.ch('e');
    assert_eq!(r.app.state().phase, Phase::Disabled);
    assert!(
        r.log()
            .contains("enable: cannot enable while the CAN bus is error-passive"),
        "{}",
        r.log()
    );
    r.arm.set_bus_state(BusState::ErrorActive);
    r.run(1);
    assert!(!status(&r).contains("CAN"), "{}", status(&r));
    assert!(
        r.log().contains("CAN bus error-active again"),
        "{}",
        r.log()
    );
    r.ch('e');
    assert_eq!(r.app.state().phase, Phase::Holding);
}

#[test]
fn teach_floats_only_while_the_enabling_key_repeats() {
    let mut r = rig();
    r.ch('e');
    r.ch('t');
    assert_eq!(r.app.state().phase, Phase::Teaching { floating: false });
    r.arm.set_hand_velocity(Joints::from_element(0.05));
    let q0 = r.app.state().position;
    r.run(10);
    assert_eq!(r.app.state().position, q0, "moved without the enabling key");
    // Key repeat every 40 ms for 0.4 s: floats throughout.
    for _ in 0..10 {
        r.key(KeyCode::Enter);
        r.run(10);
        assert_eq!(r.app.state().phase, Phase::Teaching { floating: true });
    }
    let moved = r.app.state().position[0] - q0[0];
    assert!((moved - 0.05 * 0.4).abs() < 1e-9, "moved {moved}");
    insta::assert_snapshot!("teaching", r.screen(140, 40));
    // Released: the driver's timeout (200 ms from the arm config) makes it hold.
    r.run(60);
    assert_eq!(r.app.state().phase, Phase::Teaching { floating: false });
    let q1 = r.app.state().position;
    r.run(20);
    assert_eq!(r.app.state().position, q1);
    r.ch('t');
    assert_eq!(r.app.state().phase, Phase::Holding);
}

/// Steps the fake `ms` milliseconds, sending Enter (as `kind`) at each of `keys` (ms), and
/// returns whether the arm floated after each step.
fn enter_at(r: &mut Rig, ms: u64, keys: &[u64], kind: KeyEventKind) -> Vec<(u64, bool)> {
    let t0 = r.app.state().time;
    let mut keys = keys.iter().copied().peekable();
    let mut floating = Vec::new();
    loop {
        let t = (r.app.state().time - t0).as_millis() as u64;
        if t >= ms {
            return floating;
        }
        while keys.next_if(|k| *k <= t).is_some() {
            let ev = KeyEvent::new_with_kind(KeyCode::Enter, KeyModifiers::NONE, kind);
            r.app.handle_event(&Event::Key(ev));
        }
        r.run(1);
        floating.push((
            t + 4,
            r.app.state().phase == Phase::Teaching { floating: true },
        ));
    }
}

#[test]
fn a_held_enter_floats_through_the_terminals_repeat_delay_without_releases() {
    let mut r = rig();
    r.ch('e');
    r.ch('t');
    assert_eq!(r.app.key_reports(), pendant::KeyReports::RepeatTiming);
    // A terminal without key releases: a press, then repeats from 600 ms (above the 200 ms
    // enabling timeout) at 30 Hz for a second, all reported as presses.
    let mut keys = vec![0];
    keys.extend((0..30).map(|i| 600 + i * 1000 / 30));
    let last = *keys.last().unwrap();
    let floating = enter_at(&mut r, 2000, &keys, KeyEventKind::Press);
    let first_hold = floating.iter().find(|(_, f)| !f).map(|(t, _)| *t);
    assert!(
        floating.iter().filter(|(t, _)| *t <= last).all(|(_, f)| *f),
        "held in between: {floating:?}"
    );
    // Let go: the hold comes the teach timeout (200 ms) past the last repeat, within a cycle.
    let hold = first_hold.unwrap() - last;
    // (Keys go on the 4 ms grid of the steps; then a UI tick and a control cycle.)
    assert!(
        (200..=212).contains(&hold),
        "held {hold} ms after the last repeat"
    );
    assert!(
        r.log()
            .contains("enabling key let go after 1.77 s (repeat-timing)"),
        "{}",
        r.log()
    );
    let screen = r.screen(140, 40);
    assert!(screen.contains("[repeat-timing]"), "{screen}");
}

#[test]
fn with_key_releases_the_arm_floats_from_press_to_release() {
    let mut r = rig();
    r.app.set_key_reports(pendant::KeyReports::PressRelease);
    r.ch('e');
    r.ch('t');
    // Pressed, no repeats at all (a terminal whose auto-repeat is off): floats throughout.
    let floating = enter_at(&mut r, 1500, &[0], KeyEventKind::Press);
    assert!(floating.iter().all(|(_, f)| *f), "{floating:?}");
    assert!(r.screen(140, 40).contains("enabling: HELD [press/release]"));
    // Released: holding at the next cycle.
    let q = r.app.state().position;
    enter_at(&mut r, 4, &[0], KeyEventKind::Release);
    assert_eq!(r.app.state().phase, Phase::Teaching { floating: false });
    assert!(r.arm.requests().contains(&ArmCommand::ReleaseEnabling));
    r.arm.set_hand_velocity(Joints::from_element(0.05));
    r.run(10);
    assert_eq!(r.app.state().position, q, "moved after the release");
    assert!(r.log().contains("(press/release)"), "{}", r.log());
}

#[test]
fn jog_keys_outside_teach_mode_do_nothing_and_say_why() {
    let mut r = rig();
    r.key(KeyCode::Left);
    r.ch('e');
    r.key(KeyCode::Right);
    assert!(r.jogs.lock().unwrap().is_empty(), "the hand moved");
    assert!(
        r.log()
            .contains("jog: the hand moves the arm in teach mode only (t); it is holding"),
        "{}",
        r.log()
    );
    r.ch('t');
    r.key(KeyCode::Right);
    assert_eq!(r.jogs.lock().unwrap().len(), 1);
}

#[test]
fn discard_moves_the_last_recording_aside() {
    let mut r = rig();
    r.ch('x');
    assert!(r.log().contains("nothing to discard"), "{}", r.log());
    r.ch('e');
    r.ch('t');
    for _ in 0..2 {
        r.ch('r');
        r.run(10);
        r.ch('r');
    }
    assert_eq!(r.app.demonstrations().len(), 2);
    r.ch('s');
    assert!(
        r.log().contains("saved task.toml with 2 demonstrations"),
        "{}",
        r.log()
    );
    r.ch('x');
    assert!(
        r.log().contains(
            "discarded demo-002.csv (moved to discarded/demo-002.csv); 1 demonstration left"
        ),
        "{}",
        r.log()
    );
    assert!(!r.session.join("demo-002.csv").exists());
    assert!(r.session.join("discarded/demo-002.csv").exists());
    assert_eq!(r.app.demonstrations().len(), 1);
    // The next recording takes a new name; discarded again, it keeps both files aside.
    r.ch('r');
    r.run(10);
    r.ch('r');
    assert!(r.log().contains("recorded demo-003.csv"), "{}", r.log());
    r.ch('x');
    r.ch('x');
    assert!(r.log().contains("discarded demo-001.csv"), "{}", r.log());
    assert!(r.log().contains("0 demonstrations left"), "{}", r.log());
    r.ch('x');
    assert_eq!(r.app.demonstrations().len(), 0);
    assert!(
        r.log()
            .ends_with("nothing to discard: no demonstration recorded or loaded in this session"),
        "{}",
        r.log()
    );
    let mut aside: Vec<String> = std::fs::read_dir(r.session.join("discarded"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    aside.sort();
    assert_eq!(aside, ["demo-001.csv", "demo-002.csv", "demo-003.csv"]);
    // Reloading the session finds none of them.
    r.ch('o');
    assert!(r.log().contains("loaded 0 demonstrations"), "{}", r.log());
}

#[test]
fn a_demonstration_of_the_task_is_never_discarded() {
    let task = PathBuf::from(ROOT).join("config/tasks/box3d.toml");
    let mut r = rig_for(&task);
    assert_eq!(r.app.demonstrations().len(), 2);
    r.ch('x');
    assert_eq!(r.app.demonstrations().len(), 2);
    assert!(
        PathBuf::from(ROOT)
            .join("config/tasks/demos/box3d-2.csv")
            .exists()
    );
    assert!(r.log().contains("nothing to discard"), "{}", r.log());
}

#[test]
fn enabling_outside_teach_mode_is_refused_and_logged() {
    let mut r = rig();
    r.key(KeyCode::Enter);
    assert!(r.log().contains("the enabling key works in teach mode"));
    assert!(!r.arm.requests().contains(&ArmCommand::RefreshEnabling));
}

/// Teach a demonstration with the jog keys, record it, and check the CSV.
fn record_demo(r: &mut Rig) -> PathBuf {
    r.ch('e');
    r.ch('t');
    // The fake starts at (0.626, 0.290), right of the box. Go left of it, not recorded, then
    // record a pass over the box (top at 0.22 + 0.02 robot radius) and down to the goal.
    r.teach_and_jog(KeyCode::Left, 50);
    r.ch('r');
    assert!(r.app.is_recording());
    r.teach_and_jog(KeyCode::Right, 48);
    r.teach_and_jog(KeyCode::Down, 42);
    r.ch('r');
    assert!(!r.app.is_recording());
    r.session.join("demo-001.csv")
}

#[test]
fn jog_record_and_the_csv_on_disk() {
    let mut r = rig();
    let (x0, z0) = r.x_z();
    let file = record_demo(&mut r);
    let (x1, z1) = r.x_z();
    assert!((x1 - x0 + 2.0 * 0.005).abs() < 2e-3, "x moved {}", x1 - x0);
    assert!((z1 - z0 + 42.0 * 0.005).abs() < 2e-3, "z moved {}", z1 - z0);
    assert_eq!(r.jogs.lock().unwrap().len(), 140);
    let text = std::fs::read_to_string(&file).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    // 90 jogs x 0.1 s at 20 ms: 450 samples (+1 for the first at t = 0).
    assert!((449..=452).contains(&rows.len()), "{} rows", rows.len());
    for pair in rows.windows(2) {
        assert!(
            (pair[1][0] - pair[0][0] - 0.02).abs() < 1e-6,
            "period {:?}",
            pair
        );
    }
    let last = rows.last().unwrap();
    assert!((last[7] - x1).abs() < 1e-3 && (last[9] - z1).abs() < 1e-3);
    assert!(!file.with_extension("csv.part").exists());
    assert_eq!(r.app.demonstrations().len(), 1, "{}", r.log());
    assert!(r.log().contains("recorded demo-001.csv"));
}

#[test]
fn learn_shows_the_map_and_aoi_relearns() {
    let mut r = rig();
    record_demo(&mut r);
    r.ch('l');
    assert!(r.app.settle(Duration::from_secs(60)));
    let plan = r.app.plan().expect("learned");
    let d0: f64 = plan.d().data().iter().filter(|d| d.is_finite()).sum();
    assert!(
        r.log()
            .contains("learned from 1 demonstration (aoi 0.035, sat 0.50)"),
        "{}",
        r.log()
    );
    insta::assert_snapshot!("learned", r.screen(140, 40));
    r.ch(']');
    assert!((r.app.learning().aoi - 0.040).abs() < 1e-12);
    assert!(r.app.settle(Duration::from_secs(60)));
    let d1: f64 = r
        .app
        .plan()
        .unwrap()
        .d()
        .data()
        .iter()
        .filter(|d| d.is_finite())
        .sum();
    assert!((d1 - d0).abs() > 1e-6, "a wider aoi must change D");
    assert!(r.log().contains("aoi 0.040"));
    r.ch('{');
    assert!((r.app.learning().sat - 0.45).abs() < 1e-12);
    assert!(r.app.settle(Duration::from_secs(60)));
    assert!(r.log().contains("(aoi 0.040, sat 0.45)"), "{}", r.log());
}

#[test]
fn forgetting_weighs_older_demonstrations_down_and_shows_the_weights() {
    let mut r = rig();
    let first = record_demo(&mut r);
    // A second demonstration of the session, as if recorded later.
    std::fs::copy(&first, r.session.join("demo-002.csv")).unwrap();
    r.ch('o');
    assert_eq!(r.app.demonstrations().len(), 2, "{}", r.log());
    assert!(
        !r.screen(140, 40).contains("forget"),
        "no forgetting by default"
    );
    for _ in 0..5 {
        r.ch('(');
    }
    assert!((r.app.learning().forget - 0.5).abs() < 1e-12);
    assert!(
        r.log().contains("forget 0.5: weights 0.50 1.00"),
        "{}",
        r.log()
    );
    assert!(r.app.settle(Duration::from_secs(60)));
    assert!(
        r.log().contains(
            "learned from 2 demonstrations (aoi 0.035, sat 0.50, forget 0.5: weights 0.50 1.00)"
        ),
        "{}",
        r.log()
    );
    let screen = r.screen(140, 40);
    assert!(screen.contains("forget 0.5"), "{screen}");
    assert!(
        screen.contains("demo weights, oldest first: 0.50 1.00"),
        "{screen}"
    );
    // Kept in 0.1 to 1.
    for _ in 0..9 {
        r.ch('(');
    }
    assert!((r.app.learning().forget - 0.1).abs() < 1e-12);
    for _ in 0..4 {
        r.ch(')');
    }
    assert!(r.app.settle(Duration::from_secs(60)));
    // Saved with the task, and the planner reads it back.
    r.ch('s');
    let task = planner::Task::load(&r.session.join("task.toml")).unwrap();
    assert!((task.learning.as_ref().unwrap().forget - 0.5).abs() < 1e-12);
}

#[test]
fn learning_without_demonstrations_says_so() {
    let mut r = rig();
    r.ch('l');
    assert_eq!(r.app.planning(), 0);
    assert!(r.log().contains("record a demonstration (r) first"));
    r.ch('p');
    assert!(r.app.settle(Duration::from_secs(10)));
    assert!(
        r.log().contains("preview failed: nothing learned yet"),
        "{}",
        r.log()
    );
}

#[test]
fn replay_from_another_pose_reaches_the_goal() {
    let mut r = rig();
    record_demo(&mut r);
    r.ch('l');
    assert!(r.app.settle(Duration::from_secs(60)));
    // Another pose: up, then left to just right of the box's top (0.466, 0.28).
    r.teach_and_jog(KeyCode::Up, 40);
    r.teach_and_jog(KeyCode::Left, 30);
    r.ch('t');
    assert_eq!(r.app.state().phase, Phase::Holding);
    let start = r.app.state().position;
    r.ch('p');
    assert!(r.app.settle(Duration::from_secs(60)));
    let preview = r.app.preview_path().expect("previewed").clone();
    let goal = [0.62, 0.08];
    let end = preview.last().unwrap();
    assert!(
        planner::path::distance(end, &goal) <= 0.0021,
        "ends at {end:?}"
    );
    r.ch('-');
    assert!((r.app.speed() - 0.4).abs() < 1e-12);
    r.ch('g');
    assert!(r.app.settle(Duration::from_secs(60)));
    assert_eq!(r.app.state().phase, Phase::Tracking, "{}", r.log());
    let Some(ArmCommand::Track(traj)) = r.arm.requests().last().cloned() else {
        panic!("no track request: {:?}", r.arm.requests().last())
    };
    assert_eq!(
        traj.first().position,
        start,
        "starts exactly at the current pose"
    );
    assert_eq!(traj.period(), Duration::from_millis(4));
    r.run(traj.len() / 2);
    insta::assert_snapshot!("replaying", r.screen(140, 40));
    r.run(traj.len());
    assert_eq!(r.app.state().phase, Phase::Holding);
    let (x, z) = r.x_z();
    assert!(
        ((x - goal[0]).powi(2) + (z - goal[1]).powi(2)).sqrt() < 0.003,
        "ended at {x}, {z}"
    );
    assert!(r.log().contains("replay ended at 100 %"), "{}", r.log());
}

#[test]
fn replay_needs_a_holding_arm() {
    let mut r = rig();
    r.ch('g');
    assert!(r.log().contains("replay needs the arm holding"));
    assert_eq!(r.app.planning(), 0);
}

#[test]
fn save_writes_a_task_the_planner_loads_and_load_reads_the_session() {
    let mut r = rig();
    record_demo(&mut r);
    r.ch(']');
    r.ch('s');
    let saved = r.session.join("task.toml");
    let task = planner::Task::load(&saved).unwrap();
    assert_eq!(task.demonstrations.len(), 1);
    assert_eq!(task.demonstrations[0].file, r.session.join("demo-001.csv"));
    assert!((task.learning.as_ref().unwrap().aoi - 0.04).abs() < 1e-12);
    assert!(
        std::fs::read_to_string(&saved)
            .unwrap()
            .contains("# The teach pendant's default task")
    );
    r.ch('o');
    assert_eq!(
        r.app.demonstrations().len(),
        1,
        "reload finds the one recording"
    );
    assert!(
        r.log()
            .contains("loaded 1 demonstration (0 from the task, 1 from session)"),
        "{}",
        r.log()
    );
}

#[test]
fn load_in_a_session_started_from_its_own_saved_task_counts_each_demonstration_once() {
    let mut first = rig();
    record_demo(&mut first);
    first.ch('s');
    let saved = first.session.join("task.toml");
    // The next session: the saved task, in the same folder (which holds demo-001.csv too).
    let arm = PathBuf::from(ROOT).join("config/arm/manfred.toml");
    let folder = first.session.clone();
    let mut again = rig_on(|_| {}, |_| Config::load(&saved, &arm, &folder).unwrap());
    again.ch('o');
    assert_eq!(again.app.demonstrations().len(), 1, "{}", again.log());
    assert_eq!(
        again.app.demonstrations()[0].file,
        first.session.join("demo-001.csv")
    );
    assert!(
        again
            .log()
            .contains("loaded 1 demonstration (1 from the task, 0 from session)"),
        "{}",
        again.log()
    );
}

#[test]
fn quit_finalises_the_recording_and_leaves_the_arm_holding() {
    let mut r = rig();
    r.ch('e');
    r.ch('t');
    r.ch('r');
    r.run(30);
    r.ch('q');
    assert!(r.app.should_quit());
    r.app.shutdown();
    assert!(!r.app.is_recording());
    assert!(r.session.join("demo-001.csv").exists());
    assert_eq!(r.arm.requests().last(), Some(&ArmCommand::Hold));
}

#[test]
fn help_overlay_lists_the_keys_and_any_key_closes_it() {
    let mut r = rig();
    r.ch('?');
    let screen = r.screen(140, 40);
    insta::assert_snapshot!("help", screen);
    r.ch('e');
    assert!(!r.app.help_shown());
    assert_eq!(
        r.app.state().phase,
        Phase::Disabled,
        "the closing key is not acted on"
    );
}

#[test]
fn key_release_events_do_nothing() {
    let mut ev = KeyEvent::new(KeyCode::Char(' '), KeyModifiers::NONE);
    ev.kind = KeyEventKind::Release;
    assert_eq!(pendant::action_for(&ev), None);
    ev.kind = KeyEventKind::Repeat;
    assert_eq!(pendant::action_for(&ev), Some(Action::QuickStop));
    let ctrl_c = KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL);
    assert_eq!(pendant::action_for(&ctrl_c), Some(Action::Quit));
}

#[test]
fn the_heat_map_colours_d_and_greys_the_obstacles() {
    let mut r = rig();
    record_demo(&mut r);
    r.ch('l');
    assert!(r.app.settle(Duration::from_secs(60)));
    let mut t = Terminal::new(TestBackend::new(140, 40)).unwrap();
    t.draw(|f| f.render_widget(&r.app, f.area())).unwrap();
    let buf = t.backend().buffer();
    let mut colours = std::collections::BTreeSet::new();
    let mut grey = 0;
    for y in 0..40 {
        for x in 100..140 {
            let cell = &buf[(x, y)];
            if cell.symbol() != "▀" {
                continue;
            }
            for c in [cell.fg, cell.bg] {
                if let ratatui::style::Color::Rgb(r, g, b) = c {
                    if (r, g, b) == (60, 60, 60) {
                        grey += 1;
                    } else {
                        colours.insert((r, g, b));
                    }
                }
            }
        }
    }
    assert!(
        grey > 20,
        "the box and the walls are grey: {grey} half-cells"
    );
    assert!(colours.len() > 20, "D is shaded: {} colours", colours.len());
    // The goal is where D is 0: viridis(0) appears.
    let [r0, g0, b0] = planner::picture::viridis(0.0);
    let near_zero = colours.iter().any(|&(r, g, b)| {
        (i32::from(r) - i32::from(r0)).abs()
            + (i32::from(g) - i32::from(g0)).abs()
            + (i32::from(b) - i32::from(b0)).abs()
            < 30
    });
    assert!(near_zero, "no cell near D = 0");
}

#[test]
fn a_killed_sessions_recording_is_recovered_at_start() {
    let header = "t,q1,q2,q3,q4,q5,q6,x,y,z";
    let row = |t: f64| format!("{t},0,-1.2,1.5,-1.9,-1.57,0,0.5,0.1,0.3\n");
    let kept: String = (0..3).map(|k| row(0.02 * f64::from(k))).collect();
    let r = rig_with(|session| {
        // demo-001 finished; demo-002 killed mid-line; demo-003 is damaged beyond a torn line.
        std::fs::write(
            session.join("demo-001.csv"),
            format!("{header}\n{}", row(0.0)),
        )
        .unwrap();
        std::fs::write(
            session.join("demo-002.csv.part"),
            format!("{header}\n{kept}0.06,0,-1.2"),
        )
        .unwrap();
        std::fs::write(session.join("demo-003.csv.part"), "t,q1\n").unwrap();
    });
    let log = r.log();
    assert!(
        log.contains(
            "recovered demo-002.csv from a killed session: 3 samples, \
             a torn last line of 11 bytes dropped (o loads it)"
        ),
        "{log}"
    );
    assert!(log.contains("cannot recover a recording:"), "{log}");
    assert!(log.contains("demo-003.csv.part:1: header"), "{log}");
    assert_eq!(
        std::fs::read_to_string(r.session.join("demo-002.csv")).unwrap(),
        format!("{header}\n{kept}")
    );
    assert!(!r.session.join("demo-002.csv.part").exists());
    assert!(
        r.session.join("demo-003.csv.part").exists(),
        "a damaged file is left as it was"
    );
    // The next recording takes the first free name.
    let mut r = r;
    r.ch('e');
    r.ch('t');
    r.ch('r');
    r.run(10);
    r.ch('r');
    assert!(r.log().contains("recorded demo-004.csv"), "{}", r.log());
}

/// The canvas's cells drawn in `colour`, as (column, row) inside the canvas `inner` area.
fn cells_in(
    buf: &ratatui::buffer::Buffer,
    inner: ratatui::layout::Rect,
    colour: ratatui::style::Color,
) -> Vec<(u16, u16)> {
    let mut cells = Vec::new();
    for y in inner.top()..inner.bottom() {
        for x in inner.left()..inner.right() {
            let c = &buf[(x, y)];
            if c.fg == colour && c.symbol() != " " {
                cells.push((x - inner.x, y - inner.y));
            }
        }
    }
    cells
}

#[test]
fn image_obstacles_are_drawn_from_the_occupancy_grid() {
    let task = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/image.toml");
    let r = rig_for(&task);
    let screen = r.screen(140, 40);
    insta::assert_snapshot!("image_obstacle", screen);
    let mut t = Terminal::new(TestBackend::new(140, 40)).unwrap();
    t.draw(|f| f.render_widget(&r.app, f.area())).unwrap();
    // The plane panel: columns 62..101 of the body (rows 1..31), its inside one cell in.
    let inner = ratatui::layout::Rect::new(63, 2, 37, 28);
    let dots = cells_in(t.backend().buffer(), inner, ratatui::style::Color::DarkGray);
    // Back to the task's x, z (the canvas spans x 0.2..0.7, z 0.5 at the top to 0 at the bottom).
    let world = |(c, r): (u16, u16)| {
        (
            0.2 + 0.5 * (f64::from(c) + 0.5) / f64::from(inner.width),
            0.5 - 0.5 * (f64::from(r) + 0.5) / f64::from(inner.height),
        )
    };
    // tee.png: the bar over x 0.30..0.60, z 0.38..0.42; the stem over x 0.43..0.47, z 0.12..0.38.
    let in_tee = |(x, z): (f64, f64)| {
        let slack = 0.02;
        let bar =
            (0.30 - slack..0.60 + slack).contains(&x) && (0.38 - slack..0.42 + slack).contains(&z);
        let stem =
            (0.43 - slack..0.47 + slack).contains(&x) && (0.12 - slack..0.38 + slack).contains(&z);
        bar || stem
    };
    assert!(
        dots.len() > 30,
        "{} cells of image obstacle drawn",
        dots.len()
    );
    for &d in &dots {
        assert!(
            in_tee(world(d)),
            "a dot at {:?} (x, z = {:?}) is off the T",
            d,
            world(d)
        );
    }
    let near = |x: f64, z: f64| {
        dots.iter().any(|&d| {
            let (dx, dz) = world(d);
            (dx - x).abs() < 0.02 && (dz - z).abs() < 0.02
        })
    };
    assert!(near(0.32, 0.40) && near(0.58, 0.40), "the bar's ends");
    assert!(near(0.45, 0.14) && near(0.45, 0.30), "the stem");
}

#[test]
fn a_three_axis_space_shows_a_named_slice() {
    // box3d with its goal lowered to z = 0.25: the slice through the goal's cell (centre
    // z = 0.255) cuts the ball (centre z 0.2, radius 0.07: a circle of radius 0.043) and the
    // post (z 0..0.3), as the D map's cells do.
    let tasks = PathBuf::from(ROOT).join("config/tasks");
    let arm = PathBuf::from(ROOT).join("config/arm/manfred.toml");
    let mut r = rig_on(
        |_| {},
        |session| {
            let mut c = Config::load(&tasks.join("box3d.toml"), &arm, session).unwrap();
            let text = c
                .task_text
                .replace("goal = [0.35, 0.35, 0.35]", "goal = [0.35, 0.35, 0.25]");
            c.task = planner::Task::parse(&text, &tasks.join("box3d.toml"), &tasks).unwrap();
            c.task_text = text;
            c
        },
    );
    let screen = r.screen(140, 40);
    assert!(screen.contains("plane x / y at z = 0.255 m"), "{screen}");
    // Inside, wrapped to the panel: "slice z = 0.255 m (obstacles cut," / "paths projected)".
    assert!(
        screen.contains("│slice z = 0.255 m (obstacles cut,"),
        "{screen}"
    );
    insta::assert_snapshot!("slice_3d", screen);
    let mut t = Terminal::new(TestBackend::new(140, 40)).unwrap();
    t.draw(|f| f.render_widget(&r.app, f.area())).unwrap();
    // The canvas: below the two label rows of the plane panel.
    let inner = ratatui::layout::Rect::new(63, 4, 37, 26);
    let grey = cells_in(t.backend().buffer(), inner, ratatui::style::Color::Gray);
    let world = |(c, r): (u16, u16)| {
        (
            0.4 * (f64::from(c) + 0.5) / f64::from(inner.width),
            0.4 - 0.4 * (f64::from(r) + 0.5) / f64::from(inner.height),
        )
    };
    // Near the cut's circle, radius 0.043, not the ball's own 0.07.
    let on_ball = |(x, y): (f64, f64)| {
        let d = ((x - 0.2).powi(2) + (y - 0.2).powi(2)).sqrt();
        (d - 0.0433).abs() < 0.02
    };
    let on_post = |(x, y): (f64, f64)| (0.28..0.37).contains(&x) && (0.03..0.12).contains(&y);
    assert!(grey.len() > 10, "{} grey cells", grey.len());
    for &g in &grey {
        assert!(
            on_ball(world(g)) || on_post(world(g)),
            "{g:?} = {:?}",
            world(g)
        );
    }
    assert!(grey.iter().any(|&g| on_post(world(g))), "the post is cut");
    r.ch('l');
    assert!(r.app.settle(Duration::from_secs(60)));
    let screen = r.screen(140, 40);
    assert!(
        screen.contains(") at z = 0.255 m"),
        "the D map names its slice: {screen}"
    );
}

/// The fake's joint velocity that moves the tool at `v` (m/s) from where it is.
fn tool_velocity(r: &Rig, v: [f64; 3]) -> Joints {
    let s = r.app.state();
    let j = r.app_model().jacobian(&s.position);
    let linear = j.fixed_rows::<3>(0).into_owned();
    linear.pseudo_inverse(1e-12).unwrap() * nalgebra::Vector3::new(v[0], v[1], v[2])
}

impl Rig {
    fn app_model(&self) -> ArmModel {
        let arm = PathBuf::from(ROOT).join("config/arm/manfred.toml");
        ArmModel::from_config(&arm_model::ArmConfig::load(arm).unwrap()).unwrap()
    }

    fn type_text(&mut self, text: &str) {
        for c in text.chars() {
            self.ch(c);
        }
    }

    /// Holds the enabling key (a repeat every 40 ms) for `ms`.
    fn float_for(&mut self, ms: usize) {
        for _ in 0..ms / 40 {
            self.key(KeyCode::Enter);
            self.run(10);
        }
    }
}

#[test]
fn the_payload_key_sets_the_payload_in_effect() {
    let mut r = rig();
    r.ch('e');
    assert!(r.screen(140, 40).contains("payload none   (w sets)"));
    r.ch('w');
    assert_eq!(r.app.payload_input(), Some("0"));
    r.key(KeyCode::Backspace);
    // Letters that would act elsewhere ('e' enables, 'l' learns) are not taken here.
    r.type_text("1.5,0l,0,60");
    assert_eq!(r.app.state().phase, Phase::Holding);
    assert_eq!(r.app.planning(), 0);
    insta::assert_snapshot!("payload_input", r.screen(140, 40));
    r.key(KeyCode::Enter);
    assert_eq!(r.app.payload_input(), None);
    let want = arm_model::Payload::point(1.5, nalgebra::Vector3::new(0.0, 0.0, 0.06));
    assert!(
        r.arm
            .requests()
            .iter()
            .any(|c| matches!(c, ArmCommand::SetPayload(p) if (p.com - want.com).norm() < 1e-12 && p.mass == 1.5)),
        "{:?}",
        r.arm.requests()
    );
    assert_eq!(r.app.state().payload.mass, 1.5);
    assert!(
        r.log()
            .contains("payload in effect: 1.50 kg at (0, 0, 60) mm"),
        "{}",
        r.log()
    );
    assert!(
        r.screen(140, 40)
            .contains("payload 1.50 kg at (0, 0, 60) mm   (w sets)")
    );
    // A bad entry says why and stays open; Esc closes it with nothing requested.
    r.ch('w');
    assert_eq!(r.app.payload_input(), Some("1.5, 0, 0, 60"));
    r.ch(',');
    r.key(KeyCode::Enter);
    assert!(
        r.log().contains("payload: 5 values: give the mass in kg"),
        "{}",
        r.log()
    );
    assert!(r.app.payload_input().is_some());
    let requests = r.arm.requests().len();
    r.key(KeyCode::Esc);
    assert_eq!(r.app.payload_input(), None);
    assert_eq!(r.arm.requests().len(), requests);
    // Space is the quick stop, input open or not.
    r.ch('w');
    r.ch(' ');
    assert!(matches!(r.app.state().phase, Phase::QuickStopped { .. }));
}

#[test]
fn a_floating_arm_that_drifts_shows_it_and_a_payload_waits_for_the_key_to_be_let_go() {
    let mut r = rig();
    r.ch('e');
    r.ch('t');
    // Nobody jogs; the tool sinks by itself at 12 mm/s (a payload the model does not know).
    let sink = tool_velocity(&r, [0.0, 0.0, -0.012]);
    r.arm.set_hand_velocity(sink);
    r.float_for(200);
    assert!(r.app.drift().is_none(), "too soon to tell");
    assert!(
        r.screen(140, 40)
            .contains("drift: measured while no jog key moves the hand")
    );
    r.float_for(1000);
    let drift = r.app.drift().unwrap();
    assert!((drift.speed() - 0.012).abs() < 2e-4, "{drift:?}");
    assert!(
        r.screen(140, 40)
            .contains("drift 12 mm/s down — payload wrong? (w)")
    );
    insta::assert_snapshot!("drifting", r.screen(140, 40));
    // While floating the arm refuses a new payload, and the log says what to do.
    r.ch('w');
    r.type_text(".5");
    r.key(KeyCode::Enter);
    r.run(1);
    assert!(
        r.log().contains(&format!(
            "set payload refused: {}",
            arm_interface::admission::PAYLOAD_WHILE_FLOATING
        )),
        "{}",
        r.log()
    );
    // A jog starts the measurement afresh.
    r.key(KeyCode::Left);
    r.run(10);
    assert!(r.app.drift().is_none());
    // Still: no drift.
    r.arm.set_hand_velocity(Joints::zeros());
    r.float_for(1200);
    assert!(r.screen(140, 40).contains("no drift (below 2 mm/s)"));
    // Let go of the key: the arm holds, takes the payload, and the drift line goes.
    r.run(60);
    assert_eq!(r.app.state().phase, Phase::Teaching { floating: false });
    r.ch('w');
    r.key(KeyCode::Backspace);
    r.type_text("2");
    r.key(KeyCode::Enter);
    assert_eq!(r.app.state().payload.mass, 2.0);
    let screen = r.screen(140, 40);
    assert!(!screen.contains("drift"), "{screen}");
}

#[test]
fn the_enabling_keys_release_still_holds_the_arm_while_the_payload_input_is_open() {
    let mut r = rig();
    r.app.set_key_reports(pendant::KeyReports::PressRelease);
    r.ch('e');
    r.ch('t');
    enter_at(&mut r, 100, &[0], KeyEventKind::Press);
    assert_eq!(r.app.state().phase, Phase::Teaching { floating: true });
    r.ch('w');
    assert!(r.app.payload_input().is_some());
    enter_at(&mut r, 8, &[0], KeyEventKind::Release);
    assert_eq!(r.app.state().phase, Phase::Teaching { floating: false });
    assert!(r.app.payload_input().is_some(), "the input stays open");
}

#[test]
fn unreferenced_joints_show_enable_is_refused_naming_them_and_h_homes() {
    let dir = tempfile::tempdir().unwrap();
    let config = config(dir.path());
    let home =
        Joints::from_column_slice(&[0.0, -1.2, 1.5, -1.9, -std::f64::consts::FRAC_PI_2, 0.0]);
    let incremental =
        arm_interface::JointSet::where_flag(&[false, true, false, false, true, false], true);
    let arm = Arc::new(FakeArm::new(config.model.clone(), home).with_incremental(incremental));
    let mut app = App::new(arm.clone(), None, config).unwrap();
    let key = |app: &mut App, c: char| {
        app.handle_event(&Event::Key(KeyEvent::new(
            KeyCode::Char(c),
            KeyModifiers::NONE,
        )));
        app.tick();
    };
    let screen = |app: &App| {
        let mut t = Terminal::new(TestBackend::new(140, 40)).unwrap();
        t.draw(|f| f.render_widget(app, f.area())).unwrap();
        t.backend().to_string()
    };
    let log = |app: &App| {
        app.log_lines()
            .map(|l| l.text.clone())
            .collect::<Vec<_>>()
            .join("\n")
    };
    app.tick();
    assert_eq!(app.state().phase, Phase::Disabled);
    let shown = screen(&app);
    let status = shown.lines().next().unwrap();
    assert!(
        status.contains("not referenced: q2, q5 (h homes)"),
        "{status}"
    );
    // The joint table marks the two positions as counted from power-up.
    let marked: Vec<&str> = shown.lines().filter(|l| l.contains("°?")).collect();
    assert_eq!(marked.len(), 2, "{shown}");
    assert!(
        marked[0].contains("q2") && marked[1].contains("q5"),
        "{marked:?}"
    );

    key(&mut app, 'e');
    assert_eq!(app.state().phase, Phase::Disabled);
    assert!(
        log(&app).contains("enable refused: q2, q5 not referenced: home them first"),
        "{}",
        log(&app)
    );
    key(&mut app, 'h');
    assert_eq!(app.state().referenced, [true; 6]);
    assert!(
        log(&app).contains("homed: every joint is referenced (e enables)"),
        "{}",
        log(&app)
    );
    assert!(arm.requests().contains(&ArmCommand::Home));
    let status = screen(&app).lines().next().unwrap().to_owned();
    assert!(!status.contains("not referenced"), "{status}");
    key(&mut app, 'e');
    assert_eq!(app.state().phase, Phase::Holding);
}

#[test]
fn a_push_during_a_replay_replans_from_where_the_arm_was_left() {
    let mut r = rig();
    record_demo(&mut r);
    r.ch('l');
    assert!(r.app.settle(Duration::from_secs(60)));
    // From another pose, as a replay starts where the arm is.
    r.teach_and_jog(KeyCode::Up, 40);
    r.ch('t');
    assert_eq!(r.app.state().phase, Phase::Holding);
    r.ch('g');
    assert!(r.app.settle(Duration::from_secs(60)));
    assert_eq!(r.app.state().phase, Phase::Tracking, "{}", r.log());
    let Some(ArmCommand::Track(first)) = r.arm.requests().last().cloned() else {
        panic!("no track request")
    };
    r.run(first.len() / 2);
    // The operator pushes the tool: the arm gives way and holds where it is left.
    let mut to = r.app.state().position;
    to[1] += 0.03;
    assert!(r.arm.push(to));
    r.run(1);
    assert!(
        r.log().contains("replay pushed off its path at")
            && r.log().contains("re-plan 1 from here"),
        "{}",
        r.log()
    );
    assert!(r.app.settle(Duration::from_secs(60)));
    assert_eq!(r.app.state().phase, Phase::Tracking, "{}", r.log());
    let Some(ArmCommand::Track(again)) = r.arm.requests().last().cloned() else {
        panic!("no second track request")
    };
    assert_eq!(
        again.first().position,
        to,
        "the re-plan starts where the push left the arm"
    );
    r.run(again.len() + 1);
    assert_eq!(r.app.state().phase, Phase::Holding);
    let (x, z) = r.x_z();
    let goal = [0.62, 0.08];
    assert!(
        ((x - goal[0]).powi(2) + (z - goal[1]).powi(2)).sqrt() < 0.003,
        "ended at {x}, {z}"
    );
    assert!(r.log().contains("replay ended at 100 %"), "{}", r.log());
}

#[test]
fn b_pauses_and_resumes_a_replay_and_the_speed_keys_scale_it() {
    let mut r = rig();
    record_demo(&mut r);
    r.ch('l');
    assert!(r.app.settle(Duration::from_secs(60)));
    r.teach_and_jog(KeyCode::Up, 40);
    r.ch('t');
    r.ch('b');
    assert!(r.log().contains("no replay to pause"), "{}", r.log());
    r.ch('g');
    assert!(r.app.settle(Duration::from_secs(60)));
    assert_eq!(r.app.state().phase, Phase::Tracking, "{}", r.log());
    r.run(20);
    // Slower: the running replay at 80 % of its timing (40 % of 50 %).
    r.ch('-');
    assert_eq!(
        r.arm.requests().last(),
        Some(&ArmCommand::SetOverride(0.8)),
        "{}",
        r.log()
    );
    assert!(
        r.log().contains("replay override 80 % of its timing"),
        "{}",
        r.log()
    );
    // Pause: the progress stands still while the arm tracks.
    r.ch('b');
    assert_eq!(r.arm.requests().last(), Some(&ArmCommand::SetOverride(0.0)));
    let at = r.app.state().track.unwrap().index;
    r.run(50);
    assert_eq!(r.app.state().phase, Phase::Tracking);
    assert_eq!(r.app.state().track.unwrap().index, at, "paused");
    assert!(r.screen(140, 40).contains("PAUSED (b resumes)"));
    // Resume at the override set.
    r.ch('b');
    assert_eq!(r.arm.requests().last(), Some(&ArmCommand::SetOverride(0.8)));
    r.run(20);
    assert!(r.app.state().track.unwrap().index > at);
    // Paused, moved in teach, resumed: a re-plan from the new pose.
    r.ch('b');
    r.ch('t');
    r.teach_and_jog(KeyCode::Left, 10);
    r.ch('t');
    assert_eq!(r.app.state().phase, Phase::Holding);
    let here = r.app.state().position;
    r.ch('b');
    assert!(
        r.log()
            .contains("replay resumed: re-planned from where the arm is"),
        "{}",
        r.log()
    );
    assert!(r.app.settle(Duration::from_secs(60)));
    assert_eq!(r.app.state().phase, Phase::Tracking, "{}", r.log());
    let Some(ArmCommand::Track(again)) = r.arm.requests().last().cloned() else {
        panic!("no track request after the resume")
    };
    assert_eq!(again.first().position, here);
}
