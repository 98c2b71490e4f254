//! The terminal teach pendant: teach, record, learn, preview and replay, on ratatui.
//!
//! The pendant sees the arm only through [`arm_interface::Arm`] (non-blocking requests and a state
//! snapshot) and, in simulation, a hand to push it with ([`SimControls`]). Planning runs on
//! a worker thread; the UI thread only samples, draws and queues.
//!
//! Keys (also on the help overlay, `?`):
//!
//! | key | action |
//! |-----|--------|
//! | Space | quick stop, at any time (always shown on the status bar) |
//! | c | clear a quick stop or fault |
//! | e | enable / disable the drives |
//! | t | teach mode (gravity compensated) on / off |
//! | Enter | enabling key: each press or key repeat keeps teach mode floating for the driver's enabling timeout; released, the arm holds |
//! | arrows, PgUp/PgDn | simulation: move the hand in x / z, y; in teach mode they also count as the enabling key (a terminal repeats only one held key) |
//! | r | record start / stop (`<session>/demo-NNN.csv`, written as taken by the driver's recorder; a `.part` left by a killed session is recovered at the next start) |
//! | s / o | save the session's task file / reload the session's demonstrations |
//! | l | learn (FM Learning) |
//! | `[` `]` / `{` `}` | aoi -/+ 5 mm / sat -/+ 0.05, relearning at once |
//! | p / g | preview / replay the path from the current pose |
//! | + / - | speed override |
//! | q, Ctrl-C | quit (the recording is finalised, the arm left holding) |

#![warn(missing_docs)]

mod app;
mod plane;
mod session;
pub mod sim;
mod take;
mod ui;
pub mod worker;

pub use app::{Action, App, KEYS, Level, LogLine, action_for};
pub use session::{Config, SessionError};
pub use sim::{JogDirection, JogError, SimControls};

/// Runs `app` in the terminal: raw mode and the alternate screen for the session, restored on
/// return and on panic (ratatui's hook).
pub fn run(app: &mut App) -> std::io::Result<()> {
    let mut terminal = ratatui::init();
    let result = app.run(&mut terminal);
    ratatui::restore();
    result
}
