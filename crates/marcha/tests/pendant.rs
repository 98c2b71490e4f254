//! `marcha pendant` in a real terminal: a tmux session driven with send-keys and read with
//! capture-pane, on the embedded simulated arm. Needs tmux (installed by tests/run.sh).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_marcha");
const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

struct Tmux {
    name: String,
}

impl Tmux {
    /// The pendant in a new tmux session `tag`, then `EXIT=<status>` on the pane.
    fn start(tag: &str, dir: &Path, args: &str) -> Tmux {
        let cmd = format!(
            "cd {} && {BIN} pendant {args}; echo EXIT=$?; sleep 60",
            dir.display()
        );
        Tmux::start_cmd(tag, &cmd)
    }

    /// The pendant as the pane's own process (`exec`), so `pane_pid` is the pendant's pid.
    fn start_exec(tag: &str, dir: &Path, args: &str) -> Tmux {
        let cmd = format!("cd {} && exec {BIN} pendant {args}", dir.display());
        Tmux::start_cmd(tag, &cmd)
    }

    fn start_cmd(tag: &str, cmd: &str) -> Tmux {
        let name = format!("marcha-pendant-{}-{tag}", std::process::id());
        let ok = Command::new("tmux")
            .args([
                "new-session",
                "-d",
                "-x",
                "160",
                "-y",
                "50",
                "-s",
                &name,
                cmd,
            ])
            .status()
            .expect("tmux is installed (tests/run.sh installs it)")
            .success();
        assert!(ok, "tmux new-session failed");
        Tmux { name }
    }

    fn keys(&self, keys: &[&str]) {
        for k in keys {
            let ok = Command::new("tmux")
                .args(["send-keys", "-t", &self.name, k])
                .status()
                .unwrap()
                .success();
            assert!(ok);
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn screen(&self) -> String {
        let out = Command::new("tmux")
            .args(["capture-pane", "-p", "-t", &self.name])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn pane_pid(&self) -> u32 {
        let out = Command::new("tmux")
            .args(["display-message", "-p", "-t", &self.name, "#{pane_pid}"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
    }

    /// Polls every `every` until `text` shows; returns the screen and when it was captured.
    fn poll_for(&self, text: &str, timeout: Duration, every: Duration) -> (String, Instant) {
        let start = Instant::now();
        loop {
            let at = Instant::now();
            let s = self.screen();
            if s.contains(text) {
                return (s, at);
            }
            assert!(
                start.elapsed() < timeout,
                "`{text}` did not appear within {timeout:?}; the screen:\n{s}"
            );
            std::thread::sleep(every);
        }
    }

    fn wait_for(&self, text: &str, timeout: Duration) -> String {
        let start = Instant::now();
        loop {
            let s = self.screen();
            if s.contains(text) {
                return s;
            }
            assert!(
                start.elapsed() < timeout,
                "`{text}` did not appear within {timeout:?}; the screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        // A session whose pendant was killed is gone already: nothing to say about it.
        let _ = Command::new("tmux")
            .args(["kill-session", "-t", &self.name])
            .stderr(std::process::Stdio::null())
            .status();
    }
}

fn args(session: &Path) -> String {
    let root = PathBuf::from(ROOT);
    format!(
        "--task {} --arm {} --session {}",
        root.join("config/tasks/default.toml").display(),
        root.join("config/arm/manfred.toml").display(),
        session.display()
    )
}

#[test]

fn teach_record_learn_and_replay_from_another_pose() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    let t = Tmux::start("session", dir.path(), &args(&session));
    let long = Duration::from_secs(30);
    t.wait_for("SPACE = QUICK STOP", long);
    t.wait_for("disabled", long);
    home(&t, long);
    t.keys(&["e"]);
    t.wait_for("holding", long);
    t.keys(&["t"]);
    t.wait_for("teaching", long);
    // The simulated arm starts at home, the tool near (0.49, 0.43): go left of the box
    // unrecorded, then record a pass over it and down to the goal (0.62, 0.08).
    t.keys(&["Left"; 25]);
    t.keys(&["r"]);
    t.wait_for("REC demo-001.csv", long);
    t.keys(&["Right"; 57]);
    t.keys(&["Down"; 70]);
    t.keys(&["r"]);
    t.wait_for("recorded demo-001.csv", long);
    t.keys(&["l"]);
    t.wait_for("learned from 1 demonstration (", Duration::from_secs(120));
    // Another pose, right of the box and higher.
    t.keys(&["Up"; 30]);
    t.keys(&["Left"; 20]);
    t.keys(&["t"]);
    t.wait_for(" holding ", long);
    t.keys(&["g"]);
    t.wait_for("replay:", Duration::from_secs(60));
    let end = t.wait_for("replay ended at 100 %", Duration::from_secs(120));
    assert!(!end.contains("QUICK STOP:"), "{end}");
    t.keys(&["s"]);
    t.wait_for("saved task.toml", long);
    t.keys(&["q"]);
    t.wait_for("EXIT=0", long);

    let demo = std::fs::read_to_string(session.join("demo-001.csv")).unwrap();
    let mut lines = demo.lines();
    assert_eq!(lines.next(), Some("t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz"));
    assert!(lines.count() > 100, "the demonstration is too short");
    let task = planner::Task::load(&session.join("task.toml")).unwrap();
    assert_eq!(task.demonstrations.len(), 1);
    let path = std::fs::read_to_string(session.join("path.csv")).unwrap();
    let last: Vec<f64> = path
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let goal = [0.62, 0.08];
    // Columns s, x, z, D.
    let d = ((last[1] - goal[0]).powi(2) + (last[2] - goal[1]).powi(2)).sqrt();
    assert!(d < 0.003, "the replayed path ends {d} m from the goal");
}

#[test]
fn with_no_options_it_starts_from_an_empty_folder_and_keeps_its_session_there() {
    // The built-in arm description and default task: nothing of the repository is needed.
    let dir = tempfile::tempdir().unwrap();
    let t = Tmux::start("anywhere", dir.path(), "");
    let long = Duration::from_secs(30);
    let screen = t.wait_for("SPACE = QUICK STOP", long);
    assert!(!screen.contains("cannot"), "{screen}");
    t.wait_for("disabled", long);
    t.keys(&["q"]);
    t.wait_for("EXIT=0", long);
    assert!(dir.path().join("marcha-session").is_dir());
    let entries: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(entries, ["marcha-session"]);
}

#[test]
fn a_missing_task_file_is_named_and_the_terminal_is_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(BIN)
        .args(["pendant", "--task", "no-such-task.toml", "--arm"])
        .arg(PathBuf::from(ROOT).join("config/arm/manfred.toml"))
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-task.toml"), "{err}");
    // It failed before taking the terminal: no alternate-screen escape was written.
    assert!(!String::from_utf8_lossy(&out.stdout).contains("\u{1b}[?1049h"));
}

/// `● REC demo-001.csv 3.4 s (171)` on the status bar: the samples the pendant has written.
fn shown_samples(screen: &str) -> u64 {
    let rest = screen.split("REC demo-001.csv ").nth(1).unwrap();
    let open = rest.find('(').unwrap();
    let close = rest.find(')').unwrap();
    rest[open + 1..close].parse().unwrap()
}

/// The durability promise on the real binary: record while the hand moves the arm, SIGKILL
/// the pendant, and find on disk every sample it had taken (at most the one being taken is
/// lost), one per sample period of the recording's time; the next start recovers the file.
#[test]
fn a_pendant_killed_with_sigkill_leaves_its_samples_and_the_next_start_recovers_them() {
    const PERIOD: f64 = 0.02; // config/arm/manfred.toml [recorder] sample_period
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    let t = Tmux::start_exec("kill", dir.path(), &args(&session));
    let long = Duration::from_secs(30);
    t.wait_for("disabled", long);
    home(&t, long);
    t.keys(&["e"]);
    t.wait_for("holding", long);
    t.keys(&["t"]);
    t.wait_for("teaching", long);
    let pid = t.pane_pid();
    assert_eq!(
        std::fs::read_to_string(format!("/proc/{pid}/comm"))
            .unwrap()
            .trim(),
        "marcha"
    );
    let sent = Instant::now();
    t.keys(&["r"]);
    let (_, seen) = t.poll_for("REC demo-001.csv", long, Duration::from_millis(5));
    // Move while recording, then let it run to about 3 s.
    t.keys(&["Right"; 10]);
    t.keys(&["Down"; 10]);
    std::thread::sleep(Duration::from_secs(3).saturating_sub(sent.elapsed()));
    let shown = shown_samples(&t.screen());
    let ok = Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .unwrap()
        .success();
    let killed = Instant::now();
    assert!(ok, "kill -KILL {pid}");
    // Gone: the pane's process is reaped by tmux.
    let gone = Instant::now();
    while std::path::Path::new(&format!("/proc/{pid}/comm")).exists() {
        assert!(gone.elapsed() < long, "pid {pid} survived SIGKILL");
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(t);

    let part = session.join("demo-001.csv.part");
    assert!(
        !session.join("demo-001.csv").exists(),
        "killed, not finished"
    );
    let text = std::fs::read_to_string(&part).unwrap();
    // Each sample is one write of one whole line: a kill cannot tear one.
    assert!(
        text.ends_with('\n'),
        "a torn last line: {:?}",
        text.lines().last()
    );
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.iter().all(|r| r.len() == 14));
    let n = rows.len() as u64;
    // Recording started between `sent` and `seen` and ended at `killed`.
    let least = killed.duration_since(seen).as_secs_f64();
    let most = killed.duration_since(sent).as_secs_f64();
    let due_least = (least / PERIOD).floor() as u64 + 1;
    let due_most = (most / PERIOD).floor() as u64 + 1;
    // Each sample falls in its own period slot [k T, (k + 1) T) of the recording's time (it
    // is taken at the first look at the arm's state after the mark); a slot is empty only
    // when the sampling thread or the arm's control thread was descheduled for a whole period
    // (such a sample is never taken, so never on disk), and few are.
    let slots: Vec<u64> = rows
        .iter()
        .map(|r| (r[0] / PERIOD + 1e-9).floor() as u64)
        .collect();
    assert!(
        slots.windows(2).all(|w| w[1] > w[0]),
        "two samples in one period"
    );
    let last_t = rows.last().unwrap()[0];
    let periods = slots.last().unwrap() + 1;
    let empty = periods - n;
    eprintln!(
        "SIGKILL after {least:.3}..{most:.3} s of recording: {n} samples on disk \
         ({due_least}..{due_most} due, {shown} shown on the last screen), last t = {last_t:.4} s, \
         {empty} of {periods} periods empty"
    );
    assert!(
        n >= shown,
        "the pendant showed {shown} samples, {n} on disk"
    );
    // Scheduling, not durability: 0 to 3 of about 145 periods were empty at load 8 to 9 on
    // the 2-core build machine, once 15; a fifth empty would be a sampler that stopped.
    assert!(empty <= n / 5, "{empty} of {periods} periods empty");
    // The file reaches the kill: at most the sample due last is missing.
    assert!(
        periods + 1 >= due_least,
        "the file ends at t = {last_t} s, {due_least} samples were due: more than the last one lost"
    );
    assert!(n <= due_most, "{n} samples in {most:.3} s at {PERIOD} s");
    let moved =
        (rows.last().unwrap()[7] - rows[0][7]).abs() + (rows.last().unwrap()[9] - rows[0][9]).abs();
    assert!(
        moved > 0.02,
        "the hand moved the tool while recording: {moved} m"
    );

    // The next start recovers it and says so.
    let t = Tmux::start("recover", dir.path(), &args(&session));
    t.wait_for(
        &format!("recovered demo-001.csv from a killed session: {n} samples"),
        long,
    );
    t.keys(&["q"]);
    t.wait_for("EXIT=0", long);
    assert!(!part.exists());
    let recovered = std::fs::read_to_string(session.join("demo-001.csv")).unwrap();
    assert_eq!(recovered, text, "a clean kill leaves nothing to trim");
}

/// Homes the embedded arm's incremental joints (`h`) and waits until the pendant says every
/// joint is referenced, so that `e` enables.
fn home(t: &Tmux, timeout: Duration) {
    t.wait_for("not referenced: q1, q2, q3, q4, q5, q6 (h homes)", timeout);
    t.keys(&["h"]);
    t.wait_for("homed: every joint is referenced", timeout);
}

/// Holds Enter as a terminal without key releases reports it: one press, then auto-repeats
/// from `delay` on at 30 Hz until `until` after the press. Returns when the last repeat was
/// sent. Each key is sent at its time on the wall clock (send-keys takes a few ms).
fn hold_enter(t: &Tmux, delay: Duration, until: Duration) -> Instant {
    let start = Instant::now();
    let send = || {
        let ok = Command::new("tmux")
            .args(["send-keys", "-t", &t.name, "Enter"])
            .status()
            .unwrap()
            .success();
        assert!(ok);
    };
    send();
    let mut last = Instant::now();
    let mut next = delay;
    while next <= until {
        if let Some(wait) = next.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        send();
        last = Instant::now();
        next += Duration::from_micros(33_333);
    }
    last
}

/// The event log's lines on the screen (inside the ` events ` box), oldest first.
fn log_lines(screen: &str) -> Vec<String> {
    screen
        .lines()
        .skip_while(|l| !l.contains(" events "))
        .skip(1)
        .filter_map(|l| l.strip_prefix('│'))
        .map(|l| l.trim_end_matches('│').trim().to_owned())
        .filter(|l| !l.is_empty())
        .collect()
}

fn in_teach_mode(tag: &str, dir: &Path, extra: &str) -> Tmux {
    let session = dir.join("session");
    let t = Tmux::start(tag, dir, &format!("{} {extra}", args(&session)));
    let long = Duration::from_secs(30);
    t.wait_for("disabled", long);
    home(&t, long);
    t.keys(&["e"]);
    t.wait_for("holding", long);
    t.keys(&["t"]);
    t.wait_for("enabling: released", long);
    t
}

/// The real binary in a terminal that reports no key releases (tmux): Enter held with the
/// auto-repeat starting 600 ms after the press (above the arm's 200 ms enabling timeout)
/// floats the arm from the press to the last repeat with no hold in between, and the arm
/// holds within the timeout of the last repeat.
#[test]
fn a_held_enter_floats_through_the_auto_repeat_delay_in_a_real_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let t = in_teach_mode("repeat", dir.path(), "");
    assert!(
        t.screen()
            .contains("enabling: released (hold Enter) [repeat-timing]"),
        "tmux reports no key releases: {}",
        t.screen()
    );
    let last = hold_enter(&t, Duration::from_millis(600), Duration::from_millis(2100));
    let (screen, at) = t.poll_for(
        "enabling: released",
        Duration::from_secs(5),
        Duration::from_millis(5),
    );
    let hold = at.duration_since(last);
    let log = log_lines(&screen);
    eprintln!(
        "held {hold:?} after the last repeat; the log:\n{}",
        log.join("\n")
    );
    // Floated once, then let go once: no hold between the press and the last repeat.
    let float = log
        .iter()
        .rposition(|l| l.contains("arm teaching (floating)"))
        .expect("floated");
    let after: Vec<&String> = log[float + 1..].iter().collect();
    assert_eq!(after.len(), 2, "{after:?}");
    assert!(
        after.iter().any(|l| l.contains("arm teaching (holding")),
        "{after:?}"
    );
    let let_go = after
        .iter()
        .find_map(|l| l.split("enabling key let go after ").nth(1))
        .expect("let go");
    let held: f64 = let_go.split(' ').next().unwrap().parse().unwrap();
    assert!(held > 2.1, "held {held} s of the 2.1 s");
    assert!(
        !log[..float]
            .iter()
            .any(|l| l.contains("enabling key let go")),
        "let go before: {log:?}"
    );
    // The teach timeout (200 ms) past the last repeat, plus the screen's frame and tmux's
    // capture (measured: 0.22 to 0.25 s).
    assert!(
        hold < Duration::from_millis(400),
        "held {hold:?} after the last repeat"
    );
    t.keys(&["q"]);
    t.wait_for("EXIT=0", Duration::from_secs(30));
}

/// The same keys with a grace below the terminal's repeat delay: the arm drops into hold
/// between the press and the first repeat, which is what the test above would see without
/// the grace (and shows that it can see it).
#[test]
fn with_a_grace_below_the_repeat_delay_the_arm_drops_into_hold_before_the_first_repeat() {
    let dir = tempfile::tempdir().unwrap();
    let t = in_teach_mode("short-grace", dir.path(), "--repeat-grace 150");
    hold_enter(&t, Duration::from_millis(600), Duration::from_millis(1200));
    // The second float ends 200 ms past the last repeat.
    std::thread::sleep(Duration::from_millis(600));
    let screen = t.screen();
    let log = log_lines(&screen);
    eprintln!("{}", log.join("\n"));
    assert!(
        log.iter()
            .any(|l| l.contains("enabling key let go after 0.1")),
        "{log:?}"
    );
    assert!(
        log.iter()
            .filter(|l| l.contains("arm teaching (floating)"))
            .count()
            >= 2,
        "{log:?}"
    );
    t.keys(&["q"]);
    t.wait_for("EXIT=0", Duration::from_secs(30));
}

/// `x +0.4900 m   y +0.1000 m   z +0.4300 m` on the tool panel.
fn shown_tool(screen: &str) -> [f64; 3] {
    let line = screen
        .lines()
        .find(|l| l.contains(" m   y ") && l.contains(" m   z "))
        .unwrap();
    let mut out = [0.0; 3];
    for (i, name) in ["x ", "y ", "z "].iter().enumerate() {
        let rest = line.split(*name).nth(1).unwrap();
        out[i] = rest.split(' ').next().unwrap().parse().unwrap();
    }
    out
}

/// The jog keys pressed while the arm is disabled, then holding, move nothing and say why;
/// in teach mode the hand takes hold where the tool is, so the arm floats without a jerk
/// and records from where it was.
#[test]
fn jogging_before_teach_neither_moves_the_hand_nor_yanks_the_arm_when_teach_starts() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    let t = Tmux::start("hand", dir.path(), &args(&session));
    let long = Duration::from_secs(30);
    t.wait_for("disabled", long);
    // Homed first: before, the pose shown is counted from power-up.
    home(&t, long);
    t.keys(&["Left"; 20]);
    t.wait_for(
        "jog: the hand moves the arm in teach mode only (t); it is disabled",
        long,
    );
    let before = shown_tool(&t.screen());
    t.keys(&["e"]);
    t.wait_for("holding", long);
    t.keys(&["Up"; 5]);
    t.wait_for("it is holding", long);
    t.keys(&["t"]);
    t.wait_for("enabling: released", long);
    t.keys(&["r"]);
    t.wait_for("REC demo-001.csv", long);
    // Float for two seconds with the hand on the tool.
    hold_enter(&t, Duration::from_millis(500), Duration::from_millis(2000));
    t.wait_for("enabling: released", long);
    t.keys(&["r"]);
    let screen = t.wait_for("recorded demo-001.csv", long);
    assert!(!screen.contains("QUICK STOP:"), "{screen}");
    t.keys(&["q"]);
    t.wait_for("EXIT=0", long);

    let text = std::fs::read_to_string(session.join("demo-001.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 50, "{} rows", rows.len());
    let fastest = rows
        .windows(2)
        .flat_map(|w| (1..=6).map(move |j| ((w[1][j] - w[0][j]) / (w[1][0] - w[0][0])).abs()))
        .fold(0.0, f64::max);
    let first = &rows[0];
    let moved = ((first[7] - before[0]).powi(2)
        + (first[8] - before[1]).powi(2)
        + (first[9] - before[2]).powi(2))
    .sqrt();
    let drift = rows
        .iter()
        .map(|r| ((r[7] - first[7]).powi(2) + (r[9] - first[9]).powi(2)).sqrt())
        .fold(0.0, f64::max);
    eprintln!(
        "fastest joint {fastest:.4} rad/s; the tool {moved:.2e} m from where it was before \
         teach, drifting {drift:.2e} m while floating"
    );
    // A hand 10 cm off yanked q4 to 4.36 rad/s and quick-stopped the arm.
    assert!(fastest < 0.05, "a joint reached {fastest} rad/s");
    assert!(moved < 1e-3, "the tool started {moved} m from where it was");
    assert!(drift < 2e-3, "the tool drifted {drift} m");
}
