//! The geometric path a plan produces: points in the task's space, from the start to the goal,
//! with the value of D at each point. It carries no time: a trajectory module times it
//! (velocity and acceleration limits) through its arc-length parametrisation
//! ([`Path::arc_lengths`], [`Path::sample`]).

use std::io::Write;

use nalgebra::UnitQuaternion;

use crate::space::Axis;

/// A polyline from a start to the goal, D strictly decreasing along it.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    axes: Vec<Axis>,
    points: Vec<f64>,
    values: Vec<f64>,
    /// Descent steps that followed the interpolated gradient / fell back to the steepest
    /// neighbour (for the summary and for tests): this one counts the gradient steps.
    pub gradient_steps: usize,
    /// Descent steps that fell back to the steepest neighbour cell, where the interpolated
    /// gradient gave no step that lowers D (next to obstacles, at saddles).
    pub neighbour_steps: usize,
    /// The demonstrated tool orientation at each point, when the plan follows it
    /// ([`crate::Plan::with_orientation`]); `None`: the replay holds the start orientation.
    orientations: Option<Vec<UnitQuaternion<f64>>>,
}

impl Path {
    pub(crate) fn new(axes: Vec<Axis>) -> Path {
        Path {
            axes,
            points: Vec::new(),
            values: Vec::new(),
            gradient_steps: 0,
            neighbour_steps: 0,
            orientations: None,
        }
    }

    /// Sets the tool orientation at each point (one per point; any other count clears it).
    pub(crate) fn set_orientations(&mut self, orientations: Option<Vec<UnitQuaternion<f64>>>) {
        self.orientations = orientations.filter(|o| o.len() == self.len());
    }

    /// The demonstrated tool orientation at each point (the tool frame's rotation in the
    /// arm's root frame), `None` when the replay holds the start orientation
    /// (`replay.orientation = "hold"`, or a path not planned from demonstrations).
    pub fn orientations(&self) -> Option<&[UnitQuaternion<f64>]> {
        self.orientations.as_deref()
    }

    pub(crate) fn push(&mut self, x: &[f64], value: f64) {
        self.points.extend_from_slice(&x[..self.ndim()]);
        self.values.push(value);
    }

    pub(crate) fn pop(&mut self) {
        if self.values.pop().is_some() {
            self.points.truncate(self.values.len() * self.ndim());
        }
    }

    /// The axes of the task's space (names and units of the coordinates).
    pub fn axes(&self) -> &[Axis] {
        &self.axes
    }
    /// Coordinates per point: the space's number of axes.
    pub fn ndim(&self) -> usize {
        self.axes.len()
    }
    /// Number of points.
    pub fn len(&self) -> usize {
        self.values.len()
    }
    /// Whether the path has no point (a planned path always has at least the start).
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
    /// Point `i`, `ndim` coordinates, in the axes' units; `None` past the end.
    pub fn point(&self, i: usize) -> Option<&[f64]> {
        let n = self.ndim();
        self.points
            .get(i.checked_mul(n)?..i.checked_add(1)?.checked_mul(n)?)
    }
    /// The points from the start to the goal, `ndim` coordinates each.
    pub fn points(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        self.points.chunks_exact(self.ndim().max(1))
    }
    /// The start, `None` for an empty path.
    pub fn first(&self) -> Option<&[f64]> {
        self.point(0)
    }
    /// The end (at or near the goal), `None` for an empty path.
    pub fn last(&self) -> Option<&[f64]> {
        self.point(self.len().checked_sub(1)?)
    }
    /// D at each point (its Lyapunov function): strictly decreasing, 0 at the goal.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// Total length, in the space's unit.
    pub fn length(&self) -> f64 {
        self.points()
            .zip(self.points().skip(1))
            .map(|(a, b)| distance(a, b))
            .sum()
    }

    /// Arc length at each point, starting at 0.
    pub fn arc_lengths(&self) -> Vec<f64> {
        let mut s = Vec::with_capacity(self.len());
        let mut acc = 0.0;
        let mut prev: Option<&[f64]> = None;
        for p in self.points() {
            if let Some(q) = prev {
                acc += distance(p, q);
            }
            s.push(acc);
            prev = Some(p);
        }
        s
    }

    /// The point at arc length `s` (clamped to the path), by linear interpolation, written
    /// into `out`. `arc` is [`Path::arc_lengths`], computed once by the caller.
    pub fn sample(&self, arc: &[f64], s: f64, out: &mut [f64]) {
        let n = self.ndim();
        let (Some(first), Some(last)) = (self.first(), self.last()) else {
            return;
        };
        let k = arc.partition_point(|&a| a <= s);
        if k == 0 {
            out[..n].copy_from_slice(first);
            return;
        }
        let (Some(a), Some(b)) = (self.point(k - 1), self.point(k)) else {
            out[..n].copy_from_slice(last);
            return;
        };
        let span = arc[k] - arc[k - 1];
        let f = if span > 0.0 {
            (s - arc[k - 1]) / span
        } else {
            0.0
        };
        for i in 0..n {
            out[i] = a[i] + f * (b[i] - a[i]);
        }
    }

    /// Writes the path as CSV: `s` (arc length, in the space's unit), one column per axis with
    /// the task's column names, and `D`. There is no `t`: timing is the trajectory's job.
    pub fn write_csv<W: Write>(&self, mut w: W) -> std::io::Result<()> {
        let names: Vec<&str> = self.axes.iter().map(|a| a.name.as_str()).collect();
        writeln!(w, "s,{},D", names.join(","))?;
        for ((p, s), d) in self.points().zip(self.arc_lengths()).zip(&self.values) {
            write!(w, "{s:.9}")?;
            for v in p {
                write!(w, ",{v:.9}")?;
            }
            writeln!(w, ",{d:.9}")?;
        }
        Ok(())
    }
}

/// Euclidean distance between two points.
pub fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Distance from `p` to the segment `a`-`b`.
pub fn distance_to_segment(p: &[f64], a: &[f64], b: &[f64]) -> f64 {
    let (mut ab2, mut ap_ab) = (0.0, 0.0);
    for i in 0..p.len() {
        let ab = b[i] - a[i];
        ab2 += ab * ab;
        ap_ab += (p[i] - a[i]) * ab;
    }
    let t = if ab2 > 0.0 {
        (ap_ab / ab2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.iter()
        .zip(a.iter().zip(b))
        .map(|(p, (a, b))| {
            let q = a + t * (b - a);
            (p - q) * (p - q)
        })
        .sum::<f64>()
        .sqrt()
}

/// Distance from `p` to a polyline given as points.
pub fn distance_to_polyline<'a>(p: &[f64], mut points: impl Iterator<Item = &'a [f64]>) -> f64 {
    let Some(mut prev) = points.next() else {
        return f64::INFINITY;
    };
    let mut best = distance(p, prev);
    for q in points {
        best = best.min(distance_to_segment(p, prev, q));
        prev = q;
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::Unit;

    fn path(points: &[[f64; 2]]) -> Path {
        let axes = ["x", "y"]
            .iter()
            .map(|n| Axis {
                name: n.to_string(),
                unit: Unit::Metre,
            })
            .collect();
        let mut p = Path::new(axes);
        for (i, q) in points.iter().enumerate() {
            p.push(q, (points.len() - i) as f64);
        }
        p
    }

    #[test]
    fn arc_length_sampling_interpolates() {
        let p = path(&[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]);
        assert_eq!(p.length(), 7.0);
        let arc = p.arc_lengths();
        assert_eq!(arc, vec![0.0, 3.0, 7.0]);
        let mut out = [0.0; 2];
        p.sample(&arc, 5.0, &mut out);
        assert_eq!(out, [3.0, 2.0]);
        p.sample(&arc, -1.0, &mut out);
        assert_eq!(out, [0.0, 0.0]);
        p.sample(&arc, 99.0, &mut out);
        assert_eq!(out, [3.0, 4.0]);
    }

    #[test]
    fn points_past_the_end_are_none_not_a_panic() {
        let p = path(&[[0.0, 1.0], [2.0, 3.0]]);
        assert_eq!(p.point(1), Some(&[2.0, 3.0][..]));
        assert_eq!(p.point(2), None);
        assert_eq!(p.point(usize::MAX), None);
        let empty = path(&[]);
        assert_eq!(
            (empty.point(0), empty.first(), empty.last()),
            (None, None, None)
        );
        let mut out = [7.0; 2];
        empty.sample(&[], 0.0, &mut out);
        assert_eq!(out, [7.0; 2]);
    }

    #[test]
    fn csv_has_arc_length_axes_and_d() {
        let p = path(&[[0.0, 0.0], [0.5, 0.0]]);
        let mut buf = Vec::new();
        p.write_csv(&mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "s,x,y,D");
        assert_eq!(lines[2], "0.500000000,0.500000000,0.000000000,1.000000000");
    }

    #[test]
    fn segment_distance_clamps_to_the_ends() {
        assert_eq!(
            distance_to_segment(&[1.0, 1.0], &[0.0, 0.0], &[2.0, 0.0]),
            1.0
        );
        assert_eq!(
            distance_to_segment(&[3.0, 0.0], &[0.0, 0.0], &[2.0, 0.0]),
            1.0
        );
        let pts = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]];
        let d = distance_to_polyline(&[2.0, 0.5], pts.iter().map(|p| &p[..]));
        assert_eq!(d, 1.0);
    }
}
