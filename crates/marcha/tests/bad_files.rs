//! The shipped binary against bad files (issue 18): inputs never destroyed, special files
//! never replaced, paths kept inside the task's folder, each message said once and naming
//! the path given, `.npy` files that lie about their length refused.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn marcha(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marcha"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

/// Runs a command that must fail with exit 1; returns stderr after checking that it holds
/// `want`, did not panic, and says no part of its message twice.
fn fails(dir: &Path, args: &[&str], want: &str) -> String {
    let out = marcha(dir, args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(
        err.contains(want),
        "{args:?}: stderr lacks `{want}`:\n{err}"
    );
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    said_once(&err);
    err
}

/// No `: `-separated part of a message (longer than a word) appears twice.
fn said_once(err: &str) {
    let parts: Vec<&str> = err.trim().split(": ").filter(|p| p.len() > 12).collect();
    for (i, p) in parts.iter().enumerate() {
        assert!(!parts[i + 1..].contains(p), "`{p}` said twice in:\n{err}");
    }
    assert!(!err.contains(".tmp"), "a temporary name in:\n{err}");
}

/// A v1.0 `.npy` of f64 with the given shape literal and values.
fn npy(path: &Path, shape: &str, values: &[f64]) {
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend(values.iter().flat_map(|v| v.to_le_bytes()));
    std::fs::write(path, out).unwrap();
}

fn solve_args<'a>(speed: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["solve", "--speed", speed, "--source", "0,0", "--out", out]
}

#[test]
fn solve_never_writes_over_its_input_or_a_special_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    npy(&d.join("F.npy"), "(3, 3)", &[1.0; 9]);
    let before = std::fs::read(d.join("F.npy")).unwrap();
    fails(
        d,
        &solve_args("F.npy", "F.npy"),
        "marcha: error: F.npy is also an input of this run: writing it would destroy the input",
    );
    std::fs::hard_link(d.join("F.npy"), d.join("G.npy")).unwrap();
    fails(d, &solve_args("F.npy", "G.npy"), "G.npy is also an input");
    fails(d, &solve_args("F.npy", "./F.npy"), "is also an input");
    assert_eq!(std::fs::read(d.join("F.npy")).unwrap(), before);

    std::os::unix::fs::symlink(d.join("F.npy"), d.join("link.npy")).unwrap();
    fails(
        d,
        &solve_args("F.npy", "link.npy"),
        "link.npy is a symbolic link: only a regular file is replaced by an output",
    );
    assert!(
        std::fs::symlink_metadata(d.join("link.npy"))
            .unwrap()
            .file_type()
            .is_symlink()
    );
    for dev in ["/dev/null", "/dev/full"] {
        fails(
            d,
            &solve_args("F.npy", dev),
            &format!("{dev} is a character device: only a regular file is replaced"),
        );
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::metadata(dev).unwrap().file_type().is_char_device());
    }
    fails(d, &solve_args("F.npy", "."), ". is a directory");
    fails(
        d,
        &solve_args("F.npy", "no/such/T.npy"),
        "marcha: error: cannot write no/such/T.npy: the folder no/such does not exist",
    );
    // Nothing left behind by any of these.
    let mut names: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["F.npy", "G.npy", "link.npy"]);
}

#[test]
fn solve_refuses_files_that_are_not_what_they_say() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    npy(&d.join("long.npy"), "(2, 2)", &[1.0; 5]);
    fails(
        d,
        &solve_args("long.npy", "T.npy"),
        "long.npy: not a NumPy .npy file (the data is longer than the header says: 40 bytes, the shape [2, 2] needs 32)",
    );
    fails(
        d,
        &solve_args("/dev/zero", "T.npy"),
        "/dev/zero is a character device, not a regular file",
    );
    let fifo = d.join("pipe.npy");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    fails(
        d,
        &solve_args("pipe.npy", "T.npy"),
        "pipe.npy is a FIFO (named pipe), not a regular file",
    );
    // Nine axes: more than the documented 8.
    npy(&d.join("9d.npy"), "(1, 1, 1, 1, 1, 1, 1, 1, 2)", &[1.0; 2]);
    fails(d, &solve_args("9d.npy", "T.npy"), "is not a grid");
    // Speeds too small for any finite arrival time.
    npy(&d.join("tiny.npy"), "(3, 3)", &[1e-320; 9]);
    fails(
        d,
        &solve_args("tiny.npy", "T.npy"),
        "tiny.npy: every cell but the sources has T = inf",
    );
    assert!(!d.join("T.npy").exists());
}

/// A task folder with the fig10 task and a demonstration called `path.csv`.
fn task_folder() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("config/tasks/fig10.toml")).unwrap();
    std::fs::write(
        dir.path().join("task.toml"),
        text.replace("demos/fig10.csv", "path.csv"),
    )
    .unwrap();
    std::fs::copy(
        root().join("config/tasks/demos/fig10.csv"),
        dir.path().join("path.csv"),
    )
    .unwrap();
    dir
}

#[test]
fn learn_never_writes_over_a_demonstration() {
    let dir = task_folder();
    let d = dir.path();
    let before = std::fs::read(d.join("path.csv")).unwrap();
    fails(
        d,
        &["learn", "task.toml", "--out", "."],
        "./path.csv is also an input of this run",
    );
    assert_eq!(std::fs::read(d.join("path.csv")).unwrap(), before);
    let mut names: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["path.csv", "task.toml"]);
}

#[test]
fn task_files_read_only_inside_their_folder_unless_allowed() {
    let dir = task_folder();
    let d = dir.path();
    let text = std::fs::read_to_string(d.join("task.toml")).unwrap();
    for name in ["../../../../../../etc/passwd", "/etc/shadow"] {
        std::fs::write(d.join("bad.toml"), text.replace("path.csv", name)).unwrap();
        let err = fails(
            d,
            &["learn", "bad.toml", "--out", "out"],
            "bad.toml:30: learning.demonstrations[0]: ",
        );
        assert!(err.contains("lies outside the task's folder"), "{err}");
        assert!(err.contains("--allow-outside-task"), "{err}");
        assert!(!err.contains("root:"), "{err}");
    }
    // Allowed: read, and only a short excerpt of its header is shown.
    std::fs::write(d.join("bad.toml"), text.replace("path.csv", "/etc/passwd")).unwrap();
    let err = fails(
        d,
        &["learn", "bad.toml", "--out", "out", "--allow-outside-task"],
        "/etc/passwd:1: t: the header has no column `t`",
    );
    let header = err.split("(it has: ").nth(1).unwrap_or("");
    assert!(header.chars().count() <= 45, "{err}");
    assert!(!d.join("out").exists());
}

#[test]
fn numbers_in_messages_mean_something() {
    let dir = task_folder();
    let d = dir.path();
    fails(
        d,
        &["learn", "task.toml", "--start", "1e400,0.1"],
        "--start 1e400,0.1: `1e400` is not a finite number",
    );
    fails(
        d,
        &["learn", "task.toml", "--start", "0.3,zero"],
        "--start 0.3,zero: `zero` is not a number",
    );
    let text = std::fs::read_to_string(d.join("task.toml")).unwrap();
    std::fs::write(
        d.join("tiny.toml"),
        text.replace("cell = 0.001", "cell = 1e-300"),
    )
    .unwrap();
    let err = fails(
        d,
        &["learn", "tiny.toml"],
        "tiny.toml:16: space.cell: the grid would have inf cells (shape [5e299, 5e299])",
    );
    assert!(err.len() < 300, "{err}");
    std::fs::write(
        d.join("dup.toml"),
        text.replace("\nsat = 0.5\n", "\nsat = 0.5\nsat = 0.6\n"),
    )
    .unwrap();
    fails(d, &["learn", "dup.toml"], "dup.toml:30: learning.sat");
}
