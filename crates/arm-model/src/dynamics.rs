//! Rigid-body dynamics of the arm, ours and in f64 (`k` has none): recursive Newton–Euler
//! inverse dynamics, gravity torques, the composite-rigid-body mass matrix, forward dynamics by
//! Cholesky, the energies, and an allocation-free tool pose and Jacobian for control loops.
//!
//! Conventions: body i is the link moved by joint i, with every link fixed to it merged in
//! (see `description`). Joint i turns body i about `axis` (in body i's frame) at the origin of
//! its joint frame. Spatial vectors are [angular; linear]. Every method works on the stack and
//! allocates nothing: the driver calls `gravity_torques` in its control loop, the simulator
//! calls `mass_matrix` and `bias_torques` every physics substep (0.5 to 1 kHz).
//!
//! Cost: CI runs the simulator in a guest that emulates floating point, so the recursions
//! count flops. Internally each body's frame is turned so that its joint axis is +z (a joint
//! is then Rz(q) after a fixed rotation, and S = e_z picks a component); fixed rotations that
//! are quarter turns are applied as axis permutations; inertias stay mass, first moment and
//! rotational inertia. Results equal the plain dense 6x6 algorithms to rounding
//! (`tests/dynamics_reference.rs` keeps those as the reference).

use nalgebra::{Cholesky, Isometry3, Matrix3, SMatrix, Translation3, Unit, UnitQuaternion};
use nalgebra::{Rotation3, Vector3};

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

/// No load: a bare flange.
impl Default for Payload {
    fn default() -> Self {
        Payload::point(0.0, Vector3::zeros())
    }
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
    /// Joint frame at q = 0 in the parent body's frame, both frames re-expressed so that their
    /// joint axis is +z (see `axis_frame`).
    tree_rot: TreeRotation,
    tree_pos: Vector3<f64>,
    /// This body's frame as described (axis along `axis`) rotated to the frame the algorithms
    /// use, whose +z is the joint axis: a revolute joint is then a rotation about z, two
    /// multiplications per column instead of a Rodrigues matrix, and S = e_z picks a component.
    /// The identity for a joint about +z, as all of Manfred's are.
    axis_frame: Matrix3<f64>,
    /// This body's inertia in the re-expressed frame (the last body includes the payload).
    inertial: Inertial,
    /// Its first moment m c and rotational inertia about the frame's origin: the spatial
    /// inertia in the structured form the recursions use.
    moment: Vector3<f64>,
    inertia_origin: Matrix3<f64>,
}

impl Body {
    /// Rotation of this body's frame in its parent's at joint angle `angle`: T Rz(angle).
    fn joint_rotation(&self, angle: f64) -> JointRotation {
        let (s, c) = angle.sin_cos();
        match &self.tree_rot {
            TreeRotation::Axes(t) => JointRotation::Axes(*t, c, s),
            TreeRotation::General(t) => {
                let (x, y) = (t.column(0), t.column(1));
                JointRotation::General(Matrix3::from_columns(&[
                    x * c + y * s,
                    y * c - x * s,
                    t.column(2).into_owned(),
                ]))
            }
        }
    }

    /// Sets the inertia (given in the described frame) and what is derived from it.
    fn set_inertial(&mut self, described: &Inertial) {
        let p = &self.axis_frame;
        let inertial = Inertial {
            mass: described.mass,
            com: p.tr_mul(&described.com),
            inertia: p.tr_mul(&(described.inertia * p)),
        };
        let (m, c) = (inertial.mass, inertial.com);
        let io =
            inertial.inertia + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * m;
        self.moment = c * m;
        self.inertia_origin = io;
        self.inertial = inertial;
    }
}

/// The arm's rigid-body model with `N` revolute joints.
///
/// Gravity is a vector in the root link's frame (default `[0, 0, -9.81]` m/s²: the root's z
/// points up). Torques are what the joints must apply, N m.
///
/// The recursions keep every transform as a rotation and a translation and every inertia as
/// mass, first moment and rotational inertia about the body origin (Featherstone's structured
/// spatial algebra), never as 6x6 matrices: the simulator calls `mass_matrix` and
/// `bias_torques` every physics substep, in CI inside a guest that emulates floating point.
#[derive(Debug, Clone)]
pub struct Dynamics<const N: usize> {
    bodies: [Body; N],
    /// The last body without the payload, in its described frame, so the payload can change.
    last_bare: Inertial,
    /// Tool frame in the last body's described frame (where a payload is given).
    tool: Isometry3<f64>,
    /// The same in the last body's re-expressed frame.
    tool_rot: Matrix3<f64>,
    tool_pos: Vector3<f64>,
    payload: Option<Payload>,
    gravity: Vector3<f64>,
}

impl<const N: usize> Dynamics<N> {
    /// The dynamics of a chain read from a URDF; fails if the chain has not `N` moving joints.
    pub fn new(desc: &ChainDescription) -> Result<Self, UrdfError> {
        let mut parent_frame = Matrix3::identity();
        let bodies: Vec<Body> = desc
            .joints
            .iter()
            .map(|j| {
                let axis_frame = frame_with_z_along(&j.axis);
                let tree_rot = j.origin.rotation.to_rotation_matrix().into_inner();
                let mut b = Body {
                    tree_rot: TreeRotation::new(parent_frame.tr_mul(&(tree_rot * axis_frame))),
                    tree_pos: parent_frame.tr_mul(&j.origin.translation.vector),
                    axis_frame,
                    inertial: Inertial::ZERO,
                    moment: Vector3::zeros(),
                    inertia_origin: Matrix3::zeros(),
                };
                b.set_inertial(&j.body);
                parent_frame = axis_frame;
                b
            })
            .collect();
        let found = bodies.len();
        let bodies: [Body; N] = bodies.try_into().map_err(|_| UrdfError::DofMismatch {
            file: desc.file.clone(),
            tool: desc.tool_link.clone(),
            expected: N,
            found,
        })?;
        let last_bare = desc.joints.last().map_or(Inertial::ZERO, |j| j.body);
        let tool_rot = desc.tool.rotation.to_rotation_matrix().into_inner();
        Ok(Self {
            bodies,
            last_bare,
            tool: desc.tool,
            tool_rot: parent_frame.tr_mul(&tool_rot),
            tool_pos: parent_frame.tr_mul(&desc.tool.translation.vector),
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
        let described = match &payload {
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
        last.set_inertial(&described);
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
        self.rnea(&self.joint_rotations(q), qd, qdd, &self.gravity)
    }

    /// Gravity torques g(q): what the joints must apply to hold the arm still. The driver's
    /// teach mode sends these every cycle.
    pub fn gravity_torques(&self, q: &JointVector<N>) -> JointVector<N> {
        // RNEA with qd = qdd = 0: no angular terms, only the base's upward acceleration -g
        // carried out to each body.
        let rot = self.joint_rotations(q);
        let mut f = [Vector3::zeros(); N];
        let mut n = [Vector3::zeros(); N];
        let mut a = -self.gravity;
        for (i, b) in self.bodies.iter().enumerate() {
            a = rot[i].apply_tr(&a);
            f[i] = a * b.inertial.mass;
            n[i] = b.moment.cross(&a);
        }
        self.backward(&rot, &mut f, &mut n)
    }

    /// The velocity-dependent and gravity terms together, C(q, qd) qd + g(q): the torques that
    /// give zero acceleration.
    pub fn bias_torques(&self, q: &JointVector<N>, qd: &JointVector<N>) -> JointVector<N> {
        self.rnea(
            &self.joint_rotations(q),
            qd,
            &JointVector::zeros(),
            &self.gravity,
        )
    }

    /// Coriolis and centrifugal torques C(q, qd) qd alone.
    pub fn coriolis_torques(&self, q: &JointVector<N>, qd: &JointVector<N>) -> JointVector<N> {
        self.rnea(
            &self.joint_rotations(q),
            qd,
            &JointVector::zeros(),
            &Vector3::zeros(),
        )
    }

    /// Joint-space mass matrix M(q), symmetric positive definite, by the composite rigid body
    /// algorithm.
    pub fn mass_matrix(&self, q: &JointVector<N>) -> SMatrix<f64, N, N> {
        self.crba(&self.joint_rotations(q))
    }

    /// `mass_matrix(q)` and `bias_torques(q, qd)` together, equal to the two calls, with the
    /// joint rotations (one `sin_cos` per joint) computed once for both: what an integrator
    /// needs every step.
    pub fn mass_matrix_and_bias_torques(
        &self,
        q: &JointVector<N>,
        qd: &JointVector<N>,
    ) -> (SMatrix<f64, N, N>, JointVector<N>) {
        let rot = self.joint_rotations(q);
        let bias = self.rnea(&rot, qd, &JointVector::zeros(), &self.gravity);
        (self.crba(&rot), bias)
    }

    /// The composite rigid body algorithm at the joint rotations `rot`.
    fn crba(&self, rot: &[JointRotation; N]) -> SMatrix<f64, N, N> {
        // Composite inertia of each body and everything beyond it, about its frame's origin.
        let mut mass = [0.0; N];
        let mut moment = [Vector3::zeros(); N];
        let mut inertia = [Matrix3::zeros(); N];
        for (i, b) in self.bodies.iter().enumerate() {
            mass[i] = b.inertial.mass;
            moment[i] = b.moment;
            inertia[i] = b.inertia_origin;
        }
        for i in (1..N).rev() {
            let (h, io) = inertia_to_parent(
                &rot[i],
                &self.bodies[i].tree_pos,
                mass[i],
                &moment[i],
                &inertia[i],
            );
            mass[i - 1] += mass[i];
            moment[i - 1] += h;
            inertia[i - 1] += io;
        }
        let mut m = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            // The spatial force I_i S_i with S_i = [e_z; 0], carried down the chain; joint j
            // feels its z moment.
            let mut n = inertia[i].column(2).into_owned();
            let mut f = Vector3::new(-moment[i].y, moment[i].x, 0.0);
            m[(i, i)] = n.z;
            for j in (0..i).rev() {
                let r = &rot[j + 1];
                let p = &self.bodies[j + 1].tree_pos;
                f = r.apply(&f);
                let v = if j == 0 {
                    // The base joint needs only the z moment, the chain ends there.
                    r.apply_z(&n) + (p.x * f.y - p.y * f.x)
                } else {
                    n = r.apply(&n) + p.cross(&f);
                    n.z
                };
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
        let (m, bias) = self.mass_matrix_and_bias_torques(q, qd);
        let rhs = tau - bias;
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
            let r = b.joint_rotation(q[i]);
            v = r.apply_tr(&(v + w.cross(&b.tree_pos)));
            w = r.apply_tr(&w);
            w.z += qd[i];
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
        let (r, p) = self.tool_frame(q);
        Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        )
    }

    /// Geometric Jacobian of the tool frame in the root frame, rows [linear; angular], without
    /// `k` (see `tool_pose`): the simulator maps a force at the tool to joint torques with its
    /// transpose every step.
    pub fn tool_jacobian(&self, q: &JointVector<N>) -> SMatrix<f64, 6, N> {
        let frames = self.world_frames(q);
        let tool = self.tool_position(&frames);
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        for (i, (r, p)) in frames.iter().enumerate() {
            // Each frame's z is its joint axis.
            let z = r.column(2).into_owned();
            let lin = z.cross(&(tool - p));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        jac
    }

    /// Rotation of each body's frame in its parent's, one `sin_cos` per joint.
    fn joint_rotations(&self, q: &JointVector<N>) -> [JointRotation; N] {
        let mut rot = [JointRotation::General(Matrix3::zeros()); N];
        for (i, b) in self.bodies.iter().enumerate() {
            rot[i] = b.joint_rotation(q[i]);
        }
        rot
    }

    /// Each body's (re-expressed) frame in the root frame: rotation and origin.
    fn world_frames(&self, q: &JointVector<N>) -> [(Matrix3<f64>, Vector3<f64>); N] {
        let mut out = [(Matrix3::identity(), Vector3::zeros()); N];
        let mut rot = Matrix3::identity();
        let mut pos = Vector3::zeros();
        for (i, b) in self.bodies.iter().enumerate() {
            pos += rot * b.tree_pos;
            rot = b.joint_rotation(q[i]).after(&rot);
            out[i] = (rot, pos);
        }
        out
    }

    /// The tool's origin in the root frame from the bodies' world frames.
    fn tool_position(&self, frames: &[(Matrix3<f64>, Vector3<f64>); N]) -> Vector3<f64> {
        frames
            .last()
            .map_or(self.tool_pos, |(r, p)| r * self.tool_pos + p)
    }

    /// The tool frame in the root frame: rotation and origin.
    fn tool_frame(&self, q: &JointVector<N>) -> (Matrix3<f64>, Vector3<f64>) {
        let frames = self.world_frames(q);
        let r = frames
            .last()
            .map_or(self.tool_rot, |(r, _)| r * self.tool_rot);
        (r, self.tool_position(&frames))
    }

    /// Recursive Newton–Euler, every quantity in the moving body's own frame. Gravity enters
    /// as an upward acceleration of the base, so the result includes g(q).
    fn rnea(
        &self,
        rot: &[JointRotation; N],
        qd: &JointVector<N>,
        qdd: &JointVector<N>,
        gravity: &Vector3<f64>,
    ) -> JointVector<N> {
        let mut f = [Vector3::zeros(); N];
        let mut n = [Vector3::zeros(); N];
        let mut w = Vector3::zeros();
        let mut wd = Vector3::zeros();
        let mut a = -gravity;
        for (i, b) in self.bodies.iter().enumerate() {
            let r = &rot[i];
            let p = &b.tree_pos;
            // The base does not move: the first joint's frame only turns -g.
            a = if i == 0 {
                r.apply_tr(&a)
            } else {
                r.apply_tr(&(a + wd.cross(p) + w.cross(&w.cross(p))))
            };
            // The joint turns about z: its rate adds to w.z, its acceleration to wd.z, and the
            // parent's rate crossed with the joint's, w_parent × (0, 0, qd), to wd.x, wd.y.
            let w_parent = r.apply_tr(&w);
            w = w_parent;
            w.z += qd[i];
            wd = r.apply_tr(&wd);
            wd.x += w_parent.y * qd[i];
            wd.y -= w_parent.x * qd[i];
            wd.z += qdd[i];
            let c = &b.inertial.com;
            let a_com = a + wd.cross(c) + w.cross(&w.cross(c));
            let inertia = &b.inertial.inertia;
            f[i] = a_com * b.inertial.mass;
            n[i] = inertia * wd + w.cross(&(inertia * w)) + c.cross(&f[i]);
        }
        self.backward(rot, &mut f, &mut n)
    }

    /// The tip-to-base pass shared by `rnea` and `gravity_torques`: adds each body's children's
    /// force and moment (about its origin) and takes the moment's z, the joint axis.
    fn backward(
        &self,
        rot: &[JointRotation; N],
        f: &mut [Vector3<f64>; N],
        n: &mut [Vector3<f64>; N],
    ) -> JointVector<N> {
        let mut tau = JointVector::<N>::zeros();
        for i in (0..N).rev() {
            if i + 1 < N {
                let r = &rot[i + 1];
                let fc = r.apply(&f[i + 1]);
                let nc = r.apply(&n[i + 1]) + self.bodies[i + 1].tree_pos.cross(&fc);
                f[i] += fc;
                n[i] += nc;
            }
            tau[i] = n[i].z;
        }
        tau
    }
}

/// A rotation whose third column is the unit vector `axis`: the identity for +z exactly,
/// else completed by the normalised cross product with the basis vector least aligned with it.
fn frame_with_z_along(axis: &Unit<Vector3<f64>>) -> Matrix3<f64> {
    let z = axis.into_inner();
    if z == Vector3::z() {
        return Matrix3::identity();
    }
    let helper = if z.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = helper.cross(&z).normalize();
    let y = z.cross(&x);
    Matrix3::from_columns(&[x, y, z])
}

/// A body's inertia about its frame's origin (mass `m`, first moment `h`, rotational inertia
/// `io`) expressed about the origin and in the axes of the parent frame, in which the body
/// frame sits at rotation `r`, origin `p`. Returns the first moment and rotational inertia (the
/// mass does not change): about 80 flops (130 for a general joint frame) against 860 for the
/// dense Xᵀ I X.
fn inertia_to_parent(
    r: &JointRotation,
    p: &Vector3<f64>,
    m: f64,
    h: &Vector3<f64>,
    io: &Matrix3<f64>,
) -> (Vector3<f64>, Matrix3<f64>) {
    let h_rot = r.apply(h);
    let h_par = h_rot + p * m;
    // Shift from the body origin to the parent's: io' = r io rᵀ - [p]×[h_par]× - [h_rot]×[p]×,
    // i.e. minus (h_par pᵀ + p h_rotᵀ) plus p·(h_par + h_rot) on the diagonal.
    let rot = r.congruence(io);
    let s = p.dot(&(h_par + h_rot));
    let entry = |a: usize, b: usize| rot[(a, b)] - (h_par[a] * p[b] + p[a] * h_rot[b]);
    let (xy, xz, yz) = (entry(0, 1), entry(0, 2), entry(1, 2));
    let out = Matrix3::new(
        entry(0, 0) + s,
        xy,
        xz,
        xy,
        entry(1, 1) + s,
        yz,
        xz,
        yz,
        entry(2, 2) + s,
    );
    (h_par, out)
}

/// A rotation that only permutes and negates axes: (T v)_k = ±v_{axis_k}. URDF joint frames
/// are mostly quarter turns about frame axes, and applying one this way costs no flops.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisPermutation {
    axis: [usize; 3],
    negate: [bool; 3],
}

impl AxisPermutation {
    /// Entries further than this from 0 or ±1 make a rotation general: the residue of
    /// cos(π/2) in f64 is 6e-17, and snapping it changes results far below the 1e-12 the
    /// reference test allows.
    const SNAP: f64 = 1e-14;

    /// `t` as an axis permutation if it is one to within `SNAP` in every entry.
    fn from_matrix(t: &Matrix3<f64>) -> Option<Self> {
        let mut axis = [0; 3];
        let mut negate = [false; 3];
        for k in 0..3 {
            let row = t.row(k);
            let l = row.iamax_full().1;
            let big = row[l];
            if (big.abs() - 1.0).abs() > Self::SNAP
                || (0..3).any(|j| j != l && row[j].abs() > Self::SNAP)
            {
                return None;
            }
            axis[k] = l;
            negate[k] = big < 0.0;
        }
        let mut used = [false; 3];
        for &l in &axis {
            used[l] = true;
        }
        used.iter().all(|&u| u).then_some(Self { axis, negate })
    }

    /// T v.
    #[inline]
    fn apply(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|k, _| signed(v[self.axis[k]], self.negate[k]))
    }

    /// Tᵀ v.
    #[inline]
    fn apply_tr(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let mut out = Vector3::zeros();
        for k in 0..3 {
            out[self.axis[k]] = signed(v[k], self.negate[k]);
        }
        out
    }

    /// T a Tᵀ.
    #[inline]
    fn congruence(&self, a: &Matrix3<f64>) -> Matrix3<f64> {
        Matrix3::from_fn(|k, l| {
            signed(
                a[(self.axis[k], self.axis[l])],
                self.negate[k] != self.negate[l],
            )
        })
    }

    /// a T: column `axis[k]` of the result is ±column k of `a`.
    #[inline]
    fn after(&self, a: &Matrix3<f64>) -> Matrix3<f64> {
        let mut out = Matrix3::zeros();
        for k in 0..3 {
            let col = a.column(k).into_owned();
            let col = if self.negate[k] { -col } else { col };
            out.set_column(self.axis[k], &col);
        }
        out
    }
}

#[inline]
fn signed(x: f64, negate: bool) -> f64 {
    if negate { -x } else { x }
}

/// A body's joint frame at q = 0 in its parent's.
#[derive(Debug, Clone)]
enum TreeRotation {
    Axes(AxisPermutation),
    General(Matrix3<f64>),
}

impl TreeRotation {
    fn new(t: Matrix3<f64>) -> Self {
        AxisPermutation::from_matrix(&t).map_or(Self::General(t), Self::Axes)
    }
}

/// A body's frame in its parent's at some joint angle, T Rz(q), in the form that is cheapest
/// to apply: for an axis-permuting T, Rz by its cosine and sine (6 flops a vector) and then
/// the permutation; else the product as one matrix (15 flops a vector).
#[derive(Debug, Clone, Copy)]
enum JointRotation {
    Axes(AxisPermutation, f64, f64),
    General(Matrix3<f64>),
}

impl JointRotation {
    /// r v.
    #[inline]
    fn apply(&self, v: &Vector3<f64>) -> Vector3<f64> {
        match self {
            Self::Axes(t, c, s) => {
                t.apply(&Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z))
            }
            Self::General(r) => r * v,
        }
    }

    /// (r v).z, the one component the base joint needs.
    #[inline]
    fn apply_z(&self, v: &Vector3<f64>) -> f64 {
        match self {
            Self::Axes(t, c, s) => {
                let turned = match t.axis[2] {
                    0 => c * v.x - s * v.y,
                    1 => s * v.x + c * v.y,
                    _ => v.z,
                };
                signed(turned, t.negate[2])
            }
            Self::General(r) => r.row(2).transpose().dot(v),
        }
    }

    /// rᵀ v.
    #[inline]
    fn apply_tr(&self, v: &Vector3<f64>) -> Vector3<f64> {
        match self {
            Self::Axes(t, c, s) => {
                let u = t.apply_tr(v);
                Vector3::new(c * u.x + s * u.y, c * u.y - s * u.x, u.z)
            }
            Self::General(r) => r.tr_mul(v),
        }
    }

    /// r a rᵀ for a symmetric `a`, symmetric to the last bit.
    #[inline]
    fn congruence(&self, a: &Matrix3<f64>) -> Matrix3<f64> {
        match self {
            Self::Axes(t, c, s) => {
                // Rz a Rzᵀ through the double angle: the z row and column turn like vectors,
                // the xy block like a 2x2 tensor.
                let (c2, s2) = (c * c - s * s, 2.0 * c * s);
                let mean = 0.5 * (a[(0, 0)] + a[(1, 1)]);
                let half = 0.5 * (a[(0, 0)] - a[(1, 1)]);
                let d = a[(0, 1)];
                let t_diag = half * c2 - d * s2;
                let xy = half * s2 + d * c2;
                let xz = c * a[(0, 2)] - s * a[(1, 2)];
                let yz = s * a[(0, 2)] + c * a[(1, 2)];
                let zz = a[(2, 2)];
                let turned = Matrix3::new(mean + t_diag, xy, xz, xy, mean - t_diag, yz, xz, yz, zz);
                t.congruence(&turned)
            }
            Self::General(r) => {
                let ra = r * a;
                let e = |k: usize, l: usize| {
                    ra[(k, 0)] * r[(l, 0)] + ra[(k, 1)] * r[(l, 1)] + ra[(k, 2)] * r[(l, 2)]
                };
                let (xy, xz, yz) = (e(0, 1), e(0, 2), e(1, 2));
                Matrix3::new(e(0, 0), xy, xz, xy, e(1, 1), yz, xz, yz, e(2, 2))
            }
        }
    }

    /// a r: a frame's rotation composed with this one (the child's frame in the root frame
    /// from the parent's).
    #[inline]
    fn after(&self, a: &Matrix3<f64>) -> Matrix3<f64> {
        match self {
            Self::Axes(t, c, s) => {
                let at = t.after(a);
                let (x, y) = (at.column(0), at.column(1));
                Matrix3::from_columns(&[
                    x * *c + y * *s,
                    y * *c - x * *s,
                    at.column(2).into_owned(),
                ])
            }
            Self::General(r) => a * r,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Manfred's joint frames are quarter turns: every one takes the permutation path, which
    /// the reference test (tests/dynamics_reference.rs) then checks on Manfred.
    #[test]
    fn manfred_joint_frames_are_axis_permutations() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
        let desc = ChainDescription::from_file(urdf.as_ref(), "tool0").unwrap();
        let d = Dynamics::<6>::new(&desc).unwrap();
        for b in &d.bodies {
            assert_eq!(b.axis_frame, Matrix3::identity());
            assert!(
                matches!(b.tree_rot, TreeRotation::Axes(_)),
                "{:?}",
                b.tree_rot
            );
        }
    }

    #[test]
    fn axis_permutations_are_recognised_only_within_rounding() {
        let quarter = Rotation3::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        let t = AxisPermutation::from_matrix(quarter.matrix()).unwrap();
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(t.apply(&v), Vector3::new(1.0, -3.0, 2.0));
        assert_eq!(t.apply_tr(&t.apply(&v)), v);
        let tilted = Rotation3::from_euler_angles(std::f64::consts::FRAC_PI_2 + 1e-9, 0.0, 0.0);
        assert_eq!(AxisPermutation::from_matrix(tilted.matrix()), None);
        assert_eq!(AxisPermutation::from_matrix(&Matrix3::zeros()), None);
    }
}
