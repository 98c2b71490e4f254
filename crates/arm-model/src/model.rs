//! `ArmModel`: one arm's URDF chain with its kinematics (through `k`), inverse kinematics,
//! dynamics and the joint limits in force.

use std::path::Path;

use nalgebra::{Isometry3, SMatrix, Vector3};

use crate::config::ArmConfig;
use crate::description::{ChainDescription, UrdfError};
use crate::dynamics::Dynamics;
use crate::ik::{self, IkError, IkOptions, IkTarget};
use crate::kin::Kinematics;
use crate::{JointLimits, JointVector};

/// A joint value outside its limits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("joint `{joint}` at {value} rad is outside [{lower}, {upper}] rad")]
pub struct LimitViolation {
    /// The URDF name of the first joint outside its range, root to tool.
    pub joint: String,
    /// Its position, rad (NaN counts as outside).
    pub value: f64,
    /// The limits in force, rad.
    pub lower: f64,
    /// The limits in force, rad.
    pub upper: f64,
}

/// Limits that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "joint `{joint}`: limits [{lower}, {upper}] rad, {velocity} rad/s, {effort} N m: the position range must be non-empty and not NaN, speed and effort positive"
)]
pub struct InvalidLimits {
    /// The URDF name of the first joint whose limits were refused.
    pub joint: String,
    /// The refused lower position limit, rad.
    pub lower: f64,
    /// The refused upper position limit, rad.
    pub upper: f64,
    /// The refused speed limit, rad/s.
    pub velocity: f64,
    /// The refused torque limit, N m.
    pub effort: f64,
}

/// The arm model with `N` moving joints (Manfred: 6, the default).
///
/// Limits: the URDF's by default; [`ArmModel::from_config`] applies the tighter operational
/// limits of the arm's TOML, and those are what IK respects.
#[derive(Debug, Clone)]
pub struct ArmModel<const N: usize = 6> {
    description: ChainDescription,
    names: [String; N],
    limits: [JointLimits; N],
    kinematics: Kinematics<N>,
    dynamics: Dynamics<N>,
}

impl<const N: usize> ArmModel<N> {
    /// The chain from the URDF's root link to `tool_link`.
    pub fn from_urdf_file(path: impl AsRef<Path>, tool_link: &str) -> Result<Self, UrdfError> {
        Self::from_description(ChainDescription::from_file(path.as_ref(), tool_link)?)
    }

    /// As `from_urdf_file`, from text; `file` names it in errors.
    pub fn from_urdf_str(text: &str, file: &str, tool_link: &str) -> Result<Self, UrdfError> {
        Self::from_description(ChainDescription::from_str(text, file, tool_link)?)
    }

    /// The arm an [`ArmConfig`] describes: its URDF and tool frame, with the config's joint
    /// limits (which `ArmConfig::load` checked lie within the URDF's) and its `[payload]`.
    pub fn from_config(config: &ArmConfig) -> Result<Self, UrdfError> {
        let mut model = match config.chain() {
            Some(chain) => Self::from_description(chain.clone())?,
            None => Self::from_urdf_file(config.urdf_path(), &config.tool_frame)?,
        };
        let found = config.joints.len();
        if found != N {
            return Err(UrdfError::DofMismatch {
                file: config.source().display().to_string(),
                tool: config.tool_frame.clone(),
                expected: N,
                found,
            });
        }
        for (limit, joint) in model.limits.iter_mut().zip(&config.joints) {
            *limit = joint.limits();
        }
        if let Some(p) = &config.payload {
            model
                .dynamics
                .set_payload(Some(p.payload()))
                .map_err(|e| UrdfError::Payload {
                    file: config.source().display().to_string(),
                    source: e,
                })?;
        }
        Ok(model)
    }

    /// The model of an already parsed chain, with the URDF's limits. Fails if the chain does
    /// not have `N` moving joints or a joint moves no inertia about its axis (M(q) would be
    /// singular and forward dynamics would fail).
    pub fn from_description(description: ChainDescription) -> Result<Self, UrdfError> {
        let kinematics = Kinematics::new(&description)?;
        let dynamics = Dynamics::new(&description)?;
        let names = std::array::from_fn(|i| description.joints[i].name.clone());
        let limits = std::array::from_fn(|i| description.joints[i].limits);
        // Every joint must move some inertia, or M(q) is singular and forward dynamics fails.
        let m = dynamics.mass_matrix(&JointVector::zeros());
        if let Some(i) = (0..N).find(|&i| m[(i, i)].is_nan() || m[(i, i)] <= 1e-12) {
            return Err(UrdfError::InvalidJoint {
                file: description.file.clone(),
                joint: description.joints[i].name.clone(),
                field: "inertia moved about the axis",
                value: m[(i, i)],
                reason: "every moving joint must carry a body with inertia about its axis",
            });
        }
        Ok(Self {
            description,
            names,
            limits,
            kinematics,
            dynamics,
        })
    }

    /// The URDF (file name, links, joints, tool offset) the model was built from.
    pub fn description(&self) -> &ChainDescription {
        &self.description
    }

    /// Moving joint names, root to tool.
    pub fn joint_names(&self) -> &[String; N] {
        &self.names
    }

    /// The limits in force (see the type's documentation).
    pub fn limits(&self) -> &[JointLimits; N] {
        &self.limits
    }

    /// Replaces the limits in force (the URDF's, or the config's): IK then stays inside these.
    pub fn with_limits(mut self, limits: [JointLimits; N]) -> Result<Self, InvalidLimits> {
        for (name, l) in self.names.iter().zip(&limits) {
            let ok = l.lower <= l.upper && l.velocity > 0.0 && l.effort > 0.0;
            if !ok {
                return Err(InvalidLimits {
                    joint: name.clone(),
                    lower: l.lower,
                    upper: l.upper,
                    velocity: l.velocity,
                    effort: l.effort,
                });
            }
        }
        self.limits = limits;
        Ok(self)
    }

    /// The first joint outside its position limits, if any.
    pub fn check_limits(&self, q: &JointVector<N>) -> Result<(), LimitViolation> {
        match (0..N).find(|&i| !self.limits[i].contains(q[i])) {
            None => Ok(()),
            Some(i) => Err(LimitViolation {
                joint: self.names[i].clone(),
                value: q[i],
                lower: self.limits[i].lower,
                upper: self.limits[i].upper,
            }),
        }
    }

    /// Pose of the tool frame in the root link's frame.
    pub fn tool_pose(&self, q: &JointVector<N>) -> Isometry3<f64> {
        self.kinematics.tool_pose(q)
    }

    /// Tool origin in the root link's frame, m: the `x,y,z` of a recorded demonstration.
    pub fn tool_position(&self, q: &JointVector<N>) -> Vector3<f64> {
        self.kinematics.tool_pose(q).translation.vector
    }

    /// Geometric Jacobian of the tool frame, rows [linear; angular], root frame.
    pub fn jacobian(&self, q: &JointVector<N>) -> SMatrix<f64, 6, N> {
        self.kinematics.jacobian(q)
    }

    /// Joint positions within the limits that put the tool on `target`, found from `seed`.
    pub fn inverse_kinematics(
        &self,
        target: &IkTarget,
        seed: &JointVector<N>,
        options: &IkOptions,
    ) -> Result<JointVector<N>, IkError> {
        ik::solve(&self.kinematics, &self.limits, target, seed, options)
    }

    /// Forward kinematics and Jacobians, for callers that need more than the tool pose.
    pub fn kinematics(&self) -> &Kinematics<N> {
        &self.kinematics
    }

    /// Gravity torques, mass matrix and forward dynamics, with the payload and gravity set on
    /// this model.
    pub fn dynamics(&self) -> &Dynamics<N> {
        &self.dynamics
    }

    /// For a payload or a different gravity vector.
    pub fn dynamics_mut(&mut self) -> &mut Dynamics<N> {
        &mut self.dynamics
    }
}
