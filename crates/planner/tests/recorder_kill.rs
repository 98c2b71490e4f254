//! A recording process killed with SIGKILL leaves every complete line on disk, and the
//! leftover `.part` recovers into a `.csv`. The test binary plays both parts: re-invoked with
//! `MARCHA_RECORDER_CHILD=<dir>` it records until it is killed.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use arm_interface::ArmState;
use arm_model::{Isometry3, Joints};
use planner::recorder::{Recorder, recover};

const CHILD: &str = "MARCHA_RECORDER_CHILD";
const PERIOD: Duration = Duration::from_millis(20);

/// The child: records a synthetic arm (4 ms cycles) and reports each line it wrote.
fn record_until_killed(dir: &str) -> ! {
    let mut r = Recorder::create(std::path::Path::new(dir), "demo", PERIOD).unwrap();
    let mut out = std::io::stdout();
    for k in 0u64.. {
        let q = 0.001 * k as f64;
        let s = ArmState {
            time: Duration::from_millis(4 * k),
            position: Joints::from_element(q),
            tool: Isometry3::translation(0.4, 0.0, q),
            ..ArmState::default()
        };
        if r.sample(&s).unwrap() {
            writeln!(out, "written {}", r.samples()).unwrap();
            out.flush().unwrap();
        }
        std::thread::sleep(Duration::from_micros(300));
    }
    unreachable!()
}

#[test]
fn a_killed_recording_keeps_every_complete_line() {
    if let Ok(dir) = std::env::var(CHILD) {
        record_until_killed(&dir);
    }
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "a_killed_recording_keeps_every_complete_line",
            "--nocapture",
        ])
        .env(CHILD, dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut acknowledged = 0u64;
    let reader = BufReader::new(child.stdout.take().unwrap());
    let started = Instant::now();
    for line in reader.lines() {
        let line = line.unwrap();
        if let Some(n) = line.strip_prefix("written ") {
            acknowledged = n.parse().unwrap();
            if acknowledged >= 40 {
                break;
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the child is stuck"
        );
    }
    // Child::kill is SIGKILL on Unix: no destructor, no flush, no rename runs.
    child.kill().unwrap();
    child.wait().unwrap();

    let part = dir.path().join("demo.csv.part");
    assert!(!dir.path().join("demo.csv").exists(), "never finished");
    let text = std::fs::read_to_string(&part).unwrap();
    assert!(text.ends_with('\n'), "a kill never tears a line");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz");
    let samples = &lines[1..];
    assert!(
        samples.len() as u64 >= acknowledged,
        "{} lines on disk, {acknowledged} acknowledged",
        samples.len()
    );
    for (i, l) in samples.iter().enumerate() {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(f.len(), 14, "line {}", i + 2);
        assert!(
            (f[0] - 0.02 * i as f64).abs() < 1e-9,
            "line {}: t = {}",
            i + 2,
            f[0]
        );
        assert!((f[1] - 0.005 * i as f64).abs() < 1e-9);
        assert_eq!(f[9], f[1], "z is the tool position");
    }
    let r = recover(&part).unwrap();
    assert_eq!(r.samples, samples.len());
    assert_eq!(r.dropped_bytes, 0);
    assert_eq!(std::fs::read_to_string(&r.path).unwrap(), text);
    assert!(!part.exists());
}
