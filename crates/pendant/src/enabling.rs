//! The enabling (deadman) key as the terminal reports it, and whether the pendant holds it.
//!
//! A terminal that speaks the kitty keyboard protocol reports press, repeat and release: the
//! key is held from its press to its release. Any other terminal reports only presses, and a
//! held key as a first press followed, after the terminal's auto-repeat delay (250 to 660 ms;
//! X11's default is 660 ms), by repeats at its repeat rate. There the key counts as held for
//! a grace period after a first press, longer than those delays, and then for a short gap
//! after each repeat. The pendant refreshes the arm's enabling every UI tick while the key
//! is held and releases it when it is not, so the arm's own enabling timeout is only the
//! safety net for a pendant that stops.

use std::time::Duration;

use crossterm::event::{KeyCode, KeyEventKind};

/// How the terminal reports keys: what the status bar names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyReports {
    /// Press, repeat and release events (the kitty keyboard protocol is active).
    PressRelease,
    /// Presses only; a held key shows as its auto-repeat.
    RepeatTiming,
}

impl std::fmt::Display for KeyReports {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            KeyReports::PressRelease => "press/release",
            KeyReports::RepeatTiming => "repeat-timing",
        })
    }
}

/// The default grace after a first press before the terminal's first repeat must arrive:
/// above X11's 660 ms auto-repeat delay, the longest of the common defaults.
pub const DEFAULT_REPEAT_GRACE: Duration = Duration::from_millis(700);

/// One enabling key that is down (the Enter key, or a jog key in simulation).
#[derive(Debug, Clone, Copy)]
struct Down {
    code: KeyCode,
    /// When its press or repeat was last seen.
    last: Duration,
    /// A repeat was seen since the press.
    repeated: bool,
}

/// The enabling keys that are down, and how long each counts as held without news.
#[derive(Debug, Clone)]
pub(crate) struct EnablingKey {
    reports: KeyReports,
    /// After a press, before the first repeat.
    grace: Duration,
    /// After a repeat.
    gap: Duration,
    down: Vec<Down>,
}

impl EnablingKey {
    /// Keys reported as `reports`; `grace` for the first repeat, then `gap` between repeats.
    pub(crate) fn new(reports: KeyReports, grace: Duration, gap: Duration) -> EnablingKey {
        EnablingKey {
            reports,
            grace,
            gap,
            down: Vec::new(),
        }
    }

    pub(crate) fn reports(&self) -> KeyReports {
        self.reports
    }

    pub(crate) fn grace(&self) -> Duration {
        self.grace
    }

    pub(crate) fn gap(&self) -> Duration {
        self.gap
    }

    /// A key event of an enabling key at `now`.
    pub(crate) fn event(&mut self, code: KeyCode, kind: KeyEventKind, now: Duration) {
        let held = self.is_held_key(code, now);
        self.down.retain(|d| d.code != code);
        let repeated = match (self.reports, kind) {
            (_, KeyEventKind::Release) => return,
            (KeyReports::PressRelease, KeyEventKind::Repeat) => true,
            (KeyReports::PressRelease, KeyEventKind::Press) => false,
            // Without event types every event is a "press": one that comes while the key
            // still counts as held is its repeat.
            (KeyReports::RepeatTiming, _) => held,
        };
        self.down.push(Down {
            code,
            last: now,
            repeated,
        });
    }

    /// Every key let go (the terminal lost focus, teach mode ended).
    pub(crate) fn release_all(&mut self) {
        self.down.clear();
    }

    /// Whether any enabling key counts as held at `now`; keys that no longer do are
    /// forgotten.
    pub(crate) fn update(&mut self, now: Duration) -> bool {
        let (reports, grace, gap) = (self.reports, self.grace, self.gap);
        self.down.retain(|d| alive(reports, grace, gap, d, now));
        !self.down.is_empty()
    }

    fn is_held_key(&self, code: KeyCode, now: Duration) -> bool {
        self.down
            .iter()
            .any(|d| d.code == code && alive(self.reports, self.grace, self.gap, d, now))
    }
}

/// Whether `d` still counts as held at `now`. With releases reported a key is held until its
/// release, except that a key whose repeats stop for longer than the grace has lost its
/// release (a terminal that reports repeats keeps sending them while the key is down).
fn alive(reports: KeyReports, grace: Duration, gap: Duration, d: &Down, now: Duration) -> bool {
    let since = now.saturating_sub(d.last);
    match reports {
        KeyReports::PressRelease => !d.repeated || since <= grace,
        KeyReports::RepeatTiming if d.repeated => since <= gap,
        KeyReports::RepeatTiming => since <= grace,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ENTER: KeyCode = KeyCode::Enter;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// Held at each of `times` (ms) after the events `(ms, kind)`.
    fn check(reports: KeyReports, events: &[(u64, KeyEventKind)], times: &[(u64, bool)]) {
        let mut k = EnablingKey::new(reports, ms(700), ms(200));
        let mut events = events.iter().peekable();
        for &(t, want) in times {
            while let Some((at, kind)) = events.next_if(|(at, _)| *at <= t) {
                k.event(ENTER, *kind, ms(*at));
            }
            assert_eq!(k.update(ms(t)), want, "{reports} at {t} ms");
        }
    }

    use KeyEventKind::{Press, Release, Repeat};

    #[test]
    fn a_first_press_holds_through_the_terminals_repeat_delay() {
        // Repeats from 600 ms at 30 Hz, reported as presses.
        let mut events = vec![(0, Press)];
        events.extend((0..30).map(|i| (600 + 33 * i, Press)));
        let last = 600 + 33 * 29;
        check(
            KeyReports::RepeatTiming,
            &events,
            &[
                (100, true),
                (599, true),
                (700, true),
                (last, true),
                (last + 200, true),
                (last + 201, false),
            ],
        );
    }

    #[test]
    fn a_tap_holds_for_the_grace_and_no_longer() {
        check(
            KeyReports::RepeatTiming,
            &[(0, Press)],
            &[(700, true), (701, false)],
        );
    }

    #[test]
    fn with_releases_the_key_is_held_from_press_to_release() {
        check(
            KeyReports::PressRelease,
            &[(0, Press), (5000, Release)],
            &[(1000, true), (4999, true), (5000, false)],
        );
    }

    #[test]
    fn with_releases_repeats_that_stop_without_a_release_end_the_hold() {
        check(
            KeyReports::PressRelease,
            &[(0, Press), (500, Repeat), (530, Repeat)],
            &[(1000, true), (1230, true), (1231, false)],
        );
    }
}
