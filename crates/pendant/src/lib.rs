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
//! | Enter | enabling key: teach mode floats while it is held, and holds once it is let go (see below) |
//! | arrows, PgUp/PgDn | simulation, in teach mode: move the hand in x / z, y; they also count as the enabling key (a terminal repeats only one held key); outside teach mode they do nothing and the log says why |
//! | x | discard the last demonstration recorded in this session (its file is moved to `<session>/discarded/`) |
//! | r | record start / stop (`<session>/demo-NNN.csv`, written as taken by the driver's recorder; a `.part` left by a killed session is recovered at the next start) |
//! | s / o | save the session's task file / reload the session's demonstrations |
//! | l | learn (FM Learning) |
//! | `[` `]` / `{` `}` | aoi -/+ 5 mm / sat -/+ 0.05, relearning at once |
//! | p / g | preview / replay the path from the current pose |
//! | + / - | speed override |
//! | w | payload: opens an input for the tool's load (`kg`, or `kg, x, y, z` with the centre of mass in the tool frame in mm); Enter sets it (refused while the arm floats: let go of the enabling key), Esc cancels. The tool pane shows the payload in effect and, while the arm floats and no jog key moves the hand, the tool's drift (`drift 12 mm/s down — payload wrong?`) |
//! | q, Ctrl-C | quit (the recording is finalised, the arm left holding) |

//!
//! The enabling key follows the terminal. Where it reports key releases (the kitty keyboard
//! protocol: kitty, foot, WezTerm, Ghostty, Alacritty), the arm floats from the press to the
//! release. Elsewhere a held key is a press, then after the terminal's auto-repeat delay a
//! stream of repeats: the key counts as held for a grace after the press (700 ms, `marcha
//! pendant --repeat-grace`), then for the teach `enabling_timeout` past each repeat. Either
//! way the pendant refreshes the arm's enabling every UI tick while the key is held and
//! releases it at once when it is not; the arm's own timeout is the safety net for a pendant
//! that stops. The status bar names the mode (`press/release` or `repeat-timing`).

#![warn(missing_docs)]

mod app;
mod enabling;
pub mod payload;
mod plane;
mod session;
pub mod sim;
mod take;
mod ui;
pub mod worker;

pub use app::{Action, App, KEYS, Level, LogLine, action_for};
pub use enabling::{DEFAULT_REPEAT_GRACE, KeyReports};
pub use session::{Config, SessionError};
pub use sim::{JogDirection, JogError, SimControls};

use crossterm::event::{
    DisableFocusChange, EnableFocusChange, KeyboardEnhancementFlags, PopKeyboardEnhancementFlags,
    PushKeyboardEnhancementFlags,
};
use crossterm::execute;
use crossterm::terminal::supports_keyboard_enhancement;

/// The keyboard enhancements asked of a terminal that has them. Event types alone are not
/// enough: the kitty protocol reports no release of Enter (nor of keys that type text, Space
/// among them) unless every key is an escape code, and alternate keys keep shifted keys
/// (`{`, `?`, `+`) themselves rather than Shift with their base key.
const KEYBOARD: KeyboardEnhancementFlags = KeyboardEnhancementFlags::DISAMBIGUATE_ESCAPE_CODES
    .union(KeyboardEnhancementFlags::REPORT_EVENT_TYPES)
    .union(KeyboardEnhancementFlags::REPORT_ALL_KEYS_AS_ESCAPE_CODES)
    .union(KeyboardEnhancementFlags::REPORT_ALTERNATE_KEYS);

/// Runs `app` in the terminal: raw mode and the alternate screen for the session, with key
/// press / repeat / release events where the terminal supports them, and focus changes;
/// all restored on return and on panic.
pub fn run(app: &mut App) -> std::io::Result<()> {
    let mut terminal = ratatui::init();
    // Asked in raw mode, before the loop reads events (the answer comes on the input).
    let enhanced = matches!(supports_keyboard_enhancement(), Ok(true))
        && execute!(std::io::stdout(), PushKeyboardEnhancementFlags(KEYBOARD)).is_ok();
    let focus = execute!(std::io::stdout(), EnableFocusChange).is_ok();
    // ratatui's hook (set by `init`) restores the screen; ours first puts the keyboard back.
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore_keyboard(enhanced, focus);
        previous(info);
    }));
    app.set_key_reports(if enhanced {
        KeyReports::PressRelease
    } else {
        KeyReports::RepeatTiming
    });
    let result = app.run(&mut terminal);
    restore_keyboard(enhanced, focus);
    ratatui::restore();
    result
}

fn restore_keyboard(enhanced: bool, focus: bool) {
    // Nothing more can be done about a terminal that does not take these.
    if enhanced {
        let _ = execute!(std::io::stdout(), PopKeyboardEnhancementFlags);
    }
    if focus {
        let _ = execute!(std::io::stdout(), DisableFocusChange);
    }
}
