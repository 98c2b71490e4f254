//! Inverse kinematics: damped least squares (Levenberg–Marquardt) on `k`'s forward kinematics
//! and Jacobian, inside the joint limits, from a seed configuration.
//!
//! Why not `k::JacobianIkSolver`: it unwraps inside (a singular pseudo-inverse panics), takes
//! fixed-size steps, and reports joint limits only by clamping. Here each step is damped
//! adaptively (large near singularities, vanishing near the solution, so convergence is
//! quadratic and 1e-9 m is cheap), joints pinned at a limit drop out of the step so the others
//! can still reach the target, and the solution is the one nearest the seed that the iteration
//! reaches: a sequence of nearby targets seeded with the previous answer gives a continuous
//! joint path, without branch flips.

use nalgebra::{Cholesky, Isometry3, SMatrix, SVector, Vector3, Vector6};

use crate::kin::Kinematics;
use crate::{JointLimits, JointVector};

/// Which components of the target the solver must reach, in the root frame: translation along
/// x, y, z and rotation about x, y, z. Free components are left to the seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisMask(pub [bool; 6]);

impl AxisMask {
    /// The whole pose.
    pub const POSE: Self = Self([true; 6]);
    /// The position only; the orientation follows from the seed.
    pub const POSITION: Self = Self([true, true, true, false, false, false]);
}

/// A pose for the tool frame and which of its components matter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkTarget {
    /// The tool frame's wanted pose in the root link's frame (m); masked-off components are
    /// ignored.
    pub pose: Isometry3<f64>,
    /// The components of `pose` the solver must reach.
    pub mask: AxisMask,
}

impl IkTarget {
    /// The whole pose, position and orientation.
    pub fn pose(pose: Isometry3<f64>) -> Self {
        Self {
            pose,
            mask: AxisMask::POSE,
        }
    }

    /// Tool origin at `position` (root frame, m), any orientation.
    pub fn position(position: Vector3<f64>) -> Self {
        Self {
            pose: Isometry3::translation(position.x, position.y, position.z),
            mask: AxisMask::POSITION,
        }
    }
}

/// Tolerances and effort.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Reached when the position error is below this, m.
    pub position_tolerance: f64,
    /// ... and the orientation error below this, rad.
    pub orientation_tolerance: f64,
    /// Jacobian evaluations before giving up.
    pub max_iterations: usize,
    /// Largest change of any joint in one step, rad. Where the Jacobian is nearly singular an
    /// undamped step can be huge and land on another branch of the solution; capping it keeps
    /// the iteration, and so the answer, near the seed.
    pub max_step: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-9,
            orientation_tolerance: 1e-9,
            max_iterations: 100,
            max_step: 0.2,
        }
    }
}

/// Why IK returned no configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error(
        "no configuration within the joint limits reaches the target from this seed: {position_error:.3e} m and {orientation_error:.3e} rad away after {iterations} iterations"
    )]
    /// The iteration ran out of [`IkOptions::max_iterations`] or stalled at a local minimum
    /// (the target is out of reach, or a joint limit blocks the way from this seed).
    NotConverged {
        /// Remaining distance of the tool origin from the target over the masked
        /// components, m.
        position_error: f64,
        /// Remaining rotation angle over the masked components, rad.
        orientation_error: f64,
        /// Steps taken before giving up.
        iterations: usize,
    },
    /// A NaN or infinite value in the input; nothing was solved.
    #[error("the {what} has a non-finite component")]
    NonFinite {
        /// `target` (the target pose) or `seed` (the seed configuration).
        what: &'static str,
    },
}

/// Damping bounds (λ², in m² per rad², i.e. the units of JᵀJ).
const LAMBDA_MIN: f64 = 1e-12;
const LAMBDA_MAX: f64 = 1e6;

pub(crate) fn solve<const N: usize>(
    kin: &Kinematics<N>,
    limits: &[JointLimits; N],
    target: &IkTarget,
    seed: &JointVector<N>,
    options: &IkOptions,
) -> Result<JointVector<N>, IkError> {
    let t = &target.pose;
    if !(t.translation.vector.iter().all(|x| x.is_finite())
        && t.rotation.coords.iter().all(|x| x.is_finite()))
    {
        return Err(IkError::NonFinite { what: "target" });
    }
    if !seed.iter().all(|x| x.is_finite()) {
        return Err(IkError::NonFinite { what: "seed" });
    }
    // A measured seed can sit a hair outside a limit; start from the nearest admissible point.
    let mut q = clamp(seed, limits);
    let (pose, mut jac) = kin.tool_pose_and_jacobian(&q);
    let mut err = pose_error(target, &pose);
    let mut lambda = 1e-6;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        if reached(&err, options) {
            return Ok(q);
        }
        iterations += 1;
        let Some(mut step) = damped_step(&jac, &err, &target.mask, &q, limits, lambda) else {
            break;
        };
        let largest = step.amax();
        if largest > options.max_step {
            step *= options.max_step / largest;
        }
        let trial = clamp(&(q + step), limits);
        let (trial_pose, trial_jac) = kin.tool_pose_and_jacobian(&trial);
        let trial_err = pose_error(target, &trial_pose);
        if trial_err.norm_squared() < err.norm_squared() {
            q = trial;
            err = trial_err;
            jac = trial_jac;
            lambda = (lambda * 0.1).max(LAMBDA_MIN);
        } else {
            lambda *= 10.0;
            if lambda > LAMBDA_MAX {
                break; // a local minimum of the error (unreachable, or blocked by a limit)
            }
        }
    }
    if reached(&err, options) {
        return Ok(q);
    }
    Err(IkError::NotConverged {
        position_error: err.fixed_rows::<3>(0).norm(),
        orientation_error: err.fixed_rows::<3>(3).norm(),
        iterations,
    })
}

fn reached(err: &Vector6<f64>, options: &IkOptions) -> bool {
    err.fixed_rows::<3>(0).norm() <= options.position_tolerance
        && err.fixed_rows::<3>(3).norm() <= options.orientation_tolerance
}

/// Target minus current, masked: translation (m) and rotation vector (rad), root frame.
fn pose_error(target: &IkTarget, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.pose.translation.vector - current.translation.vector;
    let dr = (target.pose.rotation * current.rotation.inverse()).scaled_axis();
    let mut e = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
    for (k, used) in target.mask.0.iter().enumerate() {
        if !used {
            e[k] = 0.0;
        }
    }
    e
}

/// One Levenberg–Marquardt step, (JᵀJ + λ I) dq = Jᵀ e, with masked rows removed (their error
/// is zero, and their Jacobian rows are zeroed) and joints that sit at a limit and would be
/// pushed past it taken out of the step.
fn damped_step<const N: usize>(
    jac: &SMatrix<f64, 6, N>,
    err: &Vector6<f64>,
    mask: &AxisMask,
    q: &JointVector<N>,
    limits: &[JointLimits; N],
    lambda: f64,
) -> Option<JointVector<N>> {
    let mut j = *jac;
    for (k, used) in mask.0.iter().enumerate() {
        if !used {
            j.row_mut(k).fill(0.0);
        }
    }
    let gradient: SVector<f64, N> = j.transpose() * err;
    for (i, l) in limits.iter().enumerate() {
        let at_lower = q[i] <= l.lower && gradient[i] < 0.0;
        let at_upper = q[i] >= l.upper && gradient[i] > 0.0;
        if at_lower || at_upper {
            j.column_mut(i).fill(0.0);
        }
    }
    let g: SVector<f64, N> = j.transpose() * err;
    let mut h: SMatrix<f64, N, N> = j.transpose() * j;
    for i in 0..N {
        h[(i, i)] += lambda;
    }
    let chol = Cholesky::new(h)?;
    let step = chol.solve(&g);
    step.iter().all(|x| x.is_finite()).then_some(step)
}

fn clamp<const N: usize>(q: &JointVector<N>, limits: &[JointLimits; N]) -> JointVector<N> {
    JointVector::<N>::from_fn(|i, _| q[i].clamp(limits[i].lower, limits[i].upper))
}
