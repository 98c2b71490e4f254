//! The mapping between the arm and a task's planning space. A task names the demonstration
//! columns it plans in, and those names pick the space: a subset of the tool position
//! (`x`, `y`, `z`, metres in the root frame) or a subset of the joints (`q1` .. `qN`, radians).
//! What the space leaves out is held at a reference configuration: the other position
//! coordinates and the tool's orientation for a Cartesian space, the other joints for a joint
//! space. The paper teaches in the end effector's XZ plane: `["x", "z"]`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::JointVector;
use crate::ik::{AxisMask, IkError, IkOptions, IkTarget};
use crate::model::{ArmModel, LimitViolation};

/// The columns of the tool's orientation in a recorded demonstration: the unit quaternion
/// `w + x i + y j + z k` of the tool frame's rotation in the root frame, scalar first. Named
/// `o*` so that they never read as joints (`q1`..) or as the tool position (`x, y, z`).
pub const ORIENTATION_COLUMNS: [&str; 4] = ["ow", "ox", "oy", "oz"];

/// The columns the recorder writes for an arm with `dof` joints:
/// `t, q1..q<dof>, x, y, z, ow, ox, oy, oz` (seconds, radians, metres of the tool origin in
/// the root frame, the tool's orientation as [`ORIENTATION_COLUMNS`]).
pub fn recorded_columns(dof: usize) -> Vec<String> {
    let mut cols = vec!["t".to_owned()];
    cols.extend((1..=dof).map(|i| format!("q{i}")));
    cols.extend(["x", "y", "z"].map(str::to_owned));
    cols.extend(ORIENTATION_COLUMNS.map(str::to_owned));
    cols
}

/// A task space that cannot be built, or a point that has no configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmCoordinatesError {
    /// [`ArmCoordinates::new`] was given no columns.
    #[error("a task space needs at least one column")]
    Empty,
    #[error(
        "column `{column}` is not a planning coordinate: use x, y, z (tool position) or q1..q{dof} (joints)"
    )]
    /// A column that is neither `x`, `y`, `z` nor `q1`..`q<dof>` (no leading zeros).
    UnknownColumn {
        /// The column as the task wrote it.
        column: String,
        /// The arm's joint count, the largest `q` index allowed.
        dof: usize,
    },
    /// The same coordinate appears twice in the columns.
    #[error("column `{column}` is listed twice")]
    Duplicate {
        /// The second occurrence, as written.
        column: String,
    },
    #[error(
        "columns `{cartesian}` and `{joint}` mix Cartesian and joint coordinates; a space is one or the other"
    )]
    /// The columns name both tool-position and joint coordinates.
    Mixed {
        /// The first Cartesian column met (`x`, `y` or `z`).
        cartesian: String,
        /// The first joint column met (`q<i>`).
        joint: String,
    },
    /// [`ArmCoordinates::from_space`] was given a point with the wrong number of coordinates.
    #[error("a point of this space has {expected} coordinates, got {found}")]
    Dimension {
        /// The space's dimension, [`ArmCoordinates::dim`].
        expected: usize,
        /// The point's length.
        found: usize,
    },
    /// A coordinate of the point given to [`ArmCoordinates::from_space`] is NaN or infinite.
    #[error("coordinate `{column}` = {value} is not finite")]
    NonFinite {
        /// The column of the first non-finite coordinate.
        column: String,
        /// Its value.
        value: f64,
    },
    /// The reference configuration given to [`ArmCoordinates::new`] lies outside the model's
    /// limits.
    #[error("reference configuration: {0}")]
    Reference(LimitViolation),
    /// A point of a joint space puts a joint outside the model's limits.
    #[error("{0}")]
    OutOfLimits(LimitViolation),
    /// No configuration reaches a point of a Cartesian space from the seed.
    #[error("{0}")]
    Ik(#[from] IkError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Coordinate {
    /// Tool position component, 0 = x, 1 = y, 2 = z.
    Position(usize),
    /// Joint index, 0-based.
    Joint(usize),
}

/// What a Cartesian space does with the tool's orientation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Orientation {
    /// Held at the reference configuration's orientation (the default: the tool keeps its
    /// attitude while it moves in the plane).
    #[default]
    Held,
    /// Left free: position-only IK, the orientation follows from the seed.
    Free,
}

/// A planning space over one arm model.
#[derive(Debug, Clone)]
pub struct ArmCoordinates<'m, const N: usize = 6> {
    model: &'m ArmModel<N>,
    columns: Vec<String>,
    coords: Vec<Coordinate>,
    reference: JointVector<N>,
    reference_pose: Isometry3<f64>,
    orientation: Orientation,
    ik: IkOptions,
}

impl<'m, const N: usize> ArmCoordinates<'m, N> {
    /// The space named by `columns` (e.g. `["x", "z"]`, `["q1", "q2"]`), holding what it leaves
    /// out at `reference` (within the model's limits).
    pub fn new<S: AsRef<str>>(
        model: &'m ArmModel<N>,
        columns: &[S],
        reference: &JointVector<N>,
    ) -> Result<Self, ArmCoordinatesError> {
        if columns.is_empty() {
            return Err(ArmCoordinatesError::Empty);
        }
        let mut coords: Vec<Coordinate> = Vec::with_capacity(columns.len());
        let mut names: Vec<String> = Vec::with_capacity(columns.len());
        for column in columns {
            let name = column.as_ref();
            let c = parse_column(name, N).ok_or_else(|| ArmCoordinatesError::UnknownColumn {
                column: name.to_owned(),
                dof: N,
            })?;
            if coords.contains(&c) {
                return Err(ArmCoordinatesError::Duplicate {
                    column: name.to_owned(),
                });
            }
            if let Some(k) = coords.iter().position(|o| {
                matches!(
                    (o, c),
                    (Coordinate::Position(_), Coordinate::Joint(_))
                        | (Coordinate::Joint(_), Coordinate::Position(_))
                )
            }) {
                let (cartesian, joint) = match c {
                    Coordinate::Position(_) => (name.to_owned(), names[k].clone()),
                    Coordinate::Joint(_) => (names[k].clone(), name.to_owned()),
                };
                return Err(ArmCoordinatesError::Mixed { cartesian, joint });
            }
            coords.push(c);
            names.push(name.to_owned());
        }
        model
            .check_limits(reference)
            .map_err(ArmCoordinatesError::Reference)?;
        Ok(Self {
            model,
            columns: names,
            coords,
            reference: *reference,
            reference_pose: model.tool_pose(reference),
            orientation: Orientation::default(),
            ik: IkOptions::default(),
        })
    }

    /// Choose what happens to the tool's orientation (Cartesian spaces only; joint spaces
    /// ignore it).
    pub fn with_orientation(mut self, orientation: Orientation) -> Self {
        self.orientation = orientation;
        self
    }

    /// Tolerances and effort for the IK of a Cartesian space (the defaults reach 1e-9 m).
    pub fn with_ik_options(mut self, options: IkOptions) -> Self {
        self.ik = options;
        self
    }

    /// The column names, in the order of a point's coordinates.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The number of coordinates of a point: the number of columns.
    pub fn dim(&self) -> usize {
        self.coords.len()
    }

    /// Whether the coordinates are tool positions (else joint positions).
    pub fn is_cartesian(&self) -> bool {
        matches!(self.coords.first(), Some(Coordinate::Position(_)))
    }

    /// The configuration that fixes what the space leaves out.
    pub fn reference(&self) -> &JointVector<N> {
        &self.reference
    }

    /// The tool pose at the reference configuration.
    pub fn reference_pose(&self) -> &Isometry3<f64> {
        &self.reference_pose
    }

    /// The point of this space where the arm is at `q`.
    pub fn to_space(&self, q: &JointVector<N>) -> Vec<f64> {
        let position = if self.is_cartesian() {
            self.model.tool_position(q)
        } else {
            nalgebra::Vector3::zeros()
        };
        self.coords
            .iter()
            .map(|c| match *c {
                Coordinate::Position(k) => position[k],
                Coordinate::Joint(i) => q[i],
            })
            .collect()
    }

    /// A configuration at `point`: for a Cartesian space, inverse kinematics from `seed` (pass
    /// the previous configuration along a path to keep it continuous); for a joint space, the
    /// reference with the space's joints set (the seed is not needed).
    pub fn from_space(
        &self,
        point: &[f64],
        seed: &JointVector<N>,
    ) -> Result<JointVector<N>, ArmCoordinatesError> {
        self.check_point(point)?;
        if !self.is_cartesian() {
            let mut q = self.reference;
            for (c, &v) in self.coords.iter().zip(point) {
                if let Coordinate::Joint(i) = *c {
                    q[i] = v;
                }
            }
            self.model
                .check_limits(&q)
                .map_err(ArmCoordinatesError::OutOfLimits)?;
            return Ok(q);
        }
        let (rotation, mask) = match self.orientation {
            Orientation::Held => (self.reference_pose.rotation, AxisMask::POSE),
            Orientation::Free => (self.reference_pose.rotation, AxisMask::POSITION),
        };
        self.solve(point, rotation, mask, seed)
    }

    /// A configuration at `point` of a Cartesian space with the tool turned to `rotation`
    /// (the tool frame's orientation in the root frame): inverse kinematics of the full pose
    /// from `seed`, within the joint limits, whatever [`ArmCoordinates::with_orientation`]
    /// says. A joint space has no tool orientation to set: it gives the configuration of
    /// [`ArmCoordinates::from_space`] and ignores `rotation`.
    pub fn from_space_oriented(
        &self,
        point: &[f64],
        rotation: &UnitQuaternion<f64>,
        seed: &JointVector<N>,
    ) -> Result<JointVector<N>, ArmCoordinatesError> {
        if !self.is_cartesian() {
            return self.from_space(point, seed);
        }
        self.check_point(point)?;
        self.solve(point, *rotation, AxisMask::POSE, seed)
    }

    fn check_point(&self, point: &[f64]) -> Result<(), ArmCoordinatesError> {
        if point.len() != self.coords.len() {
            return Err(ArmCoordinatesError::Dimension {
                expected: self.coords.len(),
                found: point.len(),
            });
        }
        if let Some((k, &value)) = point.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ArmCoordinatesError::NonFinite {
                column: self.columns[k].clone(),
                value,
            });
        }
        Ok(())
    }

    /// IK of a Cartesian point: the space's coordinates from `point`, the others from the
    /// reference pose, the tool turned to `rotation`, the axes of `mask`.
    fn solve(
        &self,
        point: &[f64],
        rotation: UnitQuaternion<f64>,
        mask: AxisMask,
        seed: &JointVector<N>,
    ) -> Result<JointVector<N>, ArmCoordinatesError> {
        let mut position = self.reference_pose.translation.vector;
        for (c, &v) in self.coords.iter().zip(point) {
            if let Coordinate::Position(k) = *c {
                position[k] = v;
            }
        }
        let target = IkTarget {
            pose: Isometry3::from_parts(Translation3::from(position), rotation),
            mask,
        };
        Ok(self.model.inverse_kinematics(&target, seed, &self.ik)?)
    }
}

fn parse_column(name: &str, dof: usize) -> Option<Coordinate> {
    match name {
        "x" => Some(Coordinate::Position(0)),
        "y" => Some(Coordinate::Position(1)),
        "z" => Some(Coordinate::Position(2)),
        _ => {
            let digits = name.strip_prefix('q')?;
            if digits.starts_with('0') || !digits.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            let i: usize = digits.parse().ok()?;
            (1..=dof).contains(&i).then(|| Coordinate::Joint(i - 1))
        }
    }
}
