//! The one module that talks to `k` 0.32, and so the only place where nalgebra 0.30 (k's) meets
//! nalgebra 0.33 (ours): forward kinematics and the geometric Jacobian of the tool frame.
//!
//! Everything that crosses this module's boundary is a nalgebra 0.33 type or a plain array.

use std::sync::{Mutex, MutexGuard, PoisonError};

use k::nalgebra as na30;
use nalgebra::{Isometry3, Quaternion, SMatrix, Translation3, UnitQuaternion};

use crate::JointVector;
use crate::description::{ChainDescription, UrdfError};

/// Forward kinematics and Jacobian of the tool frame through `k`.
///
/// `k` keeps joint positions inside its chain, so a query is "set positions, then read": the
/// chain sits behind a mutex to make that pair atomic, which keeps `Kinematics` `Sync` and its
/// methods `&self`. Each call costs a lock and, for the Jacobian, `k`'s allocations: fine for
/// planning and IK, not meant for a hard real-time loop (see `Dynamics::tool_pose` for that).
#[derive(Debug)]
pub struct Kinematics<const N: usize> {
    chain: Mutex<k::SerialChain<f64>>,
}

impl<const N: usize> Kinematics<N> {
    /// Builds `k`'s chain from the root to the description's tool link and checks that `k`
    /// sees the same moving joints, in the same order, as the description.
    pub(crate) fn new(desc: &ChainDescription) -> Result<Self, UrdfError> {
        let chain = serial_chain(&desc.robot, &desc.tool_link, &desc.file)?;
        let names: Vec<String> = chain.iter_joints().map(|j| j.name.clone()).collect();
        let expected: Vec<&str> = desc.joint_names().collect();
        // A count that differs (k's or the description's) is a DOF problem; same count and
        // another joint somewhere is an order problem, named by the first joint that differs.
        if let Some(found) = [names.len(), expected.len()].into_iter().find(|&n| n != N) {
            return Err(UrdfError::DofMismatch {
                file: desc.file.clone(),
                tool: desc.tool_link.clone(),
                expected: N,
                found,
            });
        }
        if let Some(index) = (0..N).find(|&i| names[i] != expected[i]) {
            return Err(UrdfError::JointOrder {
                file: desc.file.clone(),
                tool: desc.tool_link.clone(),
                index,
                expected: expected.iter().map(|&j| j.to_owned()).collect(),
                found: names,
            });
        }
        Ok(Self {
            chain: Mutex::new(chain),
        })
    }

    /// Pose of the tool frame in the root link's frame.
    pub fn tool_pose(&self, q: &JointVector<N>) -> Isometry3<f64> {
        let chain = self.set(q);
        iso_from_k(&chain.end_transform())
    }

    /// Geometric Jacobian of the tool frame in the root link's frame: rows 0..3 map joint
    /// velocities to the tool origin's linear velocity (m/s), rows 3..6 to the angular
    /// velocity (rad/s).
    pub fn jacobian(&self, q: &JointVector<N>) -> SMatrix<f64, 6, N> {
        self.tool_pose_and_jacobian(q).1
    }

    /// Both at one configuration, under one lock (what an IK iteration needs).
    pub fn tool_pose_and_jacobian(
        &self,
        q: &JointVector<N>,
    ) -> (Isometry3<f64>, SMatrix<f64, 6, N>) {
        let chain = self.set(q);
        let pose = iso_from_k(&chain.end_transform());
        let j = k::jacobian(&chain);
        let jac = SMatrix::<f64, 6, N>::from_fn(|r, c| j[(r, c)]);
        (pose, jac)
    }

    fn set(&self, q: &JointVector<N>) -> MutexGuard<'_, k::SerialChain<f64>> {
        // A poisoned lock only means another thread panicked between "set" and "read"; every
        // call sets all positions first, so the chain's state is still usable.
        let chain = self.chain.lock().unwrap_or_else(PoisonError::into_inner);
        // Limits are the model's business (IK clamps to them); FK must answer for any q.
        chain.set_joint_positions_unchecked(q.as_slice());
        chain
    }
}

impl<const N: usize> Clone for Kinematics<N> {
    fn clone(&self) -> Self {
        // `k::SerialChain::clone` builds new nodes (a deep copy), so the clone's positions are
        // its own and the two never race.
        let chain = self
            .chain
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        Self {
            chain: Mutex::new(chain),
        }
    }
}

fn serial_chain(
    robot: &urdf_rs::Robot,
    tool_link: &str,
    file: &str,
) -> Result<k::SerialChain<f64>, UrdfError> {
    let tree = k::Chain::<f64>::from(robot);
    let end = tree
        .find_link(tool_link)
        .ok_or_else(|| UrdfError::UnknownTool {
            file: file.to_owned(),
            link: tool_link.to_owned(),
        })?;
    Ok(k::SerialChain::from_end(end))
}

fn iso_from_k(t: &na30::Isometry3<f64>) -> Isometry3<f64> {
    let v = &t.translation.vector;
    let q = &t.rotation.quaternion().coords; // [i, j, k, w]
    Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}
