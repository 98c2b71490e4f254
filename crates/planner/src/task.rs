//! Task files: the TOML a person writes to describe a planning problem (space, obstacles,
//! robot radius, goal, FM² and learning parameters, demonstrations), parsed strictly and
//! checked so that every mistake is reported with its file, line and key.
//!
//! The format is documented key by key in `config/tasks/README.md` and by the commented
//! examples beside it.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use crate::demo::Demonstration;
use crate::error::{InputError, Problem};
use crate::space::Space;

pub use fileio::input::Containment;
// Obstacles are occupancy's (it rasterises them); `planner::task::Obstacle` keeps working.
pub use crate::occupancy::Obstacle;

/// The size bound of a task file.
const TASK_LIMIT: fileio::ReadLimit = fileio::ReadLimit {
    max_bytes: fileio::ReadLimit::TEXT.max_bytes,
    what: "a task file",
};

/// How step 1 of FM Learning joins consecutive demonstrated points into the map Wp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Connect {
    /// Along the FM² geodesic between the two points (what the paper recommends): the
    /// connection bends away from obstacles like a planned path would.
    Fm2,
    /// Along the straight segment.
    Straight,
}

/// Where a replay first takes an arm whose pose lies outside the task's space
/// (`replay.approach`); see [`mod@crate::approach`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Approach {
    /// The free point of the space nearest the arm's pose.
    #[default]
    NearestFree,
    /// The start of the demonstration whose start is nearest the arm's pose.
    Demonstration,
}

/// What a replay does with the tool's orientation (`replay.orientation`); see
/// [`mod@crate::orientation`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ToolOrientation {
    /// The tool keeps the orientation the arm starts the replay with.
    #[default]
    Hold,
    /// The tool turns as the demonstrations did, by progress along the path, and ends at
    /// their mean final orientation. Tool-position tasks only; every demonstration needs its
    /// `ow,ox,oy,oz` columns.
    Demonstrated,
}

/// The `[replay]` table: how a replay starts from where the arm is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReplayParams {
    /// Where an arm outside the space is moved first.
    pub approach: Approach,
    /// Whether the tool holds its orientation or follows the demonstrated one.
    pub orientation: ToolOrientation,
}

/// Which learner turns the demonstrations into a map (`learning.method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's six steps, bit for bit: an isotropic map whose speed peaks along the
    /// middle of the demonstrations' merged area of influence.
    Paper,
    /// A tube around each demonstration whose speed peaks along the demonstration, and a
    /// direction: the map is an anisotropic metric, fast along the demonstrated direction and
    /// `across` times that speed across it, so the path follows the demonstrated flow.
    #[default]
    Flow,
}

/// Default ratio of the speed across the demonstrated direction to the speed along it
/// (`learning.across`, the `flow` method only).
pub const DEFAULT_ACROSS: f64 = 0.05;

/// Parameters of plain FM² (`marcha plan`).
#[derive(Debug, Clone, PartialEq)]
pub struct Fm2Params {
    /// Saturation level of the normalised velocity map, in (0, 1]; 1 is plain FM².
    pub sat: f64,
}

/// Parameters of FM Learning, named as in the paper.
#[derive(Debug, Clone, PartialEq)]
pub struct LearningParams {
    /// Area of influence: radius of the disc Wp is dilated with, in the space's unit.
    pub aoi: f64,
    /// Level W is saturated at before the demonstrations are added, in (0, 1].
    pub sat: f64,
    /// Standard deviation of the final Gaussian smoothing in the space's unit; 0 = off.
    pub smoothing: f64,
    /// How step 1 joins consecutive demonstrated points (`learning.connect`, default FM²).
    pub connect: Connect,
    /// Which learner (`learning.method`, default `flow`).
    pub method: Method,
    /// `flow` only: speed across the demonstrated direction over the speed along it, in
    /// (0, 1] (`learning.across`; 1 makes the map isotropic).
    pub across: f64,
    /// `flow` only: the forgetting factor in (0, 1] (`learning.forget`, default 1, nothing
    /// forgotten). Demonstrations are in the order taught, oldest first; each one taught after
    /// a demonstration multiplies its weight by `forget` ([`LearningParams::weights`]).
    pub forget: f64,
}

/// A demonstration whose weight has fallen below this is forgotten: it no longer marks the
/// map at all.
pub const FORGOTTEN: f64 = 1e-3;

impl LearningParams {
    /// The weight of each of `n` demonstrations, oldest first: the newest weighs 1, the one
    /// before it `forget`, then `forget²`, and so on. All 1 when `forget` is 1.
    pub fn weights(&self, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| self.forget.powi((n - 1 - i).min(i32::MAX as usize) as i32))
            .collect()
    }
}

/// How gradient descent walks D.
#[derive(Debug, Clone, PartialEq)]
pub struct PathParams {
    /// Length of one descent step, in the space's unit.
    pub step: f64,
    /// The path ends when it comes this close to the goal.
    pub tolerance: f64,
}

/// A validated task. Demonstrations are read with it, so a bad CSV is reported when the task
/// loads.
#[derive(Debug, Clone)]
pub struct Task {
    /// The task file, as given (errors found later name it).
    pub file: PathBuf,
    /// The `[space]` table: axes, bounds and grid.
    pub space: Space,
    /// Whether the bounds are walls (see `space.walls` in the format reference).
    pub walls: bool,
    /// Obstacles are enlarged by this much (space's unit).
    pub robot_radius: f64,
    /// The obstacles as written, boxes first, then spheres, then images (task order within
    /// each kind).
    pub obstacles: Vec<Obstacle>,
    /// The goal as written in the task, if any (see [`Task::goal`]).
    pub explicit_goal: Option<Vec<f64>>,
    /// The `[fm2]` table (defaults when absent).
    pub fm2: Fm2Params,
    /// The `[learning]` table; `None` when the task has none (plain FM² only).
    pub learning: Option<LearningParams>,
    /// The `[path]` table (defaults when absent).
    pub path: PathParams,
    /// The `[replay]` table (defaults when absent).
    pub replay: ReplayParams,
    /// `learning.demonstrations`, read and checked against the space when the task loaded.
    pub demonstrations: Vec<Demonstration>,
    /// The identities of the files read for this task (the task file, its demonstrations
    /// and images): outputs are never written over one of them.
    pub inputs: Vec<fileio::FileId>,
    goal_line: usize,
    demos_line: usize,
    learning_line: usize,
    orientation_line: usize,
}

/// Where the goal of a task comes from, for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalSource {
    /// The task's `goal` key.
    Task,
    /// No `goal` key: the mean of the demonstrations' last points.
    MeanOfDemonstrations,
}

impl Task {
    /// Reads, parses and checks a task file and the demonstrations and images it names
    /// (relative to the task file's folder, and inside its folder tree).
    pub fn load(path: &Path) -> Result<Task, InputError> {
        Task::load_with(path, Containment::Inside)
    }

    /// [`Task::load`], with `containment` saying whether the files the task names may lie
    /// outside its folder tree (`Anywhere` only when the user said so: `marcha
    /// --allow-outside-task`).
    pub fn load_with(path: &Path, containment: Containment) -> Result<Task, InputError> {
        let file_error = |e: fileio::InputFileError| InputError {
            file: path.to_path_buf(),
            line: 0,
            field: String::new(),
            problem: Box::new(Problem::File(e)),
        };
        let mut input = fileio::input::open(path, TASK_LIMIT).map_err(file_error)?;
        let mut text = String::new();
        std::io::Read::read_to_string(&mut input, &mut text)
            .map_err(|e| file_error(fileio::input::error_of(path, e)))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut task = Task::parse_with(&text, path, base, containment)?;
        task.inputs.push(input.id);
        Ok(task)
    }

    /// Parses task text; `file` names it in errors and `base` is the folder demonstration and
    /// image paths are relative to (and must stay inside).
    pub fn parse(text: &str, file: &Path, base: &Path) -> Result<Task, InputError> {
        Task::parse_with(text, file, base, Containment::Inside)
    }

    /// [`Task::parse`] with the containment of the files the task names.
    pub fn parse_with(
        text: &str,
        file: &Path,
        base: &Path,
        containment: Containment,
    ) -> Result<Task, InputError> {
        let at = Locator { file, text };
        let de = toml::Deserializer::parse(text).map_err(|e| at.toml(&e, String::new()))?;
        let raw: RawTask = serde_path_to_error::deserialize(de).map_err(|e| {
            // Spanned fields appear in the path under serde_spanned's private key: drop it.
            let field = e.path().to_string();
            let field: Vec<&str> = field
                .split('.')
                .filter(|k| !k.starts_with("$__serde_spanned") && !k.is_empty())
                .collect();
            let field = field.join(".").replace(".[", "[");
            at.toml(e.inner(), field)
        })?;
        raw.check(&at, base, containment)
    }

    /// The weight of each of the task's demonstrations, in their order
    /// ([`LearningParams::weights`]; all 1 without a `[learning]` table).
    pub fn demonstration_weights(&self) -> Vec<f64> {
        let n = self.demonstrations.len();
        match &self.learning {
            Some(l) => l.weights(n),
            None => vec![1.0; n],
        }
    }

    /// The goal: the task's `goal`, or else the mean of the demonstrations' last points,
    /// weighted by their [`LearningParams::weights`] (a retaught goal moves with the new
    /// demonstrations).
    pub fn goal(&self) -> Option<(Vec<f64>, GoalSource)> {
        if let Some(g) = &self.explicit_goal {
            return Some((g.clone(), GoalSource::Task));
        }
        if self.demonstrations.is_empty() {
            return None;
        }
        let weights = self.demonstration_weights();
        let n = self.space.ndim();
        let mut mean = vec![0.0; n];
        let mut total = 0.0;
        for (d, &w) in self.demonstrations.iter().zip(&weights) {
            for (m, v) in mean.iter_mut().zip(d.last()) {
                *m += w * v;
            }
            total += w;
        }
        mean.iter_mut().for_each(|m| *m /= total);
        Some((mean, GoalSource::MeanOfDemonstrations))
    }

    /// An error about the goal, located at the `goal` key (or at `learning.demonstrations`
    /// when the goal is their mean).
    pub fn goal_error(&self, problem: Problem) -> InputError {
        let (line, field) = if self.explicit_goal.is_some() {
            (self.goal_line, "goal")
        } else if self.demos_line > 0 {
            (
                self.demos_line,
                "goal (the mean of the last points of learning.demonstrations)",
            )
        } else {
            (1, "goal")
        };
        InputError {
            file: self.file.clone(),
            line,
            field: field.to_string(),
            problem: Box::new(problem),
        }
    }

    /// An error about `replay.orientation`, located at the key (line 1 when the task does
    /// not write it).
    pub fn orientation_error(&self, problem: Problem) -> InputError {
        InputError {
            file: self.file.clone(),
            line: self.orientation_line.max(1),
            field: "replay.orientation".to_string(),
            problem: Box::new(problem),
        }
    }

    /// The error for a task used for learning without what learning needs.
    pub fn learning_error(&self, problem: Problem) -> InputError {
        InputError {
            file: self.file.clone(),
            line: self.learning_line.max(1),
            field: "learning".to_string(),
            problem: Box::new(problem),
        }
    }
}

/// Turns spans into `file:line: field: problem`.
struct Locator<'a> {
    file: &'a Path,
    text: &'a str,
}

impl Locator<'_> {
    fn line(&self, offset: usize) -> usize {
        fileio::line_at(self.text, offset)
    }

    fn err(&self, span: std::ops::Range<usize>, field: &str, problem: Problem) -> InputError {
        InputError {
            file: self.file.to_path_buf(),
            line: self.line(span.start),
            field: field.to_string(),
            problem: Box::new(problem),
        }
    }

    fn toml(&self, e: &toml::de::Error, field: String) -> InputError {
        let mut field = field;
        let mut message = e.message().trim().to_string();
        // The parser's "duplicate key" names no key: its span does.
        if field.is_empty()
            && message == "duplicate key"
            && let Some(key) = e
                .span()
                .and_then(|s| self.text.get(s.clone()).map(|k| (s, k)))
        {
            let (span, key) = key;
            let key = fileio::excerpt(key.trim().trim_matches('"'));
            field = match self.table_at(span.start) {
                Some(t) => format!("{t}.{key}"),
                None => key,
            };
            message = "duplicate key: given twice in its table".to_string();
        }
        InputError {
            file: self.file.to_path_buf(),
            line: e.span().map_or(1, |s| self.line(s.start)),
            field,
            problem: Box::new(Problem::Syntax { message }),
        }
    }

    /// The `[table]` (or `[[array]]`) header last opened before `offset`.
    fn table_at(&self, offset: usize) -> Option<String> {
        let before = self.text.get(..offset)?;
        before.lines().rev().find_map(|l| {
            let l = l.trim();
            l.starts_with('[').then(|| {
                fileio::excerpt(
                    l.trim_start_matches('[')
                        .split(']')
                        .next()
                        .unwrap_or("")
                        .trim(),
                )
            })
        })
    }

    fn positive(&self, v: &Spanned<Num>, field: &str) -> Result<f64, InputError> {
        let x = v.get_ref().0;
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(v.span(), field, Problem::NotPositive { value: x }))
        }
    }

    fn non_negative(&self, v: &Spanned<Num>, field: &str) -> Result<f64, InputError> {
        let x = v.get_ref().0;
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            Err(self.err(v.span(), field, Problem::Negative { value: x }))
        }
    }

    fn unit_interval(&self, v: &Spanned<Num>, field: &str) -> Result<f64, InputError> {
        let x = v.get_ref().0;
        if x > 0.0 && x <= 1.0 {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                field,
                Problem::OutOfRange {
                    value: x,
                    range: "(0, 1]",
                },
            ))
        }
    }

    /// A point of the space: right length, finite, inside the bounds.
    fn point(
        &self,
        v: &Spanned<Vec<Num>>,
        field: &str,
        space: &Space,
        inside: bool,
    ) -> Result<Vec<f64>, InputError> {
        let x = self.vector(v, field, space.ndim())?;
        if inside && let Some((axis, value)) = space.outside_axis(&x) {
            return Err(self.err(
                v.span(),
                field,
                Problem::OutsideBounds {
                    axis,
                    name: space.axes()[axis].name.clone(),
                    value,
                    lower: space.lower()[axis],
                    upper: space.upper()[axis],
                },
            ));
        }
        Ok(x)
    }

    fn vector(&self, v: &Spanned<Vec<Num>>, field: &str, n: usize) -> Result<Vec<f64>, InputError> {
        let x: Vec<f64> = v.get_ref().iter().map(|n| n.0).collect();
        if x.len() != n {
            return Err(self.err(
                v.span(),
                field,
                Problem::Length {
                    expected: n,
                    got: x.len(),
                },
            ));
        }
        if let Some(bad) = x.iter().find(|x| !x.is_finite()) {
            return Err(self.err(
                v.span(),
                field,
                Problem::NotFinite {
                    text: bad.to_string(),
                },
            ));
        }
        Ok(x)
    }
}

/// A TOML number: integers are accepted where reals are expected (`lower = [0, 0]`).
#[derive(Debug, Clone, Copy)]
struct Num(f64);

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Num;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E>(self, v: f64) -> Result<Num, E> {
                Ok(Num(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
        }
        d.deserialize_any(V)
    }
}

/// One number for every axis, or one per axis.
#[derive(Debug, Clone)]
struct OneOrMany(Vec<f64>);

impl<'de> Deserialize<'de> for OneOrMany {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = OneOrMany;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a number or an array of numbers (one per axis)")
            }
            fn visit_f64<E>(self, v: f64) -> Result<OneOrMany, E> {
                Ok(OneOrMany(vec![v]))
            }
            fn visit_i64<E>(self, v: i64) -> Result<OneOrMany, E> {
                Ok(OneOrMany(vec![v as f64]))
            }
            fn visit_u64<E>(self, v: u64) -> Result<OneOrMany, E> {
                Ok(OneOrMany(vec![v as f64]))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<OneOrMany, A::Error> {
                let mut out = Vec::new();
                while let Some(Num(v)) = seq.next_element()? {
                    out.push(v);
                }
                Ok(OneOrMany(out))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    goal: Option<Spanned<Vec<Num>>>,
    space: Spanned<RawSpace>,
    #[serde(default)]
    robot: RawRobot,
    #[serde(default)]
    obstacles: RawObstacles,
    #[serde(default)]
    fm2: RawFm2,
    learning: Option<Spanned<RawLearning>>,
    #[serde(default)]
    path: RawPath,
    #[serde(default)]
    replay: RawReplay,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReplay {
    approach: Option<Approach>,
    orientation: Option<Spanned<ToolOrientation>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpace {
    columns: Spanned<Vec<String>>,
    lower: Spanned<Vec<Num>>,
    upper: Spanned<Vec<Num>>,
    cell: Spanned<OneOrMany>,
    walls: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    radius: Option<Spanned<Num>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacles {
    #[serde(rename = "box", default)]
    boxes: Vec<RawBox>,
    #[serde(default)]
    sphere: Vec<RawSphere>,
    #[serde(default)]
    image: Vec<RawImage>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    lower: Spanned<Vec<Num>>,
    upper: Spanned<Vec<Num>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSphere {
    centre: Spanned<Vec<Num>>,
    radius: Spanned<Num>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawImage {
    file: Spanned<String>,
    threshold: Option<Spanned<Num>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFm2 {
    sat: Option<Spanned<Num>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLearning {
    aoi: Spanned<Num>,
    sat: Option<Spanned<Num>>,
    smoothing: Option<Spanned<Num>>,
    connect: Option<Connect>,
    method: Option<Method>,
    across: Option<Spanned<Num>>,
    forget: Option<Spanned<Num>>,
    demonstrations: Option<Spanned<Vec<Spanned<String>>>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPath {
    step: Option<Spanned<Num>>,
    tolerance: Option<Spanned<Num>>,
}

/// Default saturation of FM Learning: the value the paper uses in its experiment (Fig. 10).
pub const DEFAULT_LEARNING_SAT: f64 = 0.5;

impl RawTask {
    fn check(
        self,
        at: &Locator<'_>,
        base: &Path,
        containment: Containment,
    ) -> Result<Task, InputError> {
        let mut inputs = Vec::new();
        let s = self.space.get_ref();
        let columns = s.columns.get_ref().clone();
        let lower: Vec<f64> = s.lower.get_ref().iter().map(|n| n.0).collect();
        let upper: Vec<f64> = s.upper.get_ref().iter().map(|n| n.0).collect();
        let cell = &s.cell.get_ref().0;
        let space = Space::new(&columns, &lower, &upper, cell).map_err(|e| {
            use crate::space::SpaceError as E;
            let (span, field) = match &e {
                E::AxisCount { .. }
                | E::UnknownColumn { .. }
                | E::DuplicateColumn { .. }
                | E::MixedUnits { .. } => (s.columns.span(), "space.columns"),
                E::Length { what: "upper", .. } | E::NotFinite { what: "upper", .. } => {
                    (s.upper.span(), "space.upper")
                }
                E::Length { .. } | E::NotFinite { .. } => (s.lower.span(), "space.lower"),
                // Neither bound alone is wrong; the message names both values.
                E::EmptyBounds { .. } => (s.lower.span(), "space.lower"),
                E::CellLength { .. } | E::BadCell { .. } | E::TooManyCells { .. } => {
                    (s.cell.span(), "space.cell")
                }
            };
            at.err(span, field, Problem::Space(e))
        })?;
        let walls = s.walls.unwrap_or(true);

        let (orientation, orientation_line) = match &self.replay.orientation {
            Some(o) => (*o.get_ref(), at.line(o.span().start)),
            None => (ToolOrientation::default(), 0),
        };
        if orientation == ToolOrientation::Demonstrated
            && let Some(joint) = space
                .axes()
                .iter()
                .find(|a| a.unit != crate::space::Unit::Metre)
            && let Some(o) = &self.replay.orientation
        {
            return Err(at.err(
                o.span(),
                "replay.orientation",
                Problem::OrientationInJointSpace {
                    column: joint.name.clone(),
                },
            ));
        }

        let robot_radius = match &self.robot.radius {
            Some(r) => at.non_negative(r, "robot.radius")?,
            None => 0.0,
        };

        let mut obstacles = Vec::new();
        for (i, b) in self.obstacles.boxes.iter().enumerate() {
            let lf = format!("obstacles.box[{i}].lower");
            let uf = format!("obstacles.box[{i}].upper");
            let lo = at.point(&b.lower, &lf, &space, false)?;
            let hi = at.point(&b.upper, &uf, &space, false)?;
            if let Some(axis) = (0..lo.len()).find(|&a| lo[a] >= hi[a]) {
                return Err(at.err(
                    b.upper.span(),
                    &uf,
                    Problem::EmptyBox {
                        axis,
                        lower: lo[axis],
                        upper: hi[axis],
                    },
                ));
            }
            obstacles.push(Obstacle::Box {
                lower: lo,
                upper: hi,
            });
        }
        for (i, sp) in self.obstacles.sphere.iter().enumerate() {
            let centre = at.point(
                &sp.centre,
                &format!("obstacles.sphere[{i}].centre"),
                &space,
                false,
            )?;
            let radius = at.positive(&sp.radius, &format!("obstacles.sphere[{i}].radius"))?;
            obstacles.push(Obstacle::Sphere { centre, radius });
        }
        for (i, im) in self.obstacles.image.iter().enumerate() {
            let field = format!("obstacles.image[{i}].file");
            if space.ndim() != 2 {
                return Err(at.err(
                    im.file.span(),
                    &field,
                    Problem::ImageDimension { ndim: space.ndim() },
                ));
            }
            let threshold = match &im.threshold {
                Some(t) => {
                    let v = t.get_ref().0;
                    if !(1.0..=255.0).contains(&v) || v.fract() != 0.0 {
                        return Err(at.err(
                            t.span(),
                            &format!("obstacles.image[{i}].threshold"),
                            Problem::OutOfRange {
                                value: v,
                                range: "1..=255 (whole numbers)",
                            },
                        ));
                    }
                    v as u8
                }
                None => crate::occupancy::DEFAULT_THRESHOLD,
            };
            let path = fileio::input::resolve(base, im.file.get_ref(), containment)
                .map_err(|e| at.err(im.file.span(), &field, Problem::File(e)))?;
            let budget = crate::occupancy::pixel_budget(&space);
            let (image, id) =
                crate::occupancy::OccupancyImage::read_input(&path, threshold, budget)
                    .map_err(|p| at.err(im.file.span(), &field, p))?;
            inputs.push(id);
            obstacles.push(Obstacle::Image(image));
        }

        let (explicit_goal, goal_line) = match &self.goal {
            Some(g) => (
                Some(at.point(g, "goal", &space, true)?),
                at.line(g.span().start),
            ),
            None => (None, 0),
        };

        let fm2 = Fm2Params {
            sat: match &self.fm2.sat {
                Some(v) => at.unit_interval(v, "fm2.sat")?,
                None => 1.0,
            },
        };

        let mut demonstrations = Vec::new();
        let mut demos_line = 0;
        let mut learning_line = 0;
        let learning = match &self.learning {
            None => None,
            Some(l) => {
                learning_line = at.line(l.span().start);
                let l = l.get_ref();
                let aoi = at.positive(&l.aoi, "learning.aoi")?;
                let sat = match &l.sat {
                    Some(v) => at.unit_interval(v, "learning.sat")?,
                    None => DEFAULT_LEARNING_SAT,
                };
                let smoothing = match &l.smoothing {
                    Some(v) => {
                        let sigma = at.non_negative(v, "learning.smoothing")?;
                        // A Gaussian wider than the space flattens the whole map; its
                        // kernel is cut at the grid anyway, so refuse it with the reason.
                        let extent = space.max_extent();
                        if sigma > extent {
                            return Err(at.err(
                                v.span(),
                                "learning.smoothing",
                                Problem::AboveMax {
                                    value: sigma,
                                    max: extent,
                                    why: "the space's largest extent",
                                },
                            ));
                        }
                        sigma
                    }
                    None => 0.0,
                };
                let across = match &l.across {
                    Some(v) => at.unit_interval(v, "learning.across")?,
                    None => DEFAULT_ACROSS,
                };
                let method = l.method.unwrap_or_default();
                let forget = match &l.forget {
                    Some(v) => {
                        let forget = at.unit_interval(v, "learning.forget")?;
                        if forget < 1.0 && method == Method::Paper {
                            // The paper's map merges the areas of influence into one
                            // binary region: it has no weight per demonstration to lower.
                            return Err(at.err(v.span(), "learning.forget", Problem::NeedsFlow));
                        }
                        forget
                    }
                    None => 1.0,
                };
                if let Some(list) = &l.demonstrations {
                    demos_line = at.line(list.span().start);
                    for (i, name) in list.get_ref().iter().enumerate() {
                        let entry = format!("learning.demonstrations[{i}]");
                        let path = fileio::input::resolve(base, name.get_ref(), containment)
                            .map_err(|e| at.err(name.span(), &entry, Problem::File(e)))?;
                        let (demo, id) =
                            Demonstration::read_input(&path, &space).map_err(|mut e| {
                                if e.line == 0 {
                                    // The CSV itself cannot be read: point at the task's entry.
                                    e = at.err(name.span(), &entry, *e.problem);
                                }
                                e
                            })?;
                        if orientation == ToolOrientation::Demonstrated {
                            demo.require_orientations()?;
                        }
                        inputs.push(id);
                        demonstrations.push(demo);
                    }
                }
                Some(LearningParams {
                    aoi,
                    sat,
                    smoothing,
                    connect: l.connect.unwrap_or(Connect::Fm2),
                    method,
                    across,
                    forget,
                })
            }
        };

        let path = PathParams {
            step: match &self.path.step {
                Some(v) => at.positive(v, "path.step")?,
                None => space.min_cell() / 2.0,
            },
            tolerance: match &self.path.tolerance {
                Some(v) => at.positive(v, "path.tolerance")?,
                None => space.max_cell(),
            },
        };

        Ok(Task {
            file: at.file.to_path_buf(),
            space,
            walls,
            robot_radius,
            obstacles,
            explicit_goal,
            fm2,
            learning,
            path,
            replay: ReplayParams {
                approach: self.replay.approach.unwrap_or_default(),
                orientation,
            },
            demonstrations,
            inputs,
            goal_line,
            demos_line,
            learning_line,
            orientation_line,
        })
    }
}
