//! Peer tools on the bus: Python scripts on python-canopen (PyPI, in the venv that
//! tests/interop/venv.sh makes before the vcan run) acting as a third-party master against
//! `marcha sim`, or as a third-party drive under our driver. The guest sees the host's files,
//! so the venv built on the host runs inside it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::process::Process;
use crate::{E2eError, workspace_root};

/// The venv's python: `MARCHA_INTEROP_PYTHON`, else `interop-venv/bin/python` in the target
/// directory the running test binary was built into (where tests/interop/venv.sh puts it).
pub fn python() -> Result<PathBuf, E2eError> {
    let tried = match std::env::var_os("MARCHA_INTEROP_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => {
            let exe = std::env::current_exe().map_err(|source| E2eError::Io {
                path: PathBuf::from("/proc/self/exe"),
                op: "find the test binary",
                source,
            })?;
            // target/debug/deps/NAME-HASH -> target/interop-venv/bin/python
            exe.ancestors()
                .nth(3)
                .map_or_else(PathBuf::new, |t| t.join("interop-venv/bin/python"))
        }
    };
    if tried.is_file() {
        Ok(tried)
    } else {
        Err(E2eError::NoPython {
            tried: tried.display().to_string(),
        })
    }
}

/// A script of tests/interop/.
pub fn script(name: &str) -> PathBuf {
    workspace_root().join("tests/interop").join(name)
}

/// A peer script running: `python SCRIPT ARGS` on the master's CPU and priority when
/// tests/vcan/run-each.sh set them (`MARCHA_E2E_MASTER_CPUS`, `MARCHA_E2E_LOOP_PRIO`: one CPU
/// per sender keeps its frames in order), its output collected.
pub fn spawn(python: &Path, script: &Path, args: &[String]) -> Result<Process, E2eError> {
    let mut argv: Vec<String> = Vec::new();
    if let Ok(prio) = std::env::var("MARCHA_E2E_LOOP_PRIO") {
        argv.extend(["chrt".into(), "-f".into(), prio]);
    }
    if let Ok(cpus) = std::env::var("MARCHA_E2E_MASTER_CPUS") {
        argv.extend(["taskset".into(), "-c".into(), cpus]);
    }
    argv.push(python.display().to_string());
    // Unbuffered: its lines arrive as it prints them.
    argv.push("-u".into());
    argv.push(script.display().to_string());
    argv.extend(args.iter().cloned());
    let mut command = Command::new(&argv[0]);
    command.args(&argv[1..]).current_dir(workspace_root());
    Process::spawn(command)
}

/// Waits for a peer script to end within `timeout`, printing its lines as they come; fails
/// unless it exits 0. Returns its output.
pub fn finish(mut p: Process, timeout: Duration) -> Result<Vec<String>, E2eError> {
    let deadline = Instant::now() + timeout;
    let mut shown = 0;
    let mut show = |p: &Process| {
        let lines = p.output();
        for l in lines.iter().skip(shown) {
            println!("  | {l}");
        }
        shown = lines.len();
    };
    loop {
        show(&p);
        if p.exited().is_some() || Instant::now() >= deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let left = deadline.saturating_duration_since(Instant::now());
    let status = p.wait(left.max(Duration::from_millis(10)))?;
    show(&p);
    if status.success() {
        Ok(p.output())
    } else {
        Err(E2eError::Exited {
            program: p.program().to_owned(),
            status: status.to_string(),
            what: "passing every check".into(),
            output: p.output().join("\n"),
        })
    }
}
