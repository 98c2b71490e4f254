//! `marcha learn` end to end on a retaught task (`learning.forget`): it says each
//! demonstration's weight, oldest first.

// Tests may unwrap: a failure here is a failing test, not a user's bad input.
#![allow(clippy::unwrap_used)]

use std::process::Command;

#[test]
fn learn_lists_each_demonstrations_weight() {
    let dir = tempfile::tempdir().unwrap();
    let line = |end: f64| format!("t,x,y\n0,0.1,0.5\n1,0.5,0.5\n2,0.9,{end}\n");
    std::fs::write(dir.path().join("old.csv"), line(0.3)).unwrap();
    std::fs::write(dir.path().join("new.csv"), line(0.7)).unwrap();
    std::fs::write(
        dir.path().join("t.toml"),
        "[space]\ncolumns = [\"x\", \"y\"]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\n\
         cell = 0.02\n\n[learning]\naoi = 0.05\nforget = 0.25\n\
         demonstrations = [\"old.csv\", \"new.csv\"]\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_marcha"))
        .current_dir(dir.path())
        .args(["learn", "t.toml", "--out", "out", "--no-maps"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(
            "forget    0.25 (weights, oldest first):\n  0.2500  old.csv\n  1.0000  new.csv\n"
        ),
        "{stdout}"
    );
}
