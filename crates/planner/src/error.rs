//! The planner's error types: [`InputError`] for anything a person wrote (task files,
//! demonstration CSVs, occupancy images), always naming file, line and field, and
//! [`PlanError`] for what goes wrong while planning.

use std::fmt;
use std::path::PathBuf;

use fileio::Num;
use fileio::text::point as pt;

/// A mistake in a file a person wrote, located precisely enough to fix it:
/// `config/tasks/fig7.toml:14: learning.aoi: must be > 0, got -1`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct InputError {
    /// The file at fault (task file, demonstration CSV or occupancy image).
    pub file: PathBuf,
    /// 1-based line in `file`; 0 when the whole file is at fault (it cannot be read).
    pub line: usize,
    /// The dotted TOML key (`learning.aoi`, `obstacles.box[1].lower`) or the CSV column;
    /// empty when no single field is at fault (a TOML syntax error).
    pub field: String,
    /// Boxed so that results carrying an error stay small.
    pub problem: Box<Problem>,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0
            && self.field.is_empty()
            && matches!(*self.problem, Problem::File(_) | Problem::Read { .. })
        {
            // The problem names the file itself.
            return write!(f, "{}", self.problem);
        }
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}", self.line)?;
        }
        if !self.field.is_empty() {
            write!(f, ": {}", self.field)?;
        }
        write!(f, ": {}", self.problem)
    }
}

/// What is wrong with a field. The message reads as the end of a sentence that starts with
/// the field's name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    /// The text is not valid TOML or CSV, or a TOML value has the wrong type or an unknown
    /// key (`deny_unknown_fields`).
    #[error("{message}")]
    Syntax {
        /// The parser's message, without its own location (the [`InputError`] has it).
        message: String,
    },
    /// A file cannot be read (the task file, a demonstration CSV, an occupancy image).
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file that failed, resolved against the task file's folder.
        path: PathBuf,
        /// What the OS said.
        message: String,
    },
    /// A value that must be strictly positive and finite (a sphere's radius, a step).
    #[error("must be > 0, got {}", Num(*value))]
    NotPositive {
        /// The value as written (may be NaN or infinite).
        value: f64,
    },
    /// A value that must be zero or more and finite (`robot.radius`, `learning.smoothing`).
    #[error("must be >= 0, got {}", Num(*value))]
    Negative {
        /// The value as written (may be NaN or infinite).
        value: f64,
    },
    /// A value above what it can sensibly be (a smoothing sigma wider than the space).
    #[error("must be at most {} ({why}), got {}", Num(*max), Num(*value))]
    AboveMax {
        /// The value as written.
        value: f64,
        /// The largest value accepted.
        max: f64,
        /// What the bound is.
        why: &'static str,
    },
    /// A file the input policy does not read (not a regular file, too large, outside the
    /// task's folder, missing); the message names the file.
    #[error("{0}")]
    File(fileio::InputFileError),
    /// An occupancy image with more pixels than the grid's budget
    /// ([`crate::occupancy::pixel_budget`]); refused from its header, before decoding.
    #[error(
        "{width} x {height} pixels is more than the {} this grid allows (a picture needs at most a few pixels per cell)",
        fileio::Count(*budget as f64)
    )]
    TooManyPixels {
        /// Pixels across.
        width: u32,
        /// Pixels down.
        height: u32,
        /// The budget, pixels.
        budget: u64,
    },
    /// A value outside a fixed interval (a saturation in (0, 1], an image threshold).
    #[error("must be in {range}, got {}", Num(*value))]
    OutOfRange {
        /// The value as written.
        value: f64,
        /// The allowed interval as the message shows it, e.g. `(0, 1]`.
        range: &'static str,
    },
    /// A point or bound with a different number of values than the space has axes.
    #[error("expected {expected} values (one per axis of the space), got {got}")]
    Length {
        /// The space's number of axes.
        expected: usize,
        /// The number of values written.
        got: usize,
    },
    /// The `[space]` table does not make a space; the field of the [`InputError`] names the
    /// key (`space.columns`, `space.lower`, `space.upper` or `space.cell`).
    #[error("{0}")]
    Space(#[from] crate::space::SpaceError),
    /// An obstacle box with `lower >= upper` on some axis.
    #[error(
        "lower bound {} of axis {axis} is not below upper bound {}",
        Num(*lower),
        Num(*upper)
    )]
    EmptyBox {
        /// 0-based axis, in `space.columns` order.
        axis: usize,
        /// The box's lower bound on it, space's unit.
        lower: f64,
        /// The box's upper bound on it, space's unit.
        upper: f64,
    },
    /// A goal or demonstration point outside `[space.lower, space.upper]`.
    #[error(
        "{} on axis {axis} ({name}) lies outside the space's bounds [{}, {}]",
        Num(*value),
        Num(*lower),
        Num(*upper)
    )]
    OutsideBounds {
        /// 0-based axis of the first coordinate outside.
        axis: usize,
        /// That axis's column name.
        name: String,
        /// The coordinate, space's unit.
        value: f64,
        /// The space's lower bound on that axis.
        lower: f64,
        /// The space's upper bound on that axis.
        upper: f64,
    },
    /// A goal or demonstration point on a blocked cell, once obstacles are enlarged by the
    /// robot's radius.
    #[error(
        "{} lies inside an obstacle (obstacles are enlarged by robot.radius = {})",
        pt(point),
        Num(*radius)
    )]
    InsideObstacle {
        /// The point, one coordinate per axis, space's unit.
        point: Vec<f64>,
        /// `robot.radius`, space's unit.
        radius: f64,
    },
    /// An `[[obstacles.image]]` in a space that is not 2-D.
    #[error("an occupancy image needs a 2-D space, this one has {ndim} axes")]
    ImageDimension {
        /// The space's number of axes.
        ndim: usize,
    },
    /// An occupancy image that the `png` crate cannot decode.
    #[error("not a valid PNG: {message}")]
    Image {
        /// The decoder's message.
        message: String,
    },
    /// A column the task's `space.columns` (or `t`) needs is not in a CSV's header.
    #[error("the header has no column `{column}` (it has: {header})")]
    MissingColumn {
        /// The column looked for.
        column: String,
        /// The header as read, comma-separated.
        header: String,
    },
    /// A task that follows the demonstrated orientation (`replay.orientation =
    /// "demonstrated"`) and a demonstration without one of the `ow,ox,oy,oz` columns.
    #[error(
        "the header has no column `{column}` (it has: {header}); replay.orientation = \"demonstrated\" needs the tool's orientation ow,ox,oy,oz in every demonstration"
    )]
    MissingOrientation {
        /// The first missing column of [`arm_model::ORIENTATION_COLUMNS`].
        column: String,
        /// The header as read, comma-separated.
        header: String,
    },
    /// A row whose `ow,ox,oy,oz` are not a unit quaternion.
    #[error(
        "the orientation quaternion has norm {}, not 1 (within {}): not a rotation",
        Num(*norm),
        Num(*tolerance)
    )]
    QuaternionNorm {
        /// The norm of the four values as written.
        norm: f64,
        /// [`crate::demo::QUATERNION_NORM_TOLERANCE`].
        tolerance: f64,
    },
    /// [`crate::Demonstration::from_points_oriented`] given another number of orientations
    /// than of points.
    #[error("{orientations} orientations for {points} points: give one per point")]
    OrientationCount {
        /// Points given.
        points: usize,
        /// Orientations given.
        orientations: usize,
    },
    /// `replay.orientation = "demonstrated"` and no demonstration to take it from.
    #[error("\"demonstrated\" needs learning.demonstrations to take the orientation from")]
    NoOrientationToFollow,
    /// `replay.orientation = "demonstrated"` in a joint-space task.
    #[error(
        "\"demonstrated\" needs a tool-position task (space.columns of x, y, z), and column `{column}` is a joint: a joint-space task plans every joint it moves; use \"hold\" (the default)"
    )]
    OrientationInJointSpace {
        /// The task's first joint column.
        column: String,
    },
    /// A CSV header names a column twice.
    #[error("column `{column}` appears twice in the header")]
    DuplicateColumn {
        /// The repeated name.
        column: String,
    },
    /// A CSV row with a different number of fields than the header.
    #[error("expected {expected} fields like the header, got {got}")]
    FieldCount {
        /// Fields in the header.
        expected: usize,
        /// Fields in the row.
        got: usize,
    },
    /// A CSV field that does not parse as a number.
    #[error("not a number: {text:?}")]
    NotNumber {
        /// The field as written (trimmed).
        text: String,
    },
    /// A CSV field or TOML value that parses but is NaN or infinite.
    #[error("must be finite, got {text}")]
    NotFinite {
        /// The value as written (CSV) or as Rust prints it (TOML).
        text: String,
    },
    /// A CSV row whose `t` is not after the previous row's.
    #[error(
        "time must increase: {} s after {} s",
        Num(*value),
        Num(*previous)
    )]
    TimeNotIncreasing {
        /// The previous row's `t`, s.
        previous: f64,
        /// This row's `t`, s.
        value: f64,
    },
    /// [`crate::Demonstration::from_points`] given no point, or coordinates that do not
    /// make whole points.
    #[error("{got} coordinates do not make one or more points of {ndim} coordinates")]
    NotPoints {
        /// Coordinates per point asked for.
        ndim: usize,
        /// Coordinates given.
        got: usize,
    },
    /// A demonstration CSV with a header and no data rows.
    #[error("the file has a header but no samples")]
    NoSamples,
    /// Planning needs a goal and the task has neither `goal` nor demonstrations.
    #[error("no goal: give `goal` or at least one demonstration (whose last points it averages)")]
    NoGoal,
    /// `marcha learn` on a task without a `[learning]` table.
    #[error("no [learning] section: `marcha learn` needs aoi and the demonstrations")]
    NoLearning,
    /// FM Learning on a task whose `learning.demonstrations` is empty.
    #[error("no demonstrations to learn from")]
    NoDemonstrations,
    /// `learning.forget` below 1 with `method = "paper"`.
    #[error(
        "forgetting needs method = \"flow\": the paper's map merges the demonstrations into one region and has no weight per demonstration"
    )]
    NeedsFlow,
}

/// What can go wrong once the inputs are valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A task file, demonstration or image was at fault after all (found while planning).
    #[error(transparent)]
    Input(#[from] InputError),
    /// A start point with the wrong number of coordinates.
    #[error("start {} has {got} coordinates; the space has {ndim} axes", pt(point))]
    StartAxes {
        /// The start as given.
        point: Vec<f64>,
        /// Its length.
        got: usize,
        /// The space's number of axes.
        ndim: usize,
    },
    /// A start point outside the space's bounds.
    #[error(
        "start {} lies outside the space (axis {axis}: {} not in [{}, {}])",
        pt(point),
        Num(*value),
        Num(*lower),
        Num(*upper)
    )]
    StartOutside {
        /// The start as given, space's unit.
        point: Vec<f64>,
        /// 0-based axis of the first coordinate outside.
        axis: usize,
        /// That coordinate.
        value: f64,
        /// The space's lower bound on that axis.
        lower: f64,
        /// The space's upper bound on that axis.
        upper: f64,
    },
    /// The goal has no cell of the grid (outside the bounds).
    #[error("goal {} lies outside the grid", pt(point))]
    GoalOutside {
        /// The goal, space's unit.
        point: Vec<f64>,
    },
    /// The start's cell is blocked (an obstacle enlarged by `robot.radius`, or a wall).
    #[error(
        "start {} lies inside an obstacle (enlarged by the robot radius)",
        pt(point)
    )]
    StartBlocked {
        /// The start, space's unit.
        point: Vec<f64>,
    },
    /// The start lies inside an obstacle itself (not only in the robot-radius margin around
    /// it, which [`crate::margin::path_from`] leaves).
    #[error("start {} lies inside {obstacle}", pt(point))]
    StartInObstacle {
        /// The start, space's unit.
        point: Vec<f64>,
        /// The task's name of the obstacle (`obstacles.box[0]`).
        obstacle: String,
    },
    /// The start is free but the second wave D never reached it: no free passage.
    #[error(
        "the goal cannot be reached from start {}: no free passage connects them",
        pt(point)
    )]
    Unreachable {
        /// The start, space's unit.
        point: Vec<f64>,
    },
    /// Gradient descent found neither a gradient step nor a lower neighbour cell: D is not a
    /// valid arrival-time map (a bug, not a user mistake).
    #[error(
        "gradient descent from {} stopped at {} after {steps} steps without reaching the goal (no lower neighbour: the D map is not a valid arrival-time map)",
        pt(start),
        pt(at)
    )]
    Stuck {
        /// The start, space's unit.
        start: Vec<f64>,
        /// Where the descent stopped.
        at: Vec<f64>,
        /// Steps taken until then.
        steps: usize,
    },
    /// Gradient descent exceeded its step cap, which D's drop per step and the cell count
    /// bound for a valid arrival-time map (again a bug, not a user mistake).
    #[error("gradient descent from {} exceeded {steps} steps", pt(start))]
    TooManySteps {
        /// The start, space's unit.
        start: Vec<f64>,
        /// The cap that was exceeded.
        steps: usize,
    },
    /// With `learning.connect = "fm2"`, two consecutive demonstrated points have no FM²
    /// geodesic between them (an obstacle separates them).
    #[error(
        "demonstration {file}: points {from} and {to} (lines {from_line} and {to_line}) are not connected by free space"
    )]
    DemoDisconnected {
        /// The demonstration's CSV.
        file: PathBuf,
        /// 0-based index of the first point.
        from: usize,
        /// 0-based index of the second point (`from + 1`).
        to: usize,
        /// The first point's CSV line.
        from_line: usize,
        /// The second point's CSV line.
        to_line: usize,
    },
    /// The `fmm` crate refused a wave (source, speed map).
    #[error("fast marching failed: {0}")]
    Solve(#[from] fmm::SolveError),
    /// The `fmm` crate refused to build a grid (shape, size).
    #[error("grid: {0}")]
    Grid(#[from] fmm::GridError),
}
