//! `marcha solve` end to end: the binary on real `.npy` files, good and bad.

// Tests may unwrap: a failure here is a failing test, not a user's bad input.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

/// A v1.0 `.npy` file with the given header dict and payload.
fn npy_bytes(dict: &str, payload: &[u8]) -> Vec<u8> {
    let mut header = dict.to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(payload);
    out
}

fn f64_npy(path: &Path, shape: &str, values: &[f64], descr: &str, fortran: bool) {
    let dict = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    let payload: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, npy_bytes(&dict, &payload)).unwrap();
}

fn solve(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marcha"))
        .arg("solve")
        .args(args)
        .output()
        .unwrap()
}

/// Runs a solve that must fail; returns its stderr after checking it names `want`.
fn fails(args: &[&str], want: &str) -> String {
    let out = solve(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "{args:?} succeeded");
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(
        err.contains(want),
        "{args:?}: stderr lacks `{want}`:\n{err}"
    );
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    err
}

#[test]
fn solves_a_grid_and_prints_the_time() {
    let dir = tempfile::tempdir().unwrap();
    let speed = dir.path().join("speed.npy");
    let out = dir.path().join("t.npy");
    f64_npy(&speed, "(3, 5)", &[2.0; 15], "<f8", false);
    let o = solve(&[
        "--speed",
        speed.to_str().unwrap(),
        "--source",
        "1,0",
        "--cell",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ms: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("solve_ms "))
        .unwrap()
        .parse()
        .unwrap();
    assert!((0.0..10_000.0).contains(&ms));
    let t = fmm::npy::read_npy(&out).unwrap();
    assert_eq!(t.shape(), &[3, 5]);
    // Along the row of the source: 0.5 m cells at 2 m/s.
    assert_eq!(&t.data()[5..10], &[0.0, 0.25, 0.5, 0.75, 1.0]);
}

#[test]
fn the_default_solver_is_the_block_solver_and_agrees_with_fast_marching() {
    // A map with a wall and varying speed: the default must be the block solver (bit for
    // bit) and within the documented bound of Fast Marching.
    let dir = tempfile::tempdir().unwrap();
    let speed = dir.path().join("speed.npy");
    let (rows, cols) = (30, 41);
    let values: Vec<f64> = (0..rows * cols)
        .map(|f| {
            let (r, c) = (f / cols, f % cols);
            if c == 20 && r < rows - 3 {
                0.0
            } else {
                0.2 + 0.8 * ((r as f64 * 0.3).sin() * (c as f64 * 0.2).cos()).abs()
            }
        })
        .collect();
    f64_npy(&speed, &format!("({rows}, {cols})"), &values, "<f8", false);
    let run = |solver: Option<&str>| {
        let out = dir
            .path()
            .join(format!("t-{}.npy", solver.unwrap_or("default")));
        let mut args = vec![
            "--speed",
            speed.to_str().unwrap(),
            "--source",
            "2,3",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(s) = solver {
            args.extend(["--solver", s]);
        }
        let o = solve(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        fmm::npy::read_npy(&out).unwrap()
    };
    let default = run(None);
    // The default is `auto`, which is the block solver at first order on a 2-D map.
    assert_eq!(default.data(), run(Some("auto")).data());
    assert_eq!(default.data(), run(Some("blocks")).data());
    let reference = run(Some("fmm"));
    for (a, b) in default.data().iter().zip(reference.data()) {
        if b.is_infinite() {
            assert!(a.is_infinite());
        } else {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} {b}");
        }
    }
}

#[test]
fn every_bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let out = p("t.npy");
    let good = p("good.npy");
    f64_npy(Path::new(&good), "(4, 4)", &[1.0; 16], "<f8", false);
    let mut walled = vec![1.0; 16];
    walled[5] = 0.0;
    let wall = p("wall.npy");
    f64_npy(Path::new(&wall), "(4, 4)", &walled, "<f8", false);
    let mut negative = vec![1.0; 16];
    negative[6] = -1.0;
    let neg = p("neg.npy");
    f64_npy(Path::new(&neg), "(4, 4)", &negative, "<f8", false);
    let mut nans = vec![1.0; 16];
    nans[15] = f64::NAN;
    let nan = p("nan.npy");
    f64_npy(Path::new(&nan), "(4, 4)", &nans, "<f8", false);
    let fortran = p("fortran.npy");
    f64_npy(Path::new(&fortran), "(4, 4)", &[1.0; 16], "<f8", true);
    let ints = p("ints.npy");
    f64_npy(Path::new(&ints), "(4, 4)", &[1.0; 16], "<i8", false);

    let run = |speed: &str, source: &str| -> Vec<String> {
        ["--speed", speed, "--source", source, "--out", &out]
            .iter()
            .map(|s| s.to_string())
            .collect()
    };
    let check = |args: Vec<String>, want: &str| {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&refs, want)
    };
    check(run(&p("missing.npy"), "0,0"), "missing.npy");
    check(run(&ints, "0,0"), "dtype is <i8");
    check(run(&fortran, "0,0"), "Fortran order");
    check(run(&good, "4,0"), "outside the grid");
    check(run(&good, "1,2,3"), "has 3 indices but the grid has 2 axes");
    check(run(&good, "1,x"), "`x` is not a cell index");
    check(run(&good, "1,-1"), "`-1` is not a cell index");
    check(run(&wall, "1,1"), "speed 0");
    check(run(&neg, "0,0"), "[1, 2] is negative");
    check(run(&nan, "0,0"), "[3, 3] is NaN");
    let mut bad_solver = run(&good, "0,0");
    bad_solver.extend(["--solver".to_string(), "magic".to_string()]);
    check(bad_solver, "unknown solver `magic`");
    let mut bad_cell = run(&good, "0,0");
    bad_cell.push("--cell=-1".to_string());
    check(bad_cell, "--cell -1");
    assert!(!Path::new(&out).exists(), "a failed solve wrote its output");
}

#[test]
fn threads_share_the_wave_and_give_the_same_times() {
    // 200 x 150 cells: 130 blocks of the block solver, enough for two threads.
    let dir = tempfile::tempdir().unwrap();
    let speed = dir.path().join("speed.npy");
    let (rows, cols) = (200, 150);
    let values: Vec<f64> = (0..rows * cols)
        .map(|f| {
            let (r, c) = (f / cols, f % cols);
            if r == 100 && c > 10 {
                0.0
            } else {
                0.1 + 0.9 * ((r as f64 * 0.13).sin() * (c as f64 * 0.07).cos()).abs()
            }
        })
        .collect();
    f64_npy(&speed, &format!("({rows}, {cols})"), &values, "<f8", false);
    let run = |threads: &str| {
        let out = dir.path().join(format!("t-{threads}.npy"));
        let o = Command::new(env!("CARGO_BIN_EXE_marcha"))
            .args(["--threads", threads, "solve", "--speed"])
            .arg(&speed)
            .args(["--source", "190,140", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        fmm::npy::read_npy(&out).unwrap()
    };
    let one = run("1");
    let two = run("2");
    for (a, b) in one.data().iter().zip(two.data()) {
        if a.is_infinite() {
            assert!(b.is_infinite());
        } else {
            assert!((a - b).abs() <= 1e-15 * a.abs().max(1.0), "{a} {b}");
        }
    }
    assert!(one.data()[0].is_finite() && one.data()[0] > 1.0);
    // No threads is a usage error that names the option.
    let o = Command::new(env!("CARGO_BIN_EXE_marcha"))
        .args(["solve", "--threads", "0", "--speed"])
        .arg(&speed)
        .args(["--source", "1,1", "--out"])
        .arg(dir.path().join("t0.npy"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--threads"), "{err}");
    assert!(!dir.path().join("t0.npy").exists());
}
