//! The payload and tool-speed options of `marcha sim` and `marcha pendant`: bad values are
//! refused by name before anything starts (no bus, no terminal needed).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers outside #[test] fns

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_marcha");
const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// Runs `marcha args`, which must fail, and returns its stderr.
fn refused(args: &[&str]) -> String {
    let out = Command::new(BIN)
        .args(args)
        .current_dir(ROOT)
        .output()
        .unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_payloads_and_tool_speeds_are_refused_by_name() {
    let sim = |extra: &[&str]| {
        let mut args = vec!["sim", "--iface", "no-such-can9"];
        args.extend_from_slice(extra);
        refused(&args)
    };
    let e = sim(&["--payload-mass=-1"]);
    assert!(
        e.contains("--payload-mass: payload mass: -1 kg: must be finite and non-negative"),
        "{e}"
    );
    let e = sim(&["--payload-mass", "1", "--payload-com", "0,0,5"]);
    assert!(
        e.contains("--payload-mass: payload com: [0, 0, 5] m"),
        "{e}"
    );
    let e = sim(&["--payload-mass", "1", "--payload-com", "0,0"]);
    assert!(e.contains("three finite numbers X,Y,Z in metres"), "{e}");
    let e = sim(&["--payload-com", "0,0,0.1"]);
    assert!(e.contains("--payload-mass"), "the com needs a mass: {e}");
    // A good payload gets as far as the bus.
    let e = sim(&["--payload-mass", "1.5", "--payload-com", "0,0,0.06"]);
    assert!(e.contains("no-such-can9"), "{e}");

    let e = refused(&["pendant", "--tool-speed", "0"]);
    assert!(
        e.contains("--tool-speed 0: give a positive speed in m/s"),
        "{e}"
    );
    let e = refused(&["pendant", "--sim-payload-mass", "nan"]);
    assert!(
        e.contains("--sim-payload-mass: payload mass: NaN kg"),
        "{e}"
    );
    let e = refused(&["pendant", "--iface", "can0", "--sim-payload-mass", "1"]);
    assert!(e.contains("cannot be used with"), "{e}");
}
