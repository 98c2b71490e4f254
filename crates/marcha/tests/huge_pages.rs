//! The compute commands start themselves once more with glibc's malloc told to use huge
//! pages (`src/huge_pages.rs`); the loader's own log (`LD_DEBUG=libs`) counts the starts.

#![cfg(all(target_os = "linux", target_env = "gnu"))]
// Tests may unwrap: a failure here is a failing test, not a user's bad input.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

/// `marcha ARGS` in `dir` with the loader's log on and `GLIBC_TUNABLES` as given (unset for
/// `None`); its output and how many programs the loader started in that process.
fn starts(dir: &Path, args: &[&str], tunables: Option<&str>) -> (Output, usize) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_marcha"));
    command.current_dir(dir).args(args).env("LD_DEBUG", "libs");
    match tunables {
        Some(t) => command.env("GLIBC_TUNABLES", t),
        None => command.env_remove("GLIBC_TUNABLES"),
    };
    let out = command.output().unwrap();
    let n = String::from_utf8_lossy(&out.stderr)
        .lines()
        .filter(|l| l.contains("transferring control:"))
        .count();
    (out, n)
}

#[test]
fn learn_starts_once_more_with_huge_pages_and_plans_the_same_path() {
    let dir = tempfile::tempdir().unwrap();
    // A space in the folder: the second start gets the arguments as they were.
    let task_dir = dir.path().join("a task");
    std::fs::create_dir(&task_dir).unwrap();
    std::fs::write(
        task_dir.join("d.csv"),
        "t,x,y\n0,0.1,0.5\n1,0.5,0.6\n2,0.9,0.5\n",
    )
    .unwrap();
    std::fs::write(
        task_dir.join("t.toml"),
        "[space]\ncolumns = [\"x\", \"y\"]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\n\
         cell = 0.02\n\n[learning]\naoi = 0.05\ndemonstrations = [\"d.csv\"]\n",
    )
    .unwrap();
    let learn = |out: &str, tunables| {
        let task = task_dir.join("t.toml");
        let args = ["learn", task.to_str().unwrap(), "--out", out, "--no-maps"];
        let (o, n) = starts(dir.path(), &args, tunables);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (
            std::fs::read(dir.path().join(out).join("path.csv")).unwrap(),
            n,
        )
    };
    let (restarted, n) = learn("with", None);
    assert_eq!(n, 2, "started {n} times with GLIBC_TUNABLES unset");
    let (kept, n) = learn("other", Some("glibc.malloc.arena_max=4"));
    assert_eq!(n, 2, "started {n} times with another tunable set");
    // The user's own setting is kept, and no second start is made.
    let (plain, n) = learn("without", Some("glibc.malloc.hugetlb=0"));
    assert_eq!(n, 1, "started {n} times with glibc.malloc.hugetlb=0");
    assert!(!plain.is_empty());
    assert_eq!(restarted, plain);
    assert_eq!(kept, plain);
}

#[test]
fn only_the_commands_that_solve_maps_start_again() {
    let dir = tempfile::tempdir().unwrap();
    let solve = [
        "solve",
        "--speed",
        "missing.npy",
        "--source",
        "0,0",
        "--out",
        "t.npy",
    ];
    for (args, expected) in [
        (&["learn", "missing.toml"][..], 2),
        (&["plan", "missing.toml", "--start", "0,0"], 2),
        (&solve, 2),
        (&["replay", "missing.toml"], 1),
    ] {
        // A missing file: the error comes after the second start, and names it.
        let (out, n) = starts(dir.path(), args, None);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}: {stderr}");
        assert!(stderr.contains("missing."), "{args:?}: {stderr}");
        assert_eq!(n, expected, "{args:?}: {stderr}");
    }
    // `--help` ends before any second start.
    let (out, n) = starts(dir.path(), &["learn", "--help"], None);
    assert!(out.status.success());
    assert_eq!(n, 1);
}
