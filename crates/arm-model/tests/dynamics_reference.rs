//! `Dynamics` against `reference`: the dense 6x6 implementation the crate shipped before the
//! structured (rotation + translation, mass + first moment + rotational inertia) rewrite, kept
//! here verbatim in algorithm so every public result can be held to it at rounding level, on
//! Manfred and on random chains with tilted joint frames, arbitrary axes and payloads.

#![allow(
    clippy::unwrap_used,
    clippy::panic,
    reason = "a test: a panic is a failed comparison with its message"
)]

use std::f64::consts::PI;

use arm_model::{ChainDescription, Dynamics, Inertial, JointVector, Payload};
use nalgebra::{Matrix3, Vector3};

/// The previous implementation of `arm_model::Dynamics`, dense spatial algebra, test-only.
mod reference {
    use arm_model::{ChainDescription, Inertial, JointVector, Payload};
    use nalgebra::{Isometry3, Matrix3, Matrix6, SMatrix, Translation3, UnitQuaternion};
    use nalgebra::{Rotation3, Vector3, Vector6};

    #[derive(Debug, Clone)]
    struct Body {
        tree_rot: Matrix3<f64>,
        tree_pos: Vector3<f64>,
        axis: Vector3<f64>,
        inertial: Inertial,
        spatial: Matrix6<f64>,
    }

    /// The reference model; same meaning as `arm_model::Dynamics`.
    #[derive(Debug, Clone)]
    pub struct Reference<const N: usize> {
        bodies: Vec<Body>,
        last_bare: Inertial,
        tool: Isometry3<f64>,
        pub gravity: Vector3<f64>,
    }

    impl<const N: usize> Reference<N> {
        pub fn new(desc: &ChainDescription) -> Self {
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
            assert_eq!(bodies.len(), N);
            let last_bare = bodies.last().unwrap().inertial;
            Self {
                bodies,
                last_bare,
                tool: desc.tool,
                gravity: Vector3::new(0.0, 0.0, -arm_model::dynamics::GRAVITY),
            }
        }

        pub fn set_payload(&mut self, payload: Option<Payload>) {
            let last = self.bodies.last_mut().unwrap();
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
        }

        pub fn gravity_torques(&self, q: &JointVector<N>) -> JointVector<N> {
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

        pub fn kinetic_energy(&self, q: &JointVector<N>, qd: &JointVector<N>) -> f64 {
            let mut w = Vector3::zeros();
            let mut v = Vector3::zeros();
            let mut energy = 0.0;
            for (i, b) in self.bodies.iter().enumerate() {
                let r = b.tree_rot * axis_rotation(&b.axis, q[i]);
                v = r.tr_mul(&(v + w.cross(&b.tree_pos)));
                w = r.tr_mul(&w) + b.axis * qd[i];
                let vc = v + w.cross(&b.inertial.com);
                energy += 0.5 * b.inertial.mass * vc.norm_squared()
                    + 0.5 * w.dot(&(b.inertial.inertia * w));
            }
            energy
        }

        pub fn potential_energy(&self, q: &JointVector<N>) -> f64 {
            let frames = self.world_frames(q);
            self.bodies
                .iter()
                .zip(frames.iter())
                .map(|(b, (r, p))| -b.inertial.mass * self.gravity.dot(&(r * b.inertial.com + p)))
                .sum()
        }

        pub fn tool_pose(&self, q: &JointVector<N>) -> Isometry3<f64> {
            let frames = self.world_frames(q);
            let (r, p) = frames.last().copied().unwrap();
            let last = Isometry3::from_parts(
                Translation3::from(p),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
            );
            last * self.tool
        }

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

        pub fn rnea(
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

    fn axis_rotation(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
        let (s, c) = angle.sin_cos();
        Matrix3::identity() * c + axis.cross_matrix() * s + axis * axis.transpose() * (1.0 - c)
    }

    fn motion_transform(r: &Matrix3<f64>, p: &Vector3<f64>) -> Matrix6<f64> {
        let e = r.transpose();
        let mut x = Matrix6::zeros();
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&e);
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&e);
        x.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(-e * p.cross_matrix()));
        x
    }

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

    fn motion_axis(axis: &Vector3<f64>) -> Vector6<f64> {
        Vector6::new(axis.x, axis.y, axis.z, 0.0, 0.0, 0.0)
    }
}

use reference::Reference;

/// Relative agreement asked of every result: a few hundred roundings of the largest term.
const TOL: f64 = 1e-12;

/// SplitMix64, so every run tests the same cases.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }

    fn joints<const N: usize>(&mut self, lo: f64, hi: f64) -> JointVector<N> {
        JointVector::<N>::from_fn(|_, _| self.uniform(lo, hi))
    }

    fn vector(&mut self, lo: f64, hi: f64) -> Vector3<f64> {
        Vector3::new(
            self.uniform(lo, hi),
            self.uniform(lo, hi),
            self.uniform(lo, hi),
        )
    }
}

/// Asserts `got` equals `want` to `tol` relative to `want`'s largest entry (with a floor of
/// 1e-9 of the quantity's unit, so values that are zero in exact arithmetic compare too).
fn assert_close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(1e-9_f64, |m, x| m.max(x.abs()));
    let err = got
        .iter()
        .zip(want)
        .fold(0.0_f64, |m, (g, w)| m.max((g - w).abs()));
    assert!(
        err <= tol * scale,
        "{what}: max error {err:e} over scale {scale:e} (relative {:e})\n got {got:?}\nwant {want:?}",
        err / scale
    );
}

/// Every public result of `d` against `r` at `cases` random states.
fn compare<const N: usize>(d: &Dynamics<N>, r: &Reference<N>, rng: &mut Rng, cases: usize) {
    for _ in 0..cases {
        let q: JointVector<N> = rng.joints(-PI, PI);
        let qd: JointVector<N> = rng.joints(-3.0, 3.0);
        let qdd: JointVector<N> = rng.joints(-10.0, 10.0);
        let m = r.mass_matrix(&q);
        assert_close(
            "mass_matrix",
            d.mass_matrix(&q).as_slice(),
            m.as_slice(),
            TOL,
        );
        let zero = JointVector::<N>::zeros();
        let g = r.gravity;
        // The combined call is the two separate ones, to the bit.
        let (m_both, bias_both) = d.mass_matrix_and_bias_torques(&q, &qd);
        assert_eq!(m_both, d.mass_matrix(&q));
        assert_eq!(bias_both, d.bias_torques(&q, &qd));
        let cases = [
            (
                "inverse_dynamics",
                d.inverse_dynamics(&q, &qd, &qdd),
                r.rnea(&q, &qd, &qdd, &g),
            ),
            (
                "bias_torques",
                d.bias_torques(&q, &qd),
                r.rnea(&q, &qd, &zero, &g),
            ),
            (
                "coriolis_torques",
                d.coriolis_torques(&q, &qd),
                r.rnea(&q, &qd, &zero, &Vector3::zeros()),
            ),
            (
                "gravity_torques",
                d.gravity_torques(&q),
                r.gravity_torques(&q),
            ),
        ];
        for (what, got, want) in cases {
            assert_close(what, got.as_slice(), want.as_slice(), TOL);
        }
        assert_close(
            "kinetic_energy",
            &[d.kinetic_energy(&q, &qd)],
            &[r.kinetic_energy(&q, &qd)],
            TOL,
        );
        // Potential energy is zero at an arbitrary height: compare it with its natural scale,
        // the weight times the reach.
        let pe_scale = d.moving_mass() * r.gravity.norm();
        let (pe, pe_ref) = (d.potential_energy(&q), r.potential_energy(&q));
        assert!(
            (pe - pe_ref).abs() <= TOL * pe_scale.max(pe_ref.abs()),
            "potential_energy {pe} vs {pe_ref}"
        );
        assert_close(
            "tool_pose",
            d.tool_pose(&q).to_homogeneous().as_slice(),
            r.tool_pose(&q).to_homogeneous().as_slice(),
            TOL,
        );
        assert_close(
            "tool_jacobian",
            d.tool_jacobian(&q).as_slice(),
            r.tool_jacobian(&q).as_slice(),
            TOL,
        );
        // Forward dynamics amplifies rounding by M's condition number.
        let tau: JointVector<N> = rng.joints(-20.0, 20.0);
        let want = m
            .cholesky()
            .unwrap()
            .solve(&(tau - r.rnea(&q, &qd, &zero, &g)));
        let got = d.forward_dynamics(&q, &qd, &tau).unwrap();
        assert_close("forward_dynamics", got.as_slice(), want.as_slice(), 1e-9);
    }
}

fn manfred() -> ChainDescription {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
    ChainDescription::from_file(path.as_ref(), "tool0").unwrap()
}

#[test]
fn manfred_matches_the_reference() {
    let desc = manfred();
    let d = Dynamics::<6>::new(&desc).unwrap();
    let r = Reference::<6>::new(&desc);
    compare(&d, &r, &mut Rng(1), 400);
}

#[test]
fn manfred_with_payload_and_tilted_gravity_matches_the_reference() {
    let desc = manfred();
    let mut d = Dynamics::<6>::new(&desc).unwrap();
    let mut r = Reference::<6>::new(&desc);
    let mut rng = Rng(2);
    for _ in 0..4 {
        let inertia = {
            let a = rng.vector(0.001, 0.01);
            let rot = nalgebra::Rotation3::from_scaled_axis(rng.vector(-2.0, 2.0));
            let diag = Matrix3::from_diagonal(&Vector3::new(a.y + a.z, a.x + a.z, a.x + a.y));
            rot * diag * rot.transpose()
        };
        // Symmetric to the last bit, as `set_payload` asks.
        let inertia = (inertia + inertia.transpose()) * 0.5;
        let payload = Payload {
            mass: rng.uniform(0.1, 5.0),
            com: rng.vector(-0.1, 0.1),
            inertia,
        };
        d.set_payload(Some(payload)).unwrap();
        r.set_payload(Some(payload));
        let gravity = rng.vector(-10.0, 10.0);
        d.set_gravity(gravity).unwrap();
        r.gravity = gravity;
        compare(&d, &r, &mut rng, 50);
    }
    d.set_payload(None).unwrap();
    r.set_payload(None);
    compare(&d, &r, &mut rng, 20);
}

/// A URDF chain of `n` revolute joints with random joint frames, axes (some exactly along a
/// frame axis, one reversed), inertials with tilted principal axes, a fixed link merged into
/// one body and a tool offset. With `quarter_turns` the joint frames are turned by multiples
/// of π/2 and every axis is along a frame axis, like most real arms' URDFs (and Manfred's).
fn random_chain(rng: &mut Rng, n: usize, quarter_turns: bool) -> String {
    let mut xml = String::from("<robot name=\"random\">\n<link name=\"l0\"/>\n");
    for i in 1..=n {
        let xyz = rng.vector(-0.4, 0.4);
        let rpy = if quarter_turns {
            rng.vector(-2.0, 3.0).map(|x| x.floor() * PI / 2.0)
        } else {
            rng.vector(-PI, PI)
        };
        let axis = match i % 4 {
            0 => Vector3::new(0.0, 0.0, -1.0),
            1 => Vector3::new(1.0, 0.0, 0.0),
            2 => Vector3::new(0.0, 0.0, 1.0),
            _ if quarter_turns => Vector3::new(0.0, -1.0, 0.0),
            _ => rng.vector(-1.0, 1.0).normalize(),
        };
        let a = rng.vector(0.005, 0.05);
        let (ixx, iyy, izz) = (a.y + a.z, a.x + a.z, a.x + a.y);
        let c = rng.vector(-0.2, 0.2);
        let crpy = rng.vector(-PI, PI);
        let mass = rng.uniform(0.5, 8.0);
        xml += &format!(
            "<joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{p}\"/><child link=\"l{i}\"/>\
             <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/><axis xyz=\"{} {} {}\"/>\
             <limit lower=\"-3.2\" upper=\"3.2\" effort=\"100\" velocity=\"3\"/></joint>\n\
             <link name=\"l{i}\"><inertial><origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\
             <mass value=\"{mass}\"/><inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy}\" \
             iyz=\"0\" izz=\"{izz}\"/></inertial></link>\n",
            xyz.x,
            xyz.y,
            xyz.z,
            rpy.x,
            rpy.y,
            rpy.z,
            axis.x,
            axis.y,
            axis.z,
            c.x,
            c.y,
            c.z,
            crpy.x,
            crpy.y,
            crpy.z,
            p = i - 1,
        );
    }
    xml += &format!(
        "<joint name=\"fixed\" type=\"fixed\"><parent link=\"l{n}\"/><child link=\"extra\"/>\
         <origin xyz=\"0.1 0.05 -0.02\" rpy=\"0.3 -0.2 1.0\"/></joint>\n\
         <link name=\"extra\"><inertial><origin xyz=\"0.02 0 0.01\"/><mass value=\"0.7\"/>\
         <inertia ixx=\"0.002\" ixy=\"0\" ixz=\"0\" iyy=\"0.003\" iyz=\"0\" izz=\"0.004\"/>\
         </inertial></link>\n\
         <joint name=\"tool_joint\" type=\"fixed\"><parent link=\"extra\"/><child link=\"tool\"/>\
         <origin xyz=\"0.0 0.02 0.15\" rpy=\"-0.4 0.9 0.1\"/></joint>\n<link name=\"tool\"/>\n\
         </robot>\n"
    );
    xml
}

#[test]
fn random_chains_match_the_reference() {
    let mut rng = Rng(3);
    for k in 0..8 {
        let text = random_chain(&mut rng, 7, k % 2 == 1);
        let desc = ChainDescription::from_str(&text, &format!("random{k}"), "tool").unwrap();
        let mut d = Dynamics::<7>::new(&desc).unwrap();
        let mut r = Reference::<7>::new(&desc);
        compare(&d, &r, &mut rng, 40);
        let payload = Payload {
            mass: 1.5,
            com: Vector3::new(0.01, -0.02, 0.05),
            inertia: Matrix3::from_diagonal(&Vector3::new(0.004, 0.005, 0.006)),
        };
        d.set_payload(Some(payload)).unwrap();
        r.set_payload(Some(payload));
        let gravity = Vector3::new(1.0, -2.0, -9.0);
        d.set_gravity(gravity).unwrap();
        r.gravity = gravity;
        compare(&d, &r, &mut rng, 40);
    }
}

/// The reference really is a different computation: a wrong model fails the comparison.
#[test]
fn the_comparison_catches_a_changed_model() {
    let desc = manfred();
    let mut changed = desc.clone();
    changed.joints[3].body = Inertial {
        mass: changed.joints[3].body.mass * (1.0 + 1e-9),
        ..changed.joints[3].body
    };
    let d = Dynamics::<6>::new(&changed).unwrap();
    let r = Reference::<6>::new(&desc);
    let result = std::panic::catch_unwind(|| compare(&d, &r, &mut Rng(4), 5));
    assert!(result.is_err());
}
