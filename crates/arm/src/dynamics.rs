//! Rigid-body dynamics of the arm, ours and in f64 (`k` has none): recursive Newton–Euler
//! inverse dynamics, gravity torques, the composite-rigid-body mass matrix, forward dynamics by
//! Cholesky, the energies, and an allocation-free tool pose and Jacobian for control loops.
//!
//! Conventions: body i is the link moved by joint i, with every link fixed to it merged in
//! (see `description`). Joint i turns body i about `axis` (in body i's frame) at the origin of
//! its joint frame. Spatial vectors are [angular; linear]. Every method works on the stack and
//! allocates nothing: the driver calls `gravity_torques` in its control loop, the simulator
//! calls `forward_dynamics` at 1 kHz and more.

use nalgebra::{Cholesky, Isometry3, Matrix3, Matrix6, SMatrix, Translation3, UnitQuaternion};
use nalgebra::{Rotation3, Vector3, Vector6};

use crate::JointVector;
use crate::description::{ChainDescription, Inertial, UrdfError};

/// Magnitude of the default gravity, m/s² (along -z of the root frame).
pub const GRAVITY: f64 = 9.81;

/// Why a dynamics query has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// [`Dynamics::forward_dynamics`] could not factor M(q) (Cholesky failed) or its solve
    /// gave non-finite accelerations.
    #[error(
        "the mass matrix is not positive definite at this configuration (a non-finite joint value, or a joint with no inertia beyond it)"
    )]
    NotPositiveDefinite,
    #[error("payload {field}: {reason}")]
    /// [`Dynamics::set_payload`] refused the payload; the previous one stays.
    InvalidPayload {
        /// `mass`, `com` or `inertia`.
        field: &'static str,
        /// What that field must be.
        reason: &'static str,
    },
    /// [`Dynamics::set_gravity`] was given a vector with a NaN or infinite component; the
    /// previous gravity stays.
    #[error("gravity must be a finite vector")]
    InvalidGravity,
}

/// A load held by the tool: a rigid body described in the tool frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    /// kg
    pub mass: f64,
    /// Centre of mass in the tool frame, m.
    pub com: Vector3<f64>,
    /// Inertia about the centre of mass, tool frame axes, kg m² (zero for a point mass).
    pub inertia: Matrix3<f64>,
}

impl Payload {
    /// A point mass at `com` (tool frame).
    pub fn point(mass: f64, com: Vector3<f64>) -> Self {
        Self {
            mass,
            com,
            inertia: Matrix3::zeros(),
        }
    }
}

#[derive(Debug, Clone)]
struct Body {
    /// Joint frame in the parent body's frame at q = 0.
    tree_rot: Matrix3<f64>,
    tree_pos: Vector3<f64>,
    /// Unit rotation axis in this body's frame.
    axis: Vector3<f64>,
    /// This body's inertia in its frame (the last body includes the payload).
    inertial: Inertial,
    /// The same as a 6x6 spatial inertia about the body frame's origin.
    spatial: Matrix6<f64>,
}

/// The arm's rigid-body model with `N` revolute joints.
///
/// Gravity is a vector in the root link's frame (default `[0, 0, -9.81]` m/s²: the root's z
/// points up). Torques are what the joints must apply, N m.
#[derive(Debug, Clone)]
pub struct Dynamics<const N: usize> {
    bodies: [Body; N],
    /// The last body without the payload, so the payload can change.
    last_bare: Inertial,
    /// Tool frame in the last body's frame.
    tool: Isometry3<f64>,
    payload: Option<Payload>,
    gravity: Vector3<f64>,
}

impl<const N: usize> Dynamics<N> {
    /// The dynamics of a chain read from a URDF; fails if the chain has not `N` moving joints.
    pub fn new(desc: &ChainDescription) -> Result<Self, UrdfError> {
        let bodies: Vec<Body> = desc
            .joints
            .iter()
            .map(|j| Body {
                tree_rot: j.origin.rotation.to_rotation_matrix().into_inner(),
                tree_pos: j.origin.translation.vector,
                axis: j.axis.into_inner(),
                inertial: j.body,
                spatial: spatial_inertia(&j.body),
            })
            .collect();
        let found = bodies.len();
        let bodies: [Body; N] = bodies.try_into().map_err(|_| UrdfError::DofMismatch {
            file: desc.file.clone(),
            tool: desc.tool_link.clone(),
            expected: N,
            found,
        })?;
        let last_bare = bodies.last().map_or(Inertial::ZERO, |b| b.inertial);
        Ok(Self {
            bodies,
            last_bare,
            tool: desc.tool,
            payload: None,
            gravity: Vector3::new(0.0, 0.0, -GRAVITY),
        })
    }

    /// Gravity in the root link's frame, m/s².
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Sets gravity (root link frame, m/s²), e.g. for an arm mounted on a wall or tilted base.
    pub fn set_gravity(&mut self, gravity: Vector3<f64>) -> Result<(), DynamicsError> {
        if !gravity.iter().all(|x| x.is_finite()) {
            return Err(DynamicsError::InvalidGravity);
        }
        self.gravity = gravity;
        Ok(())
    }

    /// The load last set with [`Dynamics::set_payload`] (already folded into the last body's
    /// inertia), `None` for a bare tool.
    pub fn payload(&self) -> Option<&Payload> {
        self.payload.as_ref()
    }

    /// Adds (or with `None` removes) a load at the tool; it becomes part of the last body.
    pub fn set_payload(&mut self, payload: Option<Payload>) -> Result<(), DynamicsError> {
        let bad = |field, reason| Err(DynamicsError::InvalidPayload { field, reason });
        if let Some(p) = &payload {
            if !(p.mass.is_finite() && p.mass >= 0.0) {
                return bad("mass", "must be finite and non-negative");
            }
            if !p.com.iter().all(|x| x.is_finite()) {
                return bad("com", "must be finite");
            }
            let asymmetry = (p.inertia - p.inertia.transpose()).amax();
            if !p.inertia.iter().all(|x| x.is_finite())
                || asymmetry > 1e-12 * (1.0 + p.inertia.amax())
            {
                return bad("inertia", "must be finite and symmetric");
            }
        }
        let Some(last) = self.bodies.last_mut() else {
            return Ok(());
        };
        last.inertial = match &payload {
            None => self.last_bare,
            Some(p) => {
                let load = Inertial {
                    mass: p.mass,
                    com: p.com,
                    inertia: p.inertia,
                };
                self.last_bare.merged(&load.transformed(&self.tool))
            }
        };
        last.spatial = spatial_inertia(&last.inertial);
        self.payload = payload;
        Ok(())
    }

    /// Total mass of the moving bodies (with the payload), kg.
    pub fn moving_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.inertial.mass).sum()
    }

    /// Joint torques that produce accelerations `qdd` at state (`q`, `qd`):
    /// tau = M(q) qdd + C(q, qd) qd + g(q).
    pub fn inverse_dynamics(
        &self,
        q: &JointVector<N>,
        qd: &JointVector<N>,
        qdd: &JointVector<N>,
    ) -> JointVector<N> {
        self.rnea(q, qd, qdd, &self.gravity)
    }

    /// Gravity torques g(q): what the joints must apply to hold the arm still. The driver's
    /// teach mode sends these every cycle.
    pub fn gravity_torques(&self, q: &JointVector<N>) -> JointVector<N> {
        // RNEA with qd = qdd = 0: no angular terms, only the base's upward acceleration -g
        // carried out to each body.
        let mut rot = [Matrix3::zeros(); N];
        let mut f = [Vector3::zeros(); N];
        let mut n = [Vector3::zeros(); N];
        let mut a = -self.gravity;
        for (i, b) in self.bodies.iter().enumerate() {
            let r = b.tree_rot * axis_rotation(&b.axis, q[i]);
            a = r.tr_mul(&a);
            f[i] = a * b.inertial.mass;
            n[i] = b.inertial.com.cross(&f[i]);
            rot[i] = r;
        }
        self.backward(&rot, &mut f, &mut n)
    }

    /// The velocity-dependent and gravity terms together, C(q, qd) qd + g(q): the torques that
    /// give zero acceleration.
    pub fn bias_torques(&self, q: &JointVector<N>, qd: &JointVector<N>) -> JointVector<N> {
        self.rnea(q, qd, &JointVector::zeros(), &self.gravity)
    }

    /// Coriolis and centrifugal torques C(q, qd) qd alone.
    pub fn coriolis_torques(&self, q: &JointVector<N>, qd: &JointVector<N>) -> JointVector<N> {
        self.rnea(q, qd, &JointVector::zeros(), &Vector3::zeros())
    }

    /// Joint-space mass matrix M(q), symmetric positive definite, by the composite rigid body
    /// algorithm.
    pub fn mass_matrix(&self, q: &JointVector<N>) -> SMatrix<f64, N, N> {
        let mut x = [Matrix6::zeros(); N];
        let mut composite = [Matrix6::zeros(); N];
        for (i, b) in self.bodies.iter().enumerate() {
            let r = b.tree_rot * axis_rotation(&b.axis, q[i]);
            x[i] = motion_transform(&r, &b.tree_pos);
            composite[i] = b.spatial;
        }
        for i in (1..N).rev() {
            let child = x[i].transpose() * composite[i] * x[i];
            composite[i - 1] += child;
        }
        let mut m = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            let s_i = motion_axis(&self.bodies[i].axis);
            let mut force = composite[i] * s_i;
            m[(i, i)] = s_i.dot(&force);
            let mut j = i;
            while j > 0 {
                force = x[j].transpose() * force;
                j -= 1;
                let v = motion_axis(&self.bodies[j].axis).dot(&force);
                m[(i, j)] = v;
                m[(j, i)] = v;
            }
        }
        m
    }

    /// Joint accelerations qdd = M(q)^-1 (tau - C(q, qd) qd - g(q)) under joint torques `tau`
    /// (motor, external and friction torques summed by the caller).
    pub fn forward_dynamics(
        &self,
        q: &JointVector<N>,
        qd: &JointVector<N>,
        tau: &JointVector<N>,
    ) -> Result<JointVector<N>, DynamicsError> {
        let m = self.mass_matrix(q);
        let rhs = tau - self.bias_torques(q, qd);
        let chol = Cholesky::new(m).ok_or(DynamicsError::NotPositiveDefinite)?;
        let qdd = chol.solve(&rhs);
        if qdd.iter().all(|x| x.is_finite()) {
            Ok(qdd)
        } else {
            Err(DynamicsError::NotPositiveDefinite)
        }
    }

    /// Kinetic energy, J, summed over the bodies from their own velocities (independent of
    /// `mass_matrix`, so the two check each other).
    pub fn kinetic_energy(&self, q: &JointVector<N>, qd: &JointVector<N>) -> f64 {
        let mut w = Vector3::zeros();
        let mut v = Vector3::zeros(); // velocity of the body frame's origin
        let mut energy = 0.0;
        for (i, b) in self.bodies.iter().enumerate() {
            let r = b.tree_rot * axis_rotation(&b.axis, q[i]);
            v = r.tr_mul(&(v + w.cross(&b.tree_pos)));
            w = r.tr_mul(&w) + b.axis * qd[i];
            let vc = v + w.cross(&b.inertial.com);
            energy +=
                0.5 * b.inertial.mass * vc.norm_squared() + 0.5 * w.dot(&(b.inertial.inertia * w));
        }
        energy
    }

    /// Potential energy in the gravity field, J, zero with every centre of mass at the root
    /// frame's origin.
    pub fn potential_energy(&self, q: &JointVector<N>) -> f64 {
        let frames = self.world_frames(q);
        self.bodies
            .iter()
            .zip(frames.iter())
            .map(|(b, (r, p))| -b.inertial.mass * self.gravity.dot(&(r * b.inertial.com + p)))
            .sum()
    }

    /// Pose of the tool frame in the root link's frame, computed here without `k`, without
    /// locks and without allocating, for control loops (the same pose as
    /// `Kinematics::tool_pose`; a test holds the two together).
    pub fn tool_pose(&self, q: &JointVector<N>) -> Isometry3<f64> {
        let frames = self.world_frames(q);
        let (r, p) = frames
            .last()
            .copied()
            .unwrap_or((Matrix3::identity(), Vector3::zeros()));
        let last = Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        );
        last * self.tool
    }

    /// Geometric Jacobian of the tool frame in the root frame, rows [linear; angular], without
    /// `k` (see `tool_pose`): the simulator maps a force at the tool to joint torques with its
    /// transpose every step.
    pub fn tool_jacobian(&self, q: &JointVector<N>) -> SMatrix<f64, 6, N> {
        let frames = self.world_frames(q);
        let tool = self.tool_pose(q).translation.vector;
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        for (i, (b, (r, p))) in self.bodies.iter().zip(frames.iter()).enumerate() {
            let z = r * b.axis;
            let lin = z.cross(&(tool - p));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        jac
    }

    /// Each body's frame in the root frame: rotation and origin.
    fn world_frames(&self, q: &JointVector<N>) -> [(Matrix3<f64>, Vector3<f64>); N] {
        let mut out = [(Matrix3::identity(), Vector3::zeros()); N];
        let mut rot = Matrix3::identity();
        let mut pos = Vector3::zeros();
        for (i, b) in self.bodies.iter().enumerate() {
            pos += rot * b.tree_pos;
            rot *= b.tree_rot * axis_rotation(&b.axis, q[i]);
            out[i] = (rot, pos);
        }
        out
    }

    /// Recursive Newton–Euler, every quantity in the moving body's own frame. Gravity enters
    /// as an upward acceleration of the base, so the result includes g(q).
    fn rnea(
        &self,
        q: &JointVector<N>,
        qd: &JointVector<N>,
        qdd: &JointVector<N>,
        gravity: &Vector3<f64>,
    ) -> JointVector<N> {
        let mut rot = [Matrix3::zeros(); N];
        let mut f = [Vector3::zeros(); N];
        let mut n = [Vector3::zeros(); N];
        let mut w = Vector3::zeros();
        let mut wd = Vector3::zeros();
        let mut a = -gravity;
        for (i, b) in self.bodies.iter().enumerate() {
            let r = b.tree_rot * axis_rotation(&b.axis, q[i]);
            let p = &b.tree_pos;
            a = r.tr_mul(&(a + wd.cross(p) + w.cross(&w.cross(p))));
            let w_parent = r.tr_mul(&w);
            let spin = b.axis * qd[i];
            w = w_parent + spin;
            wd = r.tr_mul(&wd) + b.axis * qdd[i] + w_parent.cross(&spin);
            let c = &b.inertial.com;
            let a_com = a + wd.cross(c) + w.cross(&w.cross(c));
            let inertia = &b.inertial.inertia;
            f[i] = a_com * b.inertial.mass;
            n[i] = inertia * wd + w.cross(&(inertia * w)) + c.cross(&f[i]);
            rot[i] = r;
        }
        self.backward(&rot, &mut f, &mut n)
    }

    /// The tip-to-base pass shared by `rnea` and `gravity_torques`: adds each body's children's
    /// force and moment (about its origin) and projects the moment on the joint axis.
    fn backward(
        &self,
        rot: &[Matrix3<f64>; N],
        f: &mut [Vector3<f64>; N],
        n: &mut [Vector3<f64>; N],
    ) -> JointVector<N> {
        let mut tau = JointVector::<N>::zeros();
        for i in (0..N).rev() {
            if i + 1 < N {
                let r = &rot[i + 1];
                let fc = r * f[i + 1];
                let nc = r * n[i + 1] + self.bodies[i + 1].tree_pos.cross(&fc);
                f[i] += fc;
                n[i] += nc;
            }
            tau[i] = n[i].dot(&self.bodies[i].axis);
        }
        tau
    }
}

/// Rotation by `angle` about the unit vector `axis` (Rodrigues).
fn axis_rotation(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    Matrix3::identity() * c + axis.cross_matrix() * s + axis * axis.transpose() * (1.0 - c)
}

/// Plücker motion transform from a parent frame to a child frame whose pose in the parent is
/// (rotation `r`, origin `p`): [[E, 0], [-E p×, E]] with E = rᵀ.
fn motion_transform(r: &Matrix3<f64>, p: &Vector3<f64>) -> Matrix6<f64> {
    let e = r.transpose();
    let mut x = Matrix6::zeros();
    x.fixed_view_mut::<3, 3>(0, 0).copy_from(&e);
    x.fixed_view_mut::<3, 3>(3, 3).copy_from(&e);
    x.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-e * p.cross_matrix()));
    x
}

/// Spatial inertia about the body frame's origin, [angular; linear] ordering.
fn spatial_inertia(b: &Inertial) -> Matrix6<f64> {
    let cx = b.com.cross_matrix();
    let m = b.mass;
    let mut s = Matrix6::zeros();
    s.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(b.inertia - cx * cx * m));
    s.fixed_view_mut::<3, 3>(0, 3).copy_from(&(cx * m));
    s.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(cx.transpose() * m));
    s.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * m));
    s
}

/// Motion subspace of a revolute joint about `axis`.
fn motion_axis(axis: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(axis.x, axis.y, axis.z, 0.0, 0.0, 0.0)
}
