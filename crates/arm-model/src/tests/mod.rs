//! The crate's tests, in one test binary: closed forms, the shipped Manfred files, a
//! cross-check against `featherstone`, IK, task spaces and config errors.

mod config;
mod coordinates;
mod description;
mod dynamics;
mod featherstone;
mod ik;
mod kinematics;
mod two_link;

use std::path::PathBuf;

use crate::{ArmModel, JointVector, Joints};

pub(crate) fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/arm")
}

pub(crate) fn manfred() -> ArmModel {
    ArmModel::from_urdf_file(config_dir().join("manfred.urdf"), "tool0").unwrap()
}

/// Deterministic pseudo-random numbers (SplitMix64), so every run tests the same cases.
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }

    pub(crate) fn joints<const N: usize>(&mut self, lo: f64, hi: f64) -> JointVector<N> {
        JointVector::<N>::from_fn(|_, _| self.uniform(lo, hi))
    }
}

/// A random configuration inside Manfred's URDF limits, kept away from them by `margin` rad
/// and (for the elbow) away from the fully stretched singularity.
pub(crate) fn random_q(rng: &mut Rng) -> Joints {
    Joints::from_fn(|i, _| match i {
        2 => {
            let mag = rng.uniform(0.3, 2.8);
            if rng.next_u64() & 1 == 0 { mag } else { -mag }
        }
        _ => rng.uniform(-3.0, 3.0),
    })
}

/// The shipped config's home: upper arm up, forearm forward, tool down.
pub(crate) fn home() -> Joints {
    use std::f64::consts::FRAC_PI_2;
    Joints::from_row_slice(&[0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0])
}
