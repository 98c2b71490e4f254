//! The payload on the pendant: the small input the `w` key opens (the mass in kg, optionally
//! the centre of mass in the tool frame in mm), how a payload reads on screen, and the drift
//! meter: while the arm floats in teach mode and no jog key moves the hand, how fast and which
//! way the tool moves by itself, from the published tool pose over the arm's own time stamps.
//! A floating arm that drifts is carrying another load than the one its g(q) counts.

use std::collections::VecDeque;
use std::fmt;
use std::time::Duration;

use arm_model::Payload;
use crossterm::event::KeyCode;

/// The longest text the input takes (a mass and three coordinates fit in far less).
const INPUT_MAX: usize = 48;

/// The payload input while it is open.
#[derive(Debug, Clone, PartialEq)]
pub struct PayloadInput {
    text: String,
}

/// What a key does to the input.
#[derive(Debug, Clone, PartialEq)]
pub enum InputStep {
    /// The text changed, or the key means nothing here; the input stays open.
    Editing,
    /// Enter on text that reads as a payload: request it.
    Submit(Payload),
    /// Enter on text that does not: say why; the input stays open.
    Invalid(String),
    /// Esc: closed, nothing requested.
    Cancel,
}

impl PayloadInput {
    /// An input holding `current`, as the operator would type it.
    pub fn new(current: &Payload) -> PayloadInput {
        let c = current.com * 1e3;
        let text = if c.iter().all(|v| *v == 0.0) {
            format!("{}", current.mass)
        } else {
            format!("{}, {}, {}, {}", current.mass, c.x, c.y, c.z)
        };
        PayloadInput { text }
    }

    /// The text typed so far.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// One key press (Space never reaches here: it is the quick stop).
    pub fn key(&mut self, code: KeyCode) -> InputStep {
        match code {
            KeyCode::Esc => InputStep::Cancel,
            KeyCode::Enter => match parse(&self.text) {
                Ok(p) => InputStep::Submit(p),
                Err(why) => InputStep::Invalid(why),
            },
            KeyCode::Backspace => {
                self.text.pop();
                InputStep::Editing
            }
            KeyCode::Char(c)
                if (c.is_ascii_digit() || matches!(c, '.' | ',' | '-' | 'e'))
                    && self.text.len() < INPUT_MAX =>
            {
                self.text.push(c);
                InputStep::Editing
            }
            _ => InputStep::Editing,
        }
    }
}

/// `kg` or `kg, x, y, z` (the centre of mass in the tool frame, mm) as a point mass in SI.
pub fn parse(text: &str) -> Result<Payload, String> {
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    let number = |s: &str, what: &str| -> Result<f64, String> {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{what} `{s}` is not a number"))
    };
    let mass = number(fields[0], "the mass")?;
    if mass < 0.0 {
        return Err(format!("a mass of {mass} kg is negative"));
    }
    let com = match fields.len() {
        1 => [0.0; 3],
        4 => [
            number(fields[1], "x")? * 1e-3,
            number(fields[2], "y")? * 1e-3,
            number(fields[3], "z")? * 1e-3,
        ],
        n => {
            return Err(format!(
                "{n} values: give the mass in kg, or the mass and x, y, z in mm"
            ));
        }
    };
    Ok(Payload::point(mass, com.into()))
}

/// `1.50 kg at (0, 0, 60) mm`, or `none` for a bare flange.
pub fn describe(p: &Payload) -> String {
    if p.mass == 0.0 {
        return "none".to_owned();
    }
    let c = p.com * 1e3;
    format!(
        "{:.2} kg at ({:.0}, {:.0}, {:.0}) mm",
        p.mass, c.x, c.y, c.z
    )
}

/// The span of tool positions the drift is taken over.
pub const DRIFT_WINDOW: Duration = Duration::from_millis(1000);
/// The shortest span a drift is given for.
pub const DRIFT_MIN_SPAN: Duration = Duration::from_millis(500);
/// Below this the arm counts as still, m/s.
pub const DRIFT_STILL: f64 = 0.002;

/// The tool's positions while the arm floats unguided, over the last [`DRIFT_WINDOW`].
#[derive(Debug, Clone, Default)]
pub struct DriftMeter {
    samples: VecDeque<(Duration, [f64; 3])>,
}

/// How the floating tool moves by itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drift {
    /// m/s in the arm's base frame (z up).
    pub velocity: [f64; 3],
}

impl DriftMeter {
    /// One published state: `tool` (m) at `time` on the arm's clock; `quiet` while the arm
    /// floats and no jog key moved the hand lately. Anything else starts the record afresh.
    pub fn observe(&mut self, time: Duration, tool: [f64; 3], quiet: bool) {
        if !quiet {
            self.samples.clear();
            return;
        }
        if self.samples.back().is_some_and(|(t, _)| *t >= time) {
            return;
        }
        self.samples.push_back((time, tool));
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| time.saturating_sub(*t) > DRIFT_WINDOW)
        {
            self.samples.pop_front();
        }
    }

    /// The drift over the record, once it spans [`DRIFT_MIN_SPAN`].
    pub fn drift(&self) -> Option<Drift> {
        let (&(t0, p0), &(t1, p1)) = (self.samples.front()?, self.samples.back()?);
        let span = t1.saturating_sub(t0);
        if span < DRIFT_MIN_SPAN {
            return None;
        }
        let dt = span.as_secs_f64();
        Some(Drift {
            velocity: std::array::from_fn(|i| (p1[i] - p0[i]) / dt),
        })
    }
}

impl Drift {
    /// m/s
    pub fn speed(&self) -> f64 {
        self.velocity.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    /// Mostly up or down: what a payload the model gets wrong does to a floating arm.
    pub fn vertical(&self) -> bool {
        self.velocity[2].abs() >= 0.7 * self.speed()
    }

    /// `down`, `up`, or the axis it moves along most (`+x`, `-y`, ...).
    pub fn direction(&self) -> &'static str {
        let v = self.velocity;
        let axis = (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(2);
        match (axis, v[axis] >= 0.0) {
            (2, false) => "down",
            (2, true) => "up",
            (0, true) => "+x",
            (0, false) => "-x",
            (_, true) => "+y",
            (_, false) => "-y",
        }
    }
}

/// `drift 12 mm/s down — payload wrong? (w)`, or `no drift (below 2 mm/s)`.
impl fmt::Display for Drift {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let speed = self.speed();
        if speed < DRIFT_STILL {
            return write!(f, "no drift (below {:.0} mm/s)", DRIFT_STILL * 1e3);
        }
        write!(f, "drift {:.0} mm/s {}", speed * 1e3, self.direction())?;
        if self.vertical() {
            write!(f, " — payload wrong? (w)")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_reads_a_mass_or_a_mass_and_a_centre_of_mass_in_mm() {
        let p = parse("1.5").unwrap();
        assert_eq!((p.mass, p.com.norm()), (1.5, 0.0));
        let p = parse(" 2 , 0, -10, 60 ").unwrap();
        assert_eq!(p.mass, 2.0);
        assert!((p.com - nalgebra::Vector3::new(0.0, -0.01, 0.06)).norm() < 1e-15);
        assert_eq!(describe(&p), "2.00 kg at (0, -10, 60) mm");
        assert_eq!(describe(&Payload::default()), "none");
        for (bad, why) in [
            ("", "the mass `` is not a number"),
            ("-1", "a mass of -1 kg is negative"),
            (
                "1, 2",
                "2 values: give the mass in kg, or the mass and x, y, z in mm",
            ),
            ("1, 0, x, 0", "y `x` is not a number"),
        ] {
            assert_eq!(parse(bad).unwrap_err(), why, "{bad}");
        }
        // Typing: prefilled with the payload in effect, Backspace, Enter, Esc.
        let mut input = PayloadInput::new(&Payload::point(2.0, [0.0, 0.0, 0.06].into()));
        assert_eq!(input.text(), "2, 0, 0, 60");
        let mut input2 = PayloadInput::new(&Payload::default());
        assert_eq!(input2.text(), "0");
        input2.key(KeyCode::Backspace);
        for c in "1.2x5".chars() {
            assert_eq!(input2.key(KeyCode::Char(c)), InputStep::Editing);
        }
        assert_eq!(input2.text(), "1.25", "letters are not taken");
        assert!(matches!(input2.key(KeyCode::Enter), InputStep::Submit(p) if p.mass == 1.25));
        for _ in 0..20 {
            input.key(KeyCode::Backspace);
        }
        assert!(matches!(input.key(KeyCode::Enter), InputStep::Invalid(_)));
        assert_eq!(input.key(KeyCode::Esc), InputStep::Cancel);
    }

    #[test]
    fn the_drift_is_the_tools_motion_over_the_last_second_while_quiet() {
        let ms = Duration::from_millis;
        let mut m = DriftMeter::default();
        // 12 mm/s down, sampled every 20 ms.
        for k in 0..30u64 {
            m.observe(ms(20 * k), [0.5, 0.1, 0.3 - 0.012 * 0.02 * k as f64], true);
        }
        let d = m.drift().unwrap();
        assert!((d.speed() - 0.012).abs() < 1e-9);
        assert_eq!(d.to_string(), "drift 12 mm/s down — payload wrong? (w)");
        // Sideways: no payload hint.
        let side = Drift {
            velocity: [0.0, -0.02, 0.001],
        };
        assert_eq!(side.to_string(), "drift 20 mm/s -y");
        let still = Drift {
            velocity: [0.0005, 0.0, -0.001],
        };
        assert_eq!(still.to_string(), "no drift (below 2 mm/s)");
        // A jog (not quiet) starts afresh; too short a record gives nothing.
        m.observe(ms(620), [0.5, 0.1, 0.3], false);
        assert!(m.drift().is_none());
        for k in 0..20u64 {
            m.observe(ms(640 + 20 * k), [0.5, 0.1, 0.3], true);
        }
        assert!(m.drift().is_none(), "0.38 s is too short");
        for k in 20..80u64 {
            m.observe(ms(640 + 20 * k), [0.5, 0.1, 0.3], true);
        }
        assert!(m.drift().unwrap().speed() < 1e-12);
        assert!(m.samples.len() <= 51, "only the last second is kept");
    }
}
