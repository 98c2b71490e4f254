//! `candump -L` on the test interface into a pipe, read back with the kernel's time stamps.
//! candump's output stays block-buffered (4 KiB, about 110 lines, per write): line-buffered
//! (`stdbuf -oL`, as this was) it made one write per frame at the bus's 6,000 frames/s (candump
//! then took 31-35 % of a TCG guest's CPU; 22-28 % block-buffered). Nothing reads the log before the
//! capture stops (SIGINT: candump flushes and exits). Every capture has a 4 MiB socket receive buffer (candump `-r`,
//! forced as root: the guest runs the tests as root) and reports lost frames (`-d`): at the
//! bus's 6,000 frames/s the default buffer holds some 30 ms, and a capture descheduled longer
//! than that on a loaded machine would otherwise lose frames without a word. A capture that
//! lost some fails to parse (see [`crate::buslog::parse_candump`]).

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use canopen::{CanBus, CanFrame};

use crate::buslog::{LoggedFrame, parse_candump};
use crate::process::Process;
use crate::{E2eError, vcan};

/// The frame a capture sends to see itself running: not a CANopen COB-ID the arm uses (the
/// master's heartbeat is 0x77F, LSS 0x7E4/0x7E5); filtered out of the log.
pub const MARKER_ID: u32 = 0x7FF;

/// candump's options before the interface: drop monitoring and the receive buffer, bytes.
const OPTIONS: [&str; 3] = ["-d", "-r", "4194304"];

/// A running capture.
#[derive(Debug)]
pub struct Candump {
    process: Process,
    iface: String,
}

impl Candump {
    /// Starts the capture and returns once it logged a marker frame, so nothing sent after
    /// this returns is missed. It sends markers every millisecond until candump's first block
    /// of output (a hundred markers or so) shows one.
    pub fn start(timeout: Duration) -> Result<Candump, E2eError> {
        let iface = vcan::iface();
        let mut command = Command::new("candump");
        command.arg("-L").args(OPTIONS).arg(&iface);
        let mut process = Process::spawn(command)?;
        let mut bus = vcan::open()?;
        let marker = CanFrame::from_raw(MARKER_ID, &[0xE2, 0xE0]).map_err(|e| E2eError::Bus {
            iface: iface.clone(),
            message: e.to_string(),
        })?;
        let needle = format!("{iface} {MARKER_ID:03X}#");
        let deadline = Instant::now() + timeout;
        loop {
            bus.send(&marker).map_err(|e| E2eError::Bus {
                iface: iface.clone(),
                message: format!("sending the capture's marker frame: {e}"),
            })?;
            match process.wait_for_line(&needle, Duration::from_millis(1)) {
                Ok(_) => break,
                Err(E2eError::Timeout { .. }) if Instant::now() < deadline => {}
                Err(E2eError::Timeout {
                    program, output, ..
                }) => {
                    return Err(E2eError::Timeout {
                        what: "candump logging its marker frame (is can-utils installed?)".into(),
                        program,
                        after: timeout,
                        output,
                    });
                }
                Err(e) => return Err(e),
            }
        }
        Ok(Candump { process, iface })
    }

    /// The candump process's id (for its scheduler times).
    pub fn pid(&self) -> u32 {
        self.process.pid()
    }

    /// Stops the capture (SIGINT: candump flushes and exits) and returns the frames logged,
    /// markers left out.
    pub fn stop(mut self) -> Result<Vec<LoggedFrame>, E2eError> {
        self.process.signal("INT")?;
        self.process.wait(Duration::from_secs(10))?;
        let text: Vec<String> = self
            .process
            .output()
            .into_iter()
            .filter(|l| !l.starts_with("stderr: "))
            .collect();
        let frames = parse_candump(&text.join("\n"), Path::new("<candump -L>"), &self.iface)?;
        Ok(frames.into_iter().filter(|f| f.id != MARKER_ID).collect())
    }
}
