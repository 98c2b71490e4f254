//! Child processes the tests start: `marcha sim` (the simulated arm as its own CAN node) and
//! the tools around it. Their output is collected line by line as it comes, so a test can
//! wait for a line (the sim's ready line) with a deadline and show everything on failure.
//! A process still running when its handle drops is killed and reaped.

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::{E2eError, arm_config_path, vcan, workspace_root};

/// How often waits look at a child's output.
const POLL: Duration = Duration::from_millis(5);

/// The `marcha` binary: `MARCHA_BIN`, else `marcha` in the target directory the running test
/// binary was built into (`target/debug/deps/NAME-HASH` → `target/debug/marcha`).
pub fn marcha_binary() -> Result<PathBuf, E2eError> {
    if let Some(p) = std::env::var_os("MARCHA_BIN") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(E2eError::NoBinary {
                tried: format!("{} (MARCHA_BIN)", p.display()),
            })
        };
    }
    let exe = std::env::current_exe().map_err(|source| E2eError::Io {
        path: PathBuf::from("/proc/self/exe"),
        op: "find the test binary",
        source,
    })?;
    let guess = exe
        .parent()
        .and_then(|deps| deps.parent())
        .map(|dir| dir.join("marcha"));
    match guess {
        Some(p) if p.is_file() => Ok(p),
        Some(p) => Err(E2eError::NoBinary {
            tried: format!(
                "{} (next to the test binary; MARCHA_BIN unset)",
                p.display()
            ),
        }),
        None => Err(E2eError::NoBinary {
            tried: format!("the parent of {}", exe.display()),
        }),
    }
}

/// A running child with its output collected.
#[derive(Debug)]
pub struct Process {
    program: String,
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
    readers: Vec<JoinHandle<()>>,
    status: Option<ExitStatus>,
}

fn collect(
    stream: impl Read + Send + 'static,
    prefix: &'static str,
    lines: Arc<Mutex<Vec<String>>>,
) -> JoinHandle<()> {
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            lines
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .push(format!("{prefix}{line}"));
        }
    })
}

impl Process {
    /// Starts `command` with stdin from /dev/null and stdout/stderr collected (stderr lines
    /// are prefixed `stderr: `).
    pub fn spawn(mut command: Command) -> Result<Process, E2eError> {
        let program = format!(
            "{} {}",
            command.get_program().to_string_lossy(),
            command
                .get_args()
                .map(|a| a.to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join(" ")
        );
        let mut child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| E2eError::Spawn {
                program: program.clone(),
                source,
            })?;
        let lines = Arc::new(Mutex::new(Vec::new()));
        let mut readers = Vec::new();
        if let Some(out) = child.stdout.take() {
            readers.push(collect(out, "", Arc::clone(&lines)));
        }
        if let Some(err) = child.stderr.take() {
            readers.push(collect(err, "stderr: ", Arc::clone(&lines)));
        }
        Ok(Process {
            program,
            child,
            lines,
            readers,
            status: None,
        })
    }

    /// The command line, for messages.
    pub fn program(&self) -> &str {
        &self.program
    }

    /// The child's OS process id (what [`Process::signal`] passes to `kill`).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Everything printed so far, one line per entry.
    pub fn output(&self) -> Vec<String> {
        self.lines
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    fn output_text(&self) -> String {
        self.output().join("\n")
    }

    /// Whether it has exited (and with what), without waiting.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// Waits until a line containing `needle` is printed; fails when the process exits first
    /// or `timeout` passes.
    pub fn wait_for_line(&mut self, needle: &str, timeout: Duration) -> Result<String, E2eError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(line) = self.output().into_iter().find(|l| l.contains(needle)) {
                return Ok(line);
            }
            if let Some(status) = self.exited() {
                // Let the readers drain what was printed last.
                std::thread::sleep(Duration::from_millis(50));
                if let Some(line) = self.output().into_iter().find(|l| l.contains(needle)) {
                    return Ok(line);
                }
                return Err(E2eError::Exited {
                    program: self.program.clone(),
                    status: status.to_string(),
                    what: format!("printing `{needle}`"),
                    output: self.output_text(),
                });
            }
            if Instant::now() >= deadline {
                return Err(E2eError::Timeout {
                    what: format!("a line with `{needle}`"),
                    program: self.program.clone(),
                    after: timeout,
                    output: self.output_text(),
                });
            }
            std::thread::sleep(POLL);
        }
    }

    /// Sends `signal` (a name such as `TERM`, `INT`) with the `kill` tool.
    pub fn signal(&mut self, signal: &str) -> Result<(), E2eError> {
        if self.exited().is_some() {
            return Ok(());
        }
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(self.pid().to_string())
            .status()
            .map_err(|source| E2eError::Spawn {
                program: "kill".into(),
                source,
            })?;
        if status.success() || self.exited().is_some() {
            Ok(())
        } else {
            Err(E2eError::Exited {
                program: format!("kill -{signal} {}", self.pid()),
                status: status.to_string(),
                what: "delivering the signal".into(),
                output: String::new(),
            })
        }
    }

    /// SIGKILL at once (no clean-up in the child), then reap it.
    pub fn kill(&mut self) -> Result<(), E2eError> {
        if self.exited().is_none() {
            self.child.kill().map_err(|source| E2eError::Io {
                path: PathBuf::from(&self.program),
                op: "SIGKILL",
                source,
            })?;
        }
        self.wait(Duration::from_secs(10)).map(|_| ())
    }

    /// Waits for the exit at most `timeout` (then SIGKILL and an error); returns the status.
    pub fn wait(&mut self, timeout: Duration) -> Result<ExitStatus, E2eError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.exited() {
                for r in self.readers.drain(..) {
                    let _ = r.join();
                }
                return Ok(s);
            }
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return Err(E2eError::Timeout {
                    what: "exiting".into(),
                    program: self.program.clone(),
                    after: timeout,
                    output: self.output_text(),
                });
            }
            std::thread::sleep(POLL);
        }
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if self.exited().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// `marcha sim --iface IFACE --arm config/arm/manfred.toml EXTRA...`, started in the
/// workspace root; returns once it printed its ready line.
#[derive(Debug)]
pub struct SimProcess {
    /// The running `marcha sim`, its output collected.
    pub process: Process,
    /// The ready line.
    pub ready: String,
}

/// The ready line's prefix (crates/marcha/src/cmd/sim.rs).
pub const READY: &str = "marcha sim: ready on";

impl SimProcess {
    /// Starts the simulator with `extra` arguments after the fixed ones (and
    /// `--physics-rate $MARCHA_E2E_PHYSICS_RATE` when that is set; on the CPUs in
    /// `$MARCHA_E2E_SIM_CPUS` and at SCHED_FIFO `$MARCHA_E2E_LOOP_PRIO` when those are set), and
    /// waits at most
    /// `timeout` for its [`READY`] line.
    pub fn start(extra: &[String], timeout: Duration) -> Result<SimProcess, E2eError> {
        // On the CPUs and at the priority tests/vcan/run-each.sh gives it (see there), through
        // `chrt` and `taskset`, which exec it: the same process id.
        let mut prefix: Vec<String> = Vec::new();
        if let Ok(prio) = std::env::var("MARCHA_E2E_LOOP_PRIO") {
            prefix.extend(["chrt".into(), "-f".into(), prio]);
        }
        if let Ok(cpus) = std::env::var("MARCHA_E2E_SIM_CPUS") {
            prefix.extend(["taskset".into(), "-c".into(), cpus]);
        }
        let binary = marcha_binary()?;
        let mut command = match prefix.split_first() {
            Some((program, args)) => {
                let mut c = Command::new(program);
                c.args(args).arg(binary);
                c
            }
            None => Command::new(binary),
        };
        command
            .current_dir(workspace_root())
            .arg("sim")
            .arg("--iface")
            .arg(vcan::iface())
            .arg("--arm")
            .arg(arm_config_path())
            .args(extra);
        // A slower physics rate for slow or emulated machines (see `marcha sim --help`).
        if let Some(hz) = std::env::var_os("MARCHA_E2E_PHYSICS_RATE") {
            command.arg("--physics-rate").arg(hz);
        }
        let mut process = Process::spawn(command)?;
        let ready = process.wait_for_line(READY, timeout)?;
        Ok(SimProcess { process, ready })
    }

    /// SIGTERM (the sim prints its summary and exits 0); returns its whole output.
    pub fn stop(mut self, timeout: Duration) -> Result<Vec<String>, E2eError> {
        self.process.signal("TERM")?;
        let status = self.process.wait(timeout)?;
        let output = self.process.output();
        if status.success() {
            Ok(output)
        } else {
            Err(E2eError::Exited {
                program: self.process.program().to_owned(),
                status: status.to_string(),
                what: "a clean stop on SIGTERM".into(),
                output: output.join("\n"),
            })
        }
    }
}
