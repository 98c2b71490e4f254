//! The operator's hand: a spring-damper between the tool origin and a moving target, so a
//! kinesthetic demonstration can happen in simulation. The target follows a scripted
//! demonstration (a CSV path), the pendant's jog keys, or stays put. [`HandScript`] says when
//! a scripted hand takes hold and lets go, for a simulator run as its own process
//! (`marcha sim --hand DEMO.csv`), where no caller is there to set the target at the moment
//! teaching starts.

use std::path::Path;
use std::time::Duration;

use nalgebra::Vector3;

use crate::config::HandParams;
use crate::error::SimError;

/// A timed path for the hand: points (tool frame origin in the arm's root frame, m) at
/// times from the start of the demonstration (s), strictly increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    times: Vec<f64>,
    points: Vec<Vector3<f64>>,
}

impl Demonstration {
    /// A demonstration through `points` at `times` (s from its start).
    pub fn new(times: Vec<f64>, points: Vec<Vector3<f64>>) -> Result<Demonstration, SimError> {
        let bad = |line: usize, message: String| SimError::Script {
            path: "<demonstration>".into(),
            line: line as u64,
            message,
        };
        if times.is_empty() || times.len() != points.len() {
            return Err(bad(
                0,
                format!(
                    "{} times for {} points; need at least one of each, as many",
                    times.len(),
                    points.len()
                ),
            ));
        }
        for (i, w) in times.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(bad(
                    i + 2,
                    format!("time {} does not follow {}", w[1], w[0]),
                ));
            }
        }
        if let Some(i) = times
            .iter()
            .position(|t| !t.is_finite())
            .or_else(|| points.iter().position(|p| !p.iter().all(|x| x.is_finite())))
        {
            return Err(bad(i + 1, "not a finite number".into()));
        }
        Ok(Demonstration { times, points })
    }

    /// Reads a CSV with a header naming at least the columns `t`, `x`, `y`, `z` (s and m;
    /// other columns, such as the recorder's `q1..q6`, are ignored), one point per row.
    /// Times are taken relative to the first row's.
    pub fn from_csv(path: impl AsRef<Path>) -> Result<Demonstration, SimError> {
        let path = path.as_ref();
        let err = |line: u64, message: String| SimError::Script {
            path: path.to_owned(),
            line,
            message,
        };
        // The workspace's input policy: a regular file within the demonstration bound,
        // streamed row by row.
        let input =
            fileio::input::open(path, fileio::ReadLimit::DEMONSTRATION).map_err(SimError::Input)?;
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(input);
        let headers = reader.headers().map_err(|e| err(1, e.to_string()))?.clone();
        let col = |name: &str| {
            headers.iter().position(|h| h == name).ok_or_else(|| {
                err(
                    1,
                    format!(
                        "no `{name}` column in the header `{}`",
                        fileio::excerpt(&headers.iter().collect::<Vec<_>>().join(","))
                    ),
                )
            })
        };
        let (ct, cx, cy, cz) = (col("t")?, col("x")?, col("y")?, col("z")?);
        let mut times = Vec::new();
        let mut points = Vec::new();
        for record in reader.records() {
            let record = record.map_err(|e| {
                let line = e.position().map_or(0, |p| p.line());
                err(line, e.to_string())
            })?;
            let line = record.position().map_or(0, |p| p.line());
            let num = |c: usize, name: &str| -> Result<f64, SimError> {
                let s = record.get(c).unwrap_or("");
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        err(
                            line,
                            format!(
                                "column `{name}`: `{}` is not a finite number",
                                fileio::excerpt(s)
                            ),
                        )
                    })
            };
            let t = num(ct, "t")?;
            if let Some(&last) = times.last()
                && t.partial_cmp(&last) != Some(std::cmp::Ordering::Greater)
            {
                return Err(err(
                    line,
                    format!(
                        "t = {} does not follow {}",
                        fileio::Num(t),
                        fileio::Num(last)
                    ),
                ));
            }
            times.push(t);
            points.push(Vector3::new(num(cx, "x")?, num(cy, "y")?, num(cz, "z")?));
        }
        let Some(&t0) = times.first() else {
            return Err(err(1, "no rows after the header".into()));
        };
        for t in &mut times {
            *t -= t0;
        }
        Ok(Demonstration { times, points })
    }

    /// Length in time, s.
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// The point at `t` s (linear between rows, held before the first and after the last)
    /// and the path's velocity there.
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let n = self.times.len();
        let (Some(&first), Some(&last)) = (self.points.first(), self.points.last()) else {
            return (Vector3::zeros(), Vector3::zeros());
        };
        if n == 1 || t <= self.times[0] {
            return (first, Vector3::zeros());
        }
        if t >= self.times[n - 1] {
            return (last, Vector3::zeros());
        }
        let k = self.times.partition_point(|&x| x <= t).clamp(1, n - 1);
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        let (p0, p1) = (self.points[k - 1], self.points[k]);
        let v = (p1 - p0) / (t1 - t0);
        (p0 + v * (t - t0), v)
    }
}

/// What the hand does.
#[derive(Debug, Clone, PartialEq)]
pub enum HandTarget {
    /// The hand is off the arm: no force.
    Free,
    /// Holds the tool towards a fixed point (m, root frame).
    Hold(Vector3<f64>),
    /// Follows a demonstration from the moment it is set, then holds its last point.
    Script(Demonstration),
    /// Grabs the tool where it is and moves with the jog velocity (m/s).
    Jog(Vector3<f64>),
    /// Takes hold of the tool where it is now: holds it towards its own position, so the
    /// hand pulls nowhere whatever it held before (the pendant sends it when teaching starts).
    Grip,
    /// Moves the point held by this much (m): from the point the hand holds towards (where
    /// a jog or a script has it now), or from the tool when the hand was off. The pendant's
    /// jog keys send it.
    Nudge(Vector3<f64>),
    /// A push: takes hold of the tool where it is now, moves the point held by `by` (m)
    /// over `over` (a smooth cosine ramp from rest to rest), then lets go. A test pushes the
    /// tool off a replay with it.
    Push {
        /// How far the point held moves, m (root frame).
        by: Vector3<f64>,
        /// Over how long.
        over: Duration,
    },
}

#[derive(Debug, Clone)]
enum Mode {
    Free,
    Hold(Vector3<f64>),
    Script {
        demo: Demonstration,
        start: Duration,
    },
    Jog {
        at: Vector3<f64>,
        velocity: Vector3<f64>,
    },
    Push {
        from: Vector3<f64>,
        by: Vector3<f64>,
        start: Duration,
        over: Duration,
    },
}

/// The hand's state: its target and the force it last applied.
#[derive(Debug, Clone)]
pub struct Hand {
    params: HandParams,
    mode: Mode,
    /// Target position and velocity last evaluated.
    target: Option<(Vector3<f64>, Vector3<f64>)>,
    force: Vector3<f64>,
}

impl Hand {
    /// A hand off the arm.
    pub fn new(params: HandParams) -> Hand {
        Hand {
            params,
            mode: Mode::Free,
            target: None,
            force: Vector3::zeros(),
        }
    }

    /// Sets the target at time `now`, with the tool at `tool` (the grab point for jogging).
    pub fn set(&mut self, target: HandTarget, now: Duration, tool: Vector3<f64>) {
        self.mode = match target {
            HandTarget::Free => Mode::Free,
            HandTarget::Hold(p) => Mode::Hold(p),
            HandTarget::Script(demo) => Mode::Script { demo, start: now },
            HandTarget::Jog(velocity) => match &self.mode {
                // Keep the grab point when only the jog speed changes.
                Mode::Jog { at, .. } => Mode::Jog { at: *at, velocity },
                _ => Mode::Jog { at: tool, velocity },
            },
            HandTarget::Grip => Mode::Hold(tool),
            HandTarget::Push { by, over } => Mode::Push {
                from: tool,
                by,
                start: now,
                over,
            },
            HandTarget::Nudge(delta) => {
                let from = match &self.mode {
                    Mode::Free => tool,
                    Mode::Hold(p) => *p,
                    Mode::Jog { at, .. } => *at,
                    Mode::Script { demo, start } => {
                        demo.sample(now.saturating_sub(*start).as_secs_f64()).0
                    }
                    Mode::Push { from, by, .. } => from + by,
                };
                Mode::Hold(from + delta)
            }
        };
        if matches!(self.mode, Mode::Free) {
            self.target = None;
            self.force = Vector3::zeros();
        }
    }

    /// Whether the hand holds the arm.
    pub fn is_engaged(&self) -> bool {
        !matches!(self.mode, Mode::Free)
    }

    /// Target position and velocity last used, m and m/s.
    pub fn target(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        self.target
    }

    /// Force last applied to the tool, N (root frame).
    pub fn force(&self) -> Vector3<f64> {
        self.force
    }

    /// Moves the jog target on by `dt` s.
    pub fn advance(&mut self, dt: f64) {
        if let Mode::Jog { at, velocity } = &mut self.mode {
            *at += *velocity * dt;
        }
    }

    /// The force on the tool at `now` with the tool at `p` moving at `v`, N.
    pub fn force_at(&mut self, now: Duration, p: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let target = match &self.mode {
            Mode::Free => None,
            Mode::Hold(x) => Some((*x, Vector3::zeros())),
            Mode::Script { demo, start } => {
                Some(demo.sample(now.saturating_sub(*start).as_secs_f64()))
            }
            Mode::Jog { at, velocity } => Some((*at, *velocity)),
            Mode::Push {
                from,
                by,
                start,
                over,
            } => {
                let t = now.saturating_sub(*start).as_secs_f64();
                let span = over.as_secs_f64();
                if t >= span {
                    None
                } else {
                    let s = std::f64::consts::PI * t / span;
                    let at = from + by * (0.5 * (1.0 - s.cos()));
                    let v = by * (0.5 * std::f64::consts::PI / span * s.sin());
                    Some((at, v))
                }
            }
        };
        if target.is_none() && matches!(self.mode, Mode::Push { .. }) {
            // The push is over: the hand lets go.
            self.mode = Mode::Free;
        }
        self.target = target;
        let f = match target {
            None => Vector3::zeros(),
            Some((x, xd)) => {
                let f = (x - p) * self.params.stiffness + (xd - v) * self.params.damping;
                let n = f.norm();
                if n > self.params.max_force && n > 0.0 {
                    f * (self.params.max_force / n)
                } else {
                    f
                }
            }
        };
        self.force = f;
        f
    }
}

/// When a scripted hand takes hold of the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HandStart {
    /// As soon as every drive is Operation Enabled in cyclic synchronous torque (mode 10):
    /// the driver's teach mode, where a person would start guiding the arm.
    Teach,
    /// This long after the script was given to the simulator, whatever the drives do.
    After(Duration),
}

/// Where a [`HandScript`] stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScriptPhase {
    /// Not holding the arm yet.
    Waiting,
    /// Following the demonstration (then holding its last point).
    Holding,
    /// Let go for good: the drives left torque mode after the hand took hold.
    Released,
}

/// A scripted demonstration with its start condition. Once the hand has taken hold it lets go
/// for good as soon as the drives leave torque mode after having been in it (hold, track, a
/// quick stop): a hand left on a position-controlled arm would only fight its loops, and the
/// replay that follows a teach must not be pulled back to the demonstration's end. A delayed
/// start that takes hold outside torque mode keeps holding until torque mode comes and goes.
#[derive(Debug, Clone, PartialEq)]
pub struct HandScript {
    demo: Demonstration,
    start: HandStart,
    phase: ScriptPhase,
    /// Torque mode was seen while holding.
    taught: bool,
}

impl HandScript {
    /// A script that is [`ScriptPhase::Waiting`] until `start` says to take hold; `marcha sim
    /// --hand` and the e2e tests build one and give it to the simulator.
    pub fn new(demo: Demonstration, start: HandStart) -> HandScript {
        HandScript {
            demo,
            start,
            phase: ScriptPhase::Waiting,
            taught: false,
        }
    }

    /// Where the script stands after the last [`HandScript::update`].
    pub fn phase(&self) -> ScriptPhase {
        self.phase
    }

    /// The start condition it was built with.
    pub fn start(&self) -> HandStart {
        self.start
    }

    /// The demonstration the hand follows once it has taken hold.
    pub fn demonstration(&self) -> &Demonstration {
        &self.demo
    }

    /// Advances the script: `elapsed` since it was given, `teaching` whether every drive is
    /// enabled in torque mode. Returns the hand target to set when the phase changes.
    pub fn update(&mut self, elapsed: Duration, teaching: bool) -> Option<HandTarget> {
        match self.phase {
            ScriptPhase::Waiting => {
                let go = match self.start {
                    HandStart::Teach => teaching,
                    HandStart::After(d) => elapsed >= d,
                };
                go.then(|| {
                    self.phase = ScriptPhase::Holding;
                    self.taught = teaching;
                    HandTarget::Script(self.demo.clone())
                })
            }
            ScriptPhase::Holding if teaching => {
                self.taught = true;
                None
            }
            ScriptPhase::Holding if self.taught => {
                self.phase = ScriptPhase::Released;
                Some(HandTarget::Free)
            }
            ScriptPhase::Holding | ScriptPhase::Released => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> Demonstration {
        Demonstration::new(
            vec![0.0, 1.0],
            vec![Vector3::new(0.5, 0.1, 0.3), Vector3::new(0.6, 0.1, 0.2)],
        )
        .unwrap()
    }

    #[test]
    fn a_grip_holds_where_the_tool_is_and_nudges_move_from_the_point_held() {
        let params = HandParams::default();
        let mut hand = Hand::new(params);
        let t = Duration::ZERO;
        let tool = Vector3::new(0.5, 0.4, 0.3);
        // Moved while the arm could not follow: 10 cm away from the tool.
        hand.set(HandTarget::Nudge(Vector3::new(-0.1, 0.0, 0.0)), t, tool);
        hand.set(HandTarget::Grip, t, tool);
        assert_eq!(hand.force_at(t, &tool, &Vector3::zeros()), Vector3::zeros());
        assert_eq!(hand.target(), Some((tool, Vector3::zeros())));
        let step = Vector3::new(0.005, 0.0, 0.0);
        // The tool lags the hand: a second step goes on from the first, not from the tool.
        hand.set(HandTarget::Nudge(step), t, tool);
        hand.set(HandTarget::Nudge(step), t, tool + step * 0.5);
        hand.force_at(t, &tool, &Vector3::zeros());
        assert_eq!(hand.target().map(|x| x.0), Some(tool + step * 2.0));
        hand.set(HandTarget::Free, t, tool);
        hand.set(HandTarget::Nudge(step), t, tool);
        hand.force_at(t, &tool, &Vector3::zeros());
        assert_eq!(
            hand.target().map(|x| x.0),
            Some(tool + step),
            "off: from the tool"
        );
    }

    #[test]
    fn a_push_moves_the_point_held_smoothly_and_lets_go() {
        let mut hand = Hand::new(HandParams::default());
        let tool = Vector3::new(0.5, 0.0, 0.3);
        let by = Vector3::new(0.0, 0.05, 0.0);
        let ms = Duration::from_millis;
        hand.set(HandTarget::Push { by, over: ms(500) }, ms(1000), tool);
        assert!(hand.is_engaged());
        assert_eq!(
            hand.force_at(ms(1000), &tool, &Vector3::zeros()),
            Vector3::zeros()
        );
        hand.force_at(ms(1250), &tool, &Vector3::zeros());
        let (at, v) = hand.target().unwrap();
        assert!((at - (tool + by * 0.5)).norm() < 1e-12, "{at}");
        assert!((v.y - 0.05 * std::f64::consts::PI).abs() < 1e-9, "{v}");
        assert!(hand.force().y > 0.0);
        assert_eq!(
            hand.force_at(ms(1500), &tool, &Vector3::zeros()),
            Vector3::zeros()
        );
        assert!(!hand.is_engaged(), "let go at the end");
    }

    #[test]
    fn teach_start_takes_hold_in_torque_mode_and_lets_go_when_it_ends() {
        let mut s = HandScript::new(demo(), HandStart::Teach);
        let t = Duration::from_millis;
        assert_eq!(s.update(t(0), false), None);
        assert_eq!(s.update(t(500), false), None);
        assert_eq!(s.phase(), ScriptPhase::Waiting);
        assert_eq!(s.update(t(600), true), Some(HandTarget::Script(demo())));
        assert_eq!(s.update(t(700), true), None);
        assert_eq!(s.phase(), ScriptPhase::Holding);
        assert_eq!(s.update(t(900), false), Some(HandTarget::Free));
        assert_eq!(s.phase(), ScriptPhase::Released);
        // For good: a second teach is not pulled.
        assert_eq!(s.update(t(1000), true), None);
        assert_eq!(s.phase(), ScriptPhase::Released);
    }

    #[test]
    fn delayed_start_holds_until_torque_mode_comes_and_goes() {
        let t = Duration::from_millis;
        let mut s = HandScript::new(demo(), HandStart::After(t(300)));
        assert_eq!(s.update(t(299), false), None);
        assert_eq!(s.update(t(300), false), Some(HandTarget::Script(demo())));
        assert_eq!(s.update(t(400), false), None);
        assert_eq!(s.update(t(500), true), None);
        assert_eq!(s.update(t(600), false), Some(HandTarget::Free));
    }
}
