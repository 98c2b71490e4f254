//! The tool's orientation along a planned path, from the demonstrations (`replay.orientation
//! = "demonstrated"`; the default `"hold"` keeps the orientation the arm starts with).
//!
//! FM Learning plans positions only; the orientation is a function of progress along the
//! path. Progress is normalised arc length: 0 at the path's start, 1 at its end, and the same
//! for each demonstration over its own polyline. At progress `s` each demonstration gives the
//! orientation between its two samples nearest in progress, interpolated on the sphere
//! (slerp), and the model is the mean of these over the demonstrations ([`mean`]: the
//! eigenvector of the largest eigenvalue of `Σ q qᵀ`, the rotation that minimises the summed
//! squared chordal distances). At `s = 1` that is the mean of the demonstrations' final
//! orientations, where every replay ends.
//!
//! A replay rarely starts at the demonstrated start orientation: [`blend_from`] carries the
//! difference between the arm's orientation and the model's at progress 0, shrinking it
//! along the path (`Δ^(1-s)`), so the tool turns from where it is, follows the
//! demonstrations as it goes and ends at their final orientation. [`crate::timing`] turns
//! each point and its orientation into a configuration by pose IK within the joint limits.
//!
//! Only a tool-position task (`space.columns` of `x`, `y`, `z`) has a tool orientation to
//! follow: a joint-space task plans every joint it moves, so the task parser refuses
//! `"demonstrated"` there, naming the key.

use nalgebra::{Matrix4, SymmetricEigen, UnitQuaternion};

use crate::demo::Demonstration;
use crate::error::{InputError, Problem};
use crate::path::{Path, distance};
use crate::task::{Task, ToolOrientation};

/// One demonstration's orientations over its progress.
#[derive(Debug, Clone, PartialEq)]
struct Track {
    /// Normalised arc length of each sample, 0 to 1, non-decreasing.
    progress: Vec<f64>,
    /// The orientation of each sample, sign-continuous.
    rotations: Vec<UnitQuaternion<f64>>,
}

impl Track {
    fn new(demo: &Demonstration, rotations: &[UnitQuaternion<f64>]) -> Track {
        let n = demo.len();
        let mut progress = Vec::with_capacity(n);
        let mut acc = 0.0;
        let mut previous: Option<&[f64]> = None;
        for p in demo.points() {
            if let Some(q) = previous {
                acc += distance(p, q);
            }
            progress.push(acc);
            previous = Some(p);
        }
        if acc > 0.0 {
            progress.iter_mut().for_each(|s| *s /= acc);
        } else {
            // A demonstration that never moved: progress by sample.
            let last = n.saturating_sub(1).max(1) as f64;
            progress = (0..n).map(|i| i as f64 / last).collect();
        }
        Track {
            progress,
            rotations: rotations.to_vec(),
        }
    }

    /// The orientation at progress `s`: the slerp between the two samples around it.
    fn at(&self, s: f64) -> UnitQuaternion<f64> {
        let k = self.progress.partition_point(|&p| p <= s);
        let (Some(a), Some(b)) = (
            k.checked_sub(1).and_then(|i| self.rotations.get(i)),
            self.rotations.get(k),
        ) else {
            // Before the first sample or at/after the last.
            let i = if k == 0 { 0 } else { self.rotations.len() - 1 };
            return self.rotations[i];
        };
        let span = self.progress[k] - self.progress[k - 1];
        let f = if span > 0.0 {
            ((s - self.progress[k - 1]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        // Consecutive samples share a hemisphere, so they are never antipodal.
        a.try_slerp(b, f, 1e-12).unwrap_or(*a)
    }
}

/// The demonstrated orientation as a function of progress along a path.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationModel {
    tracks: Vec<Track>,
    /// Each track's weight in the mean (`learning.forget`'s weights, newest 1).
    weights: Vec<f64>,
}

impl OrientationModel {
    /// The model of `demos`, each of which must have its orientation columns (else the error
    /// of [`Demonstration::require_orientations`], naming the file and the missing column);
    /// `None` for no demonstrations.
    pub fn from_demonstrations(demos: &[Demonstration]) -> Result<Option<Self>, InputError> {
        OrientationModel::weighted(demos, &vec![1.0; demos.len()])
    }

    /// The model of `demos` with one weight each in the mean (a task's
    /// [`crate::LearningParams::weights`]: older demonstrations count less where the task
    /// forgets); a forgotten demonstration (weight below [`crate::task::FORGOTTEN`]) does not
    /// count at all, but must still have its columns.
    pub fn weighted(demos: &[Demonstration], weights: &[f64]) -> Result<Option<Self>, InputError> {
        let mut tracks = Vec::with_capacity(demos.len());
        let mut kept = Vec::with_capacity(demos.len());
        for (d, &w) in demos.iter().zip(weights) {
            let rotations = d.require_orientations()?;
            if w >= crate::task::FORGOTTEN {
                tracks.push(Track::new(d, rotations));
                kept.push(w);
            }
        }
        Ok((!tracks.is_empty()).then_some(OrientationModel {
            tracks,
            weights: kept,
        }))
    }

    /// What a replay of `task` does with the tool's orientation: `None` to hold it
    /// (`replay.orientation = "hold"`), else the model of the task's demonstrations. A task
    /// that follows the demonstrated orientation without any demonstration is an error at
    /// its `replay.orientation` key.
    pub fn for_task(task: &Task) -> Result<Option<Self>, InputError> {
        match task.replay.orientation {
            ToolOrientation::Hold => Ok(None),
            ToolOrientation::Demonstrated => {
                OrientationModel::weighted(&task.demonstrations, &task.demonstration_weights())?
                    .map(Some)
                    .ok_or_else(|| task.orientation_error(Problem::NoOrientationToFollow))
            }
        }
    }

    /// The demonstrated orientation at progress `s` (clamped to [0, 1]): the weighted mean
    /// over the demonstrations of each one's slerp at `s`.
    pub fn at(&self, s: f64) -> UnitQuaternion<f64> {
        let s = s.clamp(0.0, 1.0);
        let here: Vec<UnitQuaternion<f64>> = self.tracks.iter().map(|t| t.at(s)).collect();
        weighted_mean(&here, &self.weights).unwrap_or_else(UnitQuaternion::identity)
    }

    /// The mean of the demonstrations' final orientations, where a replay ends.
    pub fn end(&self) -> UnitQuaternion<f64> {
        self.at(1.0)
    }

    /// The orientation at each point of `path`, by its normalised arc length (a path of one
    /// point, or of no length, is at progress 1: already at the goal).
    pub fn along(&self, path: &Path) -> Vec<UnitQuaternion<f64>> {
        progress(path).into_iter().map(|s| self.at(s)).collect()
    }
}

/// Normalised arc length at each point of `path`: 0 at the start, 1 at the end (all 1 for a
/// path without length).
pub fn progress(path: &Path) -> Vec<f64> {
    let arc = path.arc_lengths();
    let total = arc.last().copied().unwrap_or(0.0);
    if total > 0.0 {
        arc.iter().map(|s| s / total).collect()
    } else {
        vec![1.0; arc.len()]
    }
}

/// The mean rotation of `rotations` (equal weights): the unit eigenvector of the largest
/// eigenvalue of `Σ q qᵀ` (Markley et al., "Averaging quaternions", 2007), which does not
/// care about the signs of the `q`, signed to lie in the first one's hemisphere. `None` for
/// no rotations.
pub fn mean(rotations: &[UnitQuaternion<f64>]) -> Option<UnitQuaternion<f64>> {
    weighted_mean(rotations, &vec![1.0; rotations.len()])
}

/// [`mean`] with a weight per rotation (`Σ w q qᵀ`; weights past the rotations count as 0,
/// missing ones as 1).
pub fn weighted_mean(
    rotations: &[UnitQuaternion<f64>],
    weights: &[f64],
) -> Option<UnitQuaternion<f64>> {
    let first = *rotations.first()?;
    if rotations.len() == 1 {
        return Some(first);
    }
    let m: Matrix4<f64> = rotations
        .iter()
        .enumerate()
        .map(|(i, q)| weights.get(i).copied().unwrap_or(1.0) * (q.coords * q.coords.transpose()))
        .sum();
    let eigen = SymmetricEigen::new(m);
    let best = eigen.eigenvalues.imax();
    let mut v = eigen.eigenvectors.column(best).into_owned();
    if v.dot(&first.coords) < 0.0 {
        v = -v;
    }
    Some(UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(
        v,
    )))
}

/// The orientations a replay from the arm's `start` orientation steers the tool through:
/// `demonstrated` (one per path point, [`OrientationModel::along`]) with the difference
/// `Δ = start · demonstrated[0]⁻¹` carried and shrunk along `progress` (`Δ^(1-s)`
/// applied in the root frame), so the first is `start` and the last the demonstrated final
/// orientation.
pub fn blend_from(
    start: &UnitQuaternion<f64>,
    demonstrated: &[UnitQuaternion<f64>],
    progress: &[f64],
) -> Vec<UnitQuaternion<f64>> {
    let Some(first) = demonstrated.first() else {
        return Vec::new();
    };
    let delta = start * first.inverse();
    demonstrated
        .iter()
        .zip(progress)
        .map(|(q, &s)| delta.powf(1.0 - s.clamp(0.0, 1.0)) * q)
        .collect()
}

/// A rotation for messages: its angle in degrees about its unit axis in the root frame
/// (`"0°"` for none), numbers to four significant digits.
pub fn describe(rotation: &UnitQuaternion<f64>) -> String {
    match rotation.axis_angle() {
        Some((axis, angle)) => format!(
            "{}° about ({}, {}, {})",
            fileio::Num(angle.to_degrees()),
            fileio::Num(axis.x),
            fileio::Num(axis.y),
            fileio::Num(axis.z)
        ),
        None => "0°".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use std::path::Path as FsPath;

    fn turn(deg: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
    }

    fn demo(points: Vec<f64>, rotations: Vec<UnitQuaternion<f64>>) -> Demonstration {
        Demonstration::from_points_oriented(FsPath::new("d.csv"), 1, points, rotations).unwrap()
    }

    #[test]
    fn one_demonstration_is_slerped_by_progress() {
        let m = OrientationModel::from_demonstrations(&[demo(
            vec![0.0, 1.0, 3.0],
            vec![turn(0.0), turn(10.0), turn(70.0)],
        )])
        .unwrap()
        .unwrap();
        // Progress 0, 1/3, 1 at the samples; halfway between the last two at 2/3.
        assert!(m.at(0.0).angle_to(&turn(0.0)) < 1e-12);
        assert!(m.at(1.0 / 3.0).angle_to(&turn(10.0)) < 1e-9);
        assert!(m.at(2.0 / 3.0).angle_to(&turn(40.0)) < 1e-9);
        assert!(m.end().angle_to(&turn(70.0)) < 1e-12);
        assert!(m.at(7.0).angle_to(&turn(70.0)) < 1e-12, "clamped");
    }

    #[test]
    fn the_mean_is_on_the_sphere_and_ignores_signs() {
        let minus = UnitQuaternion::new_unchecked(-turn(30.0).into_inner());
        let q = mean(&[turn(10.0), minus]).unwrap();
        assert!(
            q.angle_to(&turn(20.0)) < 1e-9,
            "{}",
            q.angle_to(&turn(20.0))
        );
        assert!(q.coords.dot(&turn(10.0).coords) > 0.0);
        assert_eq!(mean(&[]), None);
        // Two demonstrations: the model ends at the mean of their final orientations.
        let m = OrientationModel::from_demonstrations(&[
            demo(vec![0.0, 1.0], vec![turn(0.0), turn(50.0)]),
            demo(vec![0.0, 2.0], vec![turn(0.0), turn(70.0)]),
        ])
        .unwrap()
        .unwrap();
        assert!(m.end().angle_to(&turn(60.0)) < 1e-9);
        assert!(m.at(0.5).angle_to(&turn(30.0)) < 1e-9);
    }

    #[test]
    fn forgetting_weighs_the_older_orientations_down() {
        let demos = [
            demo(vec![0.0, 1.0], vec![turn(0.0), turn(0.0)]),
            demo(vec![0.0, 1.0], vec![turn(0.0), turn(60.0)]),
        ];
        // Weights 0.001 and 1 (forget 0.001): the newer turn all but alone.
        let m = OrientationModel::weighted(&demos, &[0.001, 1.0])
            .unwrap()
            .unwrap();
        assert!(m.end().angle_to(&turn(60.0)).to_degrees() < 0.1);
        // Equal weights: halfway; a forgotten one does not count.
        let even = OrientationModel::weighted(&demos, &[1.0, 1.0])
            .unwrap()
            .unwrap();
        assert!(even.end().angle_to(&turn(30.0)) < 1e-9);
        let gone = OrientationModel::weighted(&demos, &[1e-4, 1.0])
            .unwrap()
            .unwrap();
        assert!(gone.end().angle_to(&turn(60.0)) < 1e-12);
    }

    #[test]
    fn a_demonstration_without_orientations_is_named() {
        let bare = Demonstration::from_points(FsPath::new("bare.csv"), 1, vec![0.0, 1.0]).unwrap();
        let e = OrientationModel::from_demonstrations(&[bare]).unwrap_err();
        assert_eq!(e.file, FsPath::new("bare.csv"));
        assert_eq!(e.field, "ow");
        assert!(matches!(*e.problem, Problem::MissingOrientation { .. }));
        assert_eq!(OrientationModel::from_demonstrations(&[]).unwrap(), None);
    }

    #[test]
    fn the_blend_starts_at_the_arm_and_ends_at_the_demonstrated() {
        let demonstrated = [turn(0.0), turn(30.0), turn(60.0)];
        let start = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4);
        let out = blend_from(&start, &demonstrated, &[0.0, 0.5, 1.0]);
        assert!(out[0].angle_to(&start) < 1e-12);
        assert!(out[2].angle_to(&turn(60.0)) < 1e-12);
        // Halfway, half the difference is left.
        let left = out[1] * turn(30.0).inverse();
        assert!((left.angle() - 0.2).abs() < 1e-9);
        // From the demonstrated start, the blend changes nothing.
        let same = blend_from(&turn(0.0), &demonstrated, &[0.0, 0.5, 1.0]);
        for (a, b) in same.iter().zip(&demonstrated) {
            assert!(a.angle_to(b) < 1e-12);
        }
    }
}
