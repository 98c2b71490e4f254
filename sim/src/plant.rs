//! The plant: the arm's rigid-body dynamics with the motors' reflected inertia, friction,
//! hard end stops and holding brakes, integrated one physics period at a time.
//!
//! Integrator (one substep of length h, torques held over it as a digital drive holds its
//! output):
//!
//! ```text
//! (M(q) + A) (qd' - qd) + h f(qd') = h (tau_motor + tau_ext - C(q, qd) qd - g(q))
//! q' = q + h qd'
//! ```
//!
//! i.e. semi-implicit (symplectic) Euler for the rigid body, with the friction `f` (viscous +
//! smooth Coulomb, whose slope at rest is `coulomb / smoothing`, thousands of N m s/rad)
//! taken implicitly by Newton's method on the velocity, so the stiff friction cannot make
//! the step unstable or chatter. The drive loops are explicit (sampled once per substep);
//! `tests/integrator.rs` checks the spectral radius of the linearised step at the stiffest
//! gains stays below one. Locked joints (brakes) keep qd = 0: their rows of the system are
//! replaced by `qd' = 0`, which is exact for a locked joint.

use arm_model::{Dynamics, Joints};
use nalgebra::{Cholesky, SMatrix};

use crate::config::SimConfig;
use crate::error::SimError;

/// Newton iterations on the implicit friction, and when to stop early.
const NEWTON_MAX: usize = 6;
const NEWTON_TOL: f64 = 1e-10;

type Matrix6 = SMatrix<f64, 6, 6>;

/// Friction of one joint, opposing its speed: `viscous qd + coulomb tanh(qd / smoothing)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// N m s/rad
    pub viscous: f64,
    /// N m
    pub coulomb: f64,
    /// rad/s
    pub smoothing: f64,
}

impl Friction {
    /// Torque and its derivative with respect to qd.
    fn eval(&self, qd: f64) -> (f64, f64) {
        let x = qd / self.smoothing;
        let t = x.tanh();
        let f = self.viscous * qd + self.coulomb * t;
        let df = self.viscous + self.coulomb * (1.0 - t * t) / self.smoothing;
        (f, df)
    }
}

/// The arm's mechanical state and parameters.
#[derive(Debug, Clone)]
pub struct Plant {
    dynamics: Dynamics<6>,
    q: Joints,
    qd: Joints,
    armature: Joints,
    friction: [Friction; 6],
    lower: Joints,
    upper: Joints,
}

impl Plant {
    /// The plant at rest at `config.start`, moving the rigid bodies of `dynamics`.
    pub fn new(dynamics: Dynamics<6>, config: &SimConfig) -> Plant {
        let j = &config.joints;
        let s = config.friction_scale;
        Plant {
            dynamics,
            q: config.start,
            qd: Joints::zeros(),
            armature: Joints::from_fn(|i, _| j[i].armature),
            friction: std::array::from_fn(|i| Friction {
                viscous: j[i].viscous_friction * s,
                coulomb: j[i].coulomb_friction * s,
                smoothing: config.friction_smoothing,
            }),
            lower: Joints::from_fn(|i, _| j[i].stop_lower),
            upper: Joints::from_fn(|i, _| j[i].stop_upper),
        }
    }

    /// Joint positions, rad.
    pub fn q(&self) -> &Joints {
        &self.q
    }
    /// Joint velocities, rad/s.
    pub fn qd(&self) -> &Joints {
        &self.qd
    }
    /// The rigid bodies being moved (with any payload).
    pub fn dynamics(&self) -> &Dynamics<6> {
        &self.dynamics
    }
    /// To change the payload the plant carries.
    pub fn dynamics_mut(&mut self) -> &mut Dynamics<6> {
        &mut self.dynamics
    }
    /// Reflected rotor inertia per joint, kg m².
    pub fn armature(&self) -> &Joints {
        &self.armature
    }

    /// Puts the arm at `q`, at rest (clamped into the end stops).
    pub fn set_state(&mut self, q: Joints, qd: Joints) {
        self.q = q.zip_zip_map(&self.lower, &self.upper, |x, l, u| x.clamp(l, u));
        self.qd = qd;
    }

    /// Friction torque at the current speed, N m.
    pub fn friction_torques(&self) -> Joints {
        Joints::from_fn(|i, _| self.friction[i].eval(self.qd[i]).0)
    }

    /// Kinetic energy including the rotors, J.
    pub fn kinetic_energy(&self) -> f64 {
        kinetic_energy(&self.dynamics, &self.armature, &self.q, &self.qd)
    }

    /// Potential energy in gravity, J.
    pub fn potential_energy(&self) -> f64 {
        self.dynamics.potential_energy(&self.q)
    }

    /// Advances by `h` seconds under joint torques `tau` (motor + external), with the joints
    /// in `locked` held by their brakes. Returns an error (and keeps the old state) when the
    /// dynamics have no answer.
    pub fn step(
        &mut self,
        h: f64,
        tau: &Joints,
        locked: &[bool; 6],
    ) -> Result<(), arm_model::DynamicsError> {
        // Every brake on (a drive that is not enabled): the implicit step's system is the
        // identity on the velocities with a zero right-hand side, so it ends at rest whatever
        // M(q), the bias and the torques are; nothing to compute.
        let x = if locked.iter().all(|&l| l) {
            Joints::zeros()
        } else {
            self.implicit_velocity(h, tau, locked)?
        };
        self.advance(x, h);
        Ok(())
    }

    /// The velocities at the end of a step of `h` s (implicit Euler, Newton on friction).
    fn implicit_velocity(
        &self,
        h: f64,
        tau: &Joints,
        locked: &[bool; 6],
    ) -> Result<Joints, arm_model::DynamicsError> {
        let mut qd = self.qd;
        for (i, &l) in locked.iter().enumerate() {
            if l {
                qd[i] = 0.0;
            }
        }
        // One pass over the joint rotations for both (bit-identical to the two calls).
        let (mut m, bias) = self.dynamics.mass_matrix_and_bias_torques(&self.q, &qd);
        for i in 0..6 {
            m[(i, i)] += self.armature[i];
        }
        let rhs = (tau - bias) * h;
        // Newton on r(x) = M (x - qd) + h f(x) - h rhs, from x = qd.
        let mut x = qd;
        for _ in 0..NEWTON_MAX {
            let mut jac: Matrix6 = m;
            let mut r = m * (x - qd) - rhs;
            for i in 0..6 {
                let (f, df) = self.friction[i].eval(x[i]);
                r[i] += h * f;
                jac[(i, i)] += h * df;
            }
            for (i, &l) in locked.iter().enumerate() {
                if l {
                    for k in 0..6 {
                        jac[(i, k)] = 0.0;
                        jac[(k, i)] = 0.0;
                    }
                    jac[(i, i)] = 1.0;
                    r[i] = x[i];
                }
            }
            let chol = Cholesky::new(jac).ok_or(arm_model::DynamicsError::NotPositiveDefinite)?;
            let dx = chol.solve(&r);
            x -= dx;
            if dx.amax() < NEWTON_TOL {
                break;
            }
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(arm_model::DynamicsError::NotPositiveDefinite);
        }
        Ok(x)
    }

    /// Moves on by `h` s ending at velocities `x`, against the hard stops.
    fn advance(&mut self, mut x: Joints, h: f64) {
        let mut q = self.q + x * h;
        // Hard stops: an inelastic impact, the joint rests against the stop.
        for i in 0..6 {
            if q[i] < self.lower[i] {
                q[i] = self.lower[i];
                x[i] = x[i].max(0.0);
            } else if q[i] > self.upper[i] {
                q[i] = self.upper[i];
                x[i] = x[i].min(0.0);
            }
        }
        self.q = q;
        self.qd = x;
    }
}

/// Kinetic energy of the bodies of `dynamics` and of rotors with inertia `armature` (kg m^2 at
/// the joint) at `q`, `qd`, J.
pub(crate) fn kinetic_energy(
    dynamics: &Dynamics<6>,
    armature: &Joints,
    q: &Joints,
    qd: &Joints,
) -> f64 {
    dynamics.kinetic_energy(q, qd) + 0.5 * qd.component_mul(armature).dot(qd)
}

/// Checks a plant step's error into the simulator's error with the time.
pub(crate) fn dynamics_error(t_s: f64, source: arm_model::DynamicsError) -> SimError {
    SimError::Dynamics { t_s, source }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/arm/manfred.toml");

    /// With every brake on, the step without the Newton solve ends exactly (bit for bit)
    /// where the solve does: from rest, moving, under torque, past an end stop.
    #[test]
    fn a_fully_braked_step_ends_where_the_implicit_step_does() {
        let (config, model) = SimConfig::load(CONFIG).unwrap();
        let plant = Plant::new(model.dynamics().clone(), &config);
        let locked = [true; 6];
        let h = 2e-3;
        let moving = Joints::from_fn(|i, _| 0.3 * i as f64 - 0.7);
        let cases = [
            (config.start, Joints::zeros(), Joints::zeros()),
            (config.start, moving, Joints::from_fn(|i, _| 5.0 - i as f64)),
            (
                -config.start,
                -moving,
                Joints::from_fn(|i, _| -20.0 * i as f64),
            ),
        ];
        for (k, (q, qd, tau)) in cases.into_iter().enumerate() {
            let mut fast = plant.clone();
            fast.set_state(q, qd);
            let mut full = fast.clone();
            fast.step(h, &tau, &locked).unwrap();
            let x = full.implicit_velocity(h, &tau, &locked).unwrap();
            full.advance(x, h);
            let bits = |v: &Joints| v.map(f64::to_bits);
            assert_eq!(bits(fast.q()), bits(full.q()), "case {k}");
            assert_eq!(bits(fast.qd()), bits(full.qd()), "case {k}");
        }
        // Past a stop (set directly: set_state clamps).
        let mut fast = plant.clone();
        fast.q[1] = fast.upper[1] + 0.1;
        let mut full = fast.clone();
        fast.step(h, &Joints::zeros(), &locked).unwrap();
        let x = full
            .implicit_velocity(h, &Joints::zeros(), &locked)
            .unwrap();
        full.advance(x, h);
        assert_eq!(fast.q(), full.q());
        assert_eq!(fast.q[1], fast.upper[1]);
    }
}
