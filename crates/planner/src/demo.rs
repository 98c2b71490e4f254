//! Demonstration CSVs: a header line, a `t` column in seconds, then named columns (the
//! pendant writes `t,q1..q6,x,y,z,ow,ox,oy,oz`, [`arm_model::recorded_columns`]). The task's
//! `space.columns` pick the columns that make the points. Each row is checked and a bad one
//! is reported with its line number.
//!
//! The tool's orientation: `ow,ox,oy,oz` are the unit quaternion of the tool frame's rotation
//! in the arm's root frame, scalar first ([`arm_model::ORIENTATION_COLUMNS`]). When the
//! header has all four they are read with every row: each value must be a finite number, the
//! four must have a norm within [`QUATERNION_NORM_TOLERANCE`] of 1 (they are then
//! normalised), and since `q` and `-q` are the same rotation each sample is flipped when
//! needed to lie in the same hemisphere as the one before, so consecutive samples are
//! close on the sphere ([`Demonstration::orientations`]). A file without them (recorded before
//! they were written, or written by hand) still loads, without orientations; a task whose
//! `replay.orientation` is `"demonstrated"` refuses it, naming the first missing column
//! ([`Demonstration::require_orientations`]). Every other column is ignored.

use std::path::{Path, PathBuf};

use arm_model::ORIENTATION_COLUMNS;
use nalgebra::{Quaternion, UnitQuaternion};

use crate::error::{InputError, Problem};
use crate::space::Space;

/// One recorded demonstration, reduced to the task's space.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// The CSV it came from (later errors name it).
    pub file: PathBuf,
    /// Sample times in seconds, strictly increasing.
    pub t: Vec<f64>,
    ndim: usize,
    /// Points, `ndim` coordinates each, flat.
    points: Vec<f64>,
    /// The CSV line of each point (u32: a file within the size bound has fewer lines).
    lines: Vec<u32>,
    /// The tool's orientation at each sample, when the file has the four columns.
    orientations: Orientations,
}

/// A demonstration's orientation samples, or the first orientation column its file lacks.
#[derive(Debug, Clone, PartialEq)]
enum Orientations {
    /// One per sample, unit norm, sign-continuous.
    Read(Vec<UnitQuaternion<f64>>),
    /// The first of [`ORIENTATION_COLUMNS`] the header lacks, and the header as read.
    Missing {
        column: &'static str,
        header: String,
        line: u32,
    },
}

/// How far from 1 the norm of a row's `ow,ox,oy,oz` may be before the row is refused: the
/// recorder writes every digit, and four values rounded to 5 decimals stay well within it.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl Demonstration {
    /// Reads a demonstration CSV, streamed (the text is never held whole); a file that
    /// cannot be read (missing, not a regular file, over
    /// [`fileio::ReadLimit::DEMONSTRATION`]) gives an error with line 0 (the task loader
    /// then points at the task's entry instead).
    pub fn read(path: &Path, space: &Space) -> Result<Demonstration, InputError> {
        Demonstration::read_input(path, space).map(|(d, _)| d)
    }

    /// [`Demonstration::read`], with the identity of the file read (for the output policy).
    pub fn read_input(
        path: &Path,
        space: &Space,
    ) -> Result<(Demonstration, fileio::FileId), InputError> {
        let input = fileio::input::open(path, fileio::ReadLimit::DEMONSTRATION).map_err(|e| {
            InputError {
                file: path.to_path_buf(),
                line: 0,
                field: String::new(),
                problem: Box::new(Problem::File(e)),
            }
        })?;
        let id = input.id;
        Ok((Demonstration::parse_reader(input, path, space)?, id))
    }

    /// Parses CSV text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path, space: &Space) -> Result<Demonstration, InputError> {
        Demonstration::parse_reader(text.as_bytes(), file, space)
    }

    /// Parses CSV from a reader, row by row; `file` names it in errors. Messages quote at
    /// most a short, printable excerpt of the file's text.
    pub fn parse_reader(
        input: impl std::io::Read,
        file: &Path,
        space: &Space,
    ) -> Result<Demonstration, InputError> {
        let err = |line: usize, field: &str, problem: Problem| InputError {
            file: file.to_path_buf(),
            line,
            field: field.to_string(),
            problem: Box::new(problem),
        };
        // A read error of the input (the size bound passed, the OS) is the file's, not a
        // syntax error.
        let csv_error = |e: csv::Error, line: usize| -> InputError {
            let problem = match e.kind() {
                csv::ErrorKind::UnequalLengths {
                    expected_len, len, ..
                } => Problem::FieldCount {
                    expected: *expected_len as usize,
                    got: *len as usize,
                },
                csv::ErrorKind::Io(_) => match e.into_kind() {
                    csv::ErrorKind::Io(io) => {
                        return err(0, "", Problem::File(fileio::input::error_of(file, io)));
                    }
                    _ => Problem::Syntax {
                        message: "cannot be read".to_string(),
                    },
                },
                _ => Problem::Syntax {
                    message: e.to_string(),
                },
            };
            err(line, "", problem)
        };
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(input);
        let header = reader.headers().map_err(|e| csv_error(e, 1))?.clone();
        let header_line = header.position().map_or(1, |p| p.line() as usize);
        let names: Vec<&str> = header.iter().collect();
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(err(
                    header_line,
                    &fileio::excerpt(n),
                    Problem::DuplicateColumn {
                        column: fileio::excerpt(n),
                    },
                ));
            }
        }
        let find = |column: &str| {
            names.iter().position(|n| *n == column).ok_or_else(|| {
                err(
                    header_line,
                    column,
                    Problem::MissingColumn {
                        column: column.to_string(),
                        header: fileio::excerpt(&names.join(",")),
                    },
                )
            })
        };
        let t_col = find("t")?;
        let cols: Vec<usize> = space
            .axes()
            .iter()
            .map(|a| find(&a.name))
            .collect::<Result<_, _>>()?;

        let o_cols: Result<Vec<usize>, &'static str> = ORIENTATION_COLUMNS
            .iter()
            .map(|c| names.iter().position(|n| n == c).ok_or(*c))
            .collect();
        let ndim = space.ndim();
        let mut demo = Demonstration {
            file: file.to_path_buf(),
            t: Vec::new(),
            ndim,
            points: Vec::new(),
            lines: Vec::new(),
            orientations: match &o_cols {
                Ok(_) => Orientations::Read(Vec::new()),
                Err(column) => Orientations::Missing {
                    column,
                    header: fileio::excerpt(&names.join(",")),
                    line: u32::try_from(header_line).unwrap_or(u32::MAX),
                },
            },
        };
        let mut record = csv::StringRecord::new();
        let mut point = vec![0.0; ndim];
        loop {
            match reader.read_record(&mut record) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line() as usize);
                    return Err(csv_error(e, line));
                }
            }
            let line = record.position().map_or(0, |p| p.line() as usize);
            let number = |col: usize| -> Result<f64, InputError> {
                let text = record.get(col).unwrap_or("");
                let v: f64 = text.parse().map_err(|_| {
                    err(
                        line,
                        names[col],
                        Problem::NotNumber {
                            text: fileio::excerpt(text),
                        },
                    )
                })?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(err(
                        line,
                        names[col],
                        Problem::NotFinite {
                            text: fileio::excerpt(text),
                        },
                    ))
                }
            };
            let t = number(t_col)?;
            if let Some(&previous) = demo.t.last()
                && t <= previous
            {
                return Err(err(
                    line,
                    "t",
                    Problem::TimeNotIncreasing { previous, value: t },
                ));
            }
            for (p, &c) in point.iter_mut().zip(&cols) {
                *p = number(c)?;
            }
            if let Some((axis, value)) = space.outside_axis(&point) {
                return Err(err(
                    line,
                    names[cols[axis]],
                    Problem::OutsideBounds {
                        axis,
                        name: space.axes()[axis].name.clone(),
                        value,
                        lower: space.lower()[axis],
                        upper: space.upper()[axis],
                    },
                ));
            }
            if let (Ok(oc), Orientations::Read(list)) = (&o_cols, &mut demo.orientations) {
                let mut v = [0.0; 4];
                for (x, &c) in v.iter_mut().zip(oc) {
                    *x = number(c)?;
                }
                let q = Quaternion::new(v[0], v[1], v[2], v[3]);
                let norm = q.norm();
                if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                    return Err(err(
                        line,
                        &ORIENTATION_COLUMNS.join(","),
                        Problem::QuaternionNorm {
                            norm,
                            tolerance: QUATERNION_NORM_TOLERANCE,
                        },
                    ));
                }
                let mut q = UnitQuaternion::from_quaternion(q);
                // q and -q are one rotation: stay in the previous sample's hemisphere.
                if let Some(previous) = list.last()
                    && previous.coords.dot(&q.coords) < 0.0
                {
                    q = UnitQuaternion::new_unchecked(-q.into_inner());
                }
                list.push(q);
            }
            demo.t.push(t);
            demo.points.extend_from_slice(&point);
            demo.lines.push(u32::try_from(line).unwrap_or(u32::MAX));
        }
        if demo.t.is_empty() {
            return Err(err(header_line, "", Problem::NoSamples));
        }
        Ok(demo)
    }

    /// Builds a demonstration from points directly (tests, generated demonstrations); `t` is
    /// the sample index in seconds and `lines` count from 2 as if written below a header.
    /// `points` must hold one or more whole points of `ndim` (at least 1) coordinates: a
    /// demonstration is never empty, so [`Demonstration::first`] and
    /// [`Demonstration::last`] always have a sample to give.
    pub fn from_points(
        file: &Path,
        ndim: usize,
        points: Vec<f64>,
    ) -> Result<Demonstration, InputError> {
        if ndim == 0 || points.is_empty() || !points.len().is_multiple_of(ndim) {
            return Err(InputError {
                file: file.to_path_buf(),
                line: 0,
                field: String::new(),
                problem: Box::new(Problem::NotPoints {
                    ndim,
                    got: points.len(),
                }),
            });
        }
        let n = points.len() / ndim;
        Ok(Demonstration {
            file: file.to_path_buf(),
            t: (0..n).map(|i| i as f64).collect(),
            ndim,
            points,
            lines: (2..n + 2)
                .map(|l| u32::try_from(l).unwrap_or(u32::MAX))
                .collect(),
            orientations: Orientations::Missing {
                column: ORIENTATION_COLUMNS[0],
                header: String::new(),
                line: 0,
            },
        })
    }

    /// [`Demonstration::from_points`] with the tool's orientation at each sample (tests,
    /// generated demonstrations): one per point, made sign-continuous as when read.
    pub fn from_points_oriented(
        file: &Path,
        ndim: usize,
        points: Vec<f64>,
        orientations: Vec<UnitQuaternion<f64>>,
    ) -> Result<Demonstration, InputError> {
        let mut demo = Demonstration::from_points(file, ndim, points)?;
        if orientations.len() != demo.len() {
            return Err(InputError {
                file: file.to_path_buf(),
                line: 0,
                field: ORIENTATION_COLUMNS.join(","),
                problem: Box::new(Problem::OrientationCount {
                    points: demo.len(),
                    orientations: orientations.len(),
                }),
            });
        }
        let mut list: Vec<UnitQuaternion<f64>> = Vec::with_capacity(orientations.len());
        for mut q in orientations {
            if let Some(previous) = list.last()
                && previous.coords.dot(&q.coords) < 0.0
            {
                q = UnitQuaternion::new_unchecked(-q.into_inner());
            }
            list.push(q);
        }
        demo.orientations = Orientations::Read(list);
        Ok(demo)
    }

    /// The tool's orientation at each sample (`ow,ox,oy,oz`, see the module documentation),
    /// `None` when the file lacks one of the four columns.
    pub fn orientations(&self) -> Option<&[UnitQuaternion<f64>]> {
        match &self.orientations {
            Orientations::Read(list) => Some(list),
            Orientations::Missing { .. } => None,
        }
    }

    /// The orientations, or the error of a task that needs them (`replay.orientation =
    /// "demonstrated"`) and a file that lacks one of the columns: it names the file, its
    /// header line and the first missing column.
    pub fn require_orientations(&self) -> Result<&[UnitQuaternion<f64>], InputError> {
        match &self.orientations {
            Orientations::Read(list) => Ok(list),
            Orientations::Missing {
                column,
                header,
                line,
            } => Err(InputError {
                file: self.file.clone(),
                line: *line as usize,
                field: (*column).to_owned(),
                problem: Box::new(Problem::MissingOrientation {
                    column: (*column).to_owned(),
                    header: header.clone(),
                }),
            }),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }
    /// Never true for a parsed demonstration.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    /// Sample `i` in the task's space; `None` past the end.
    pub fn point(&self, i: usize) -> Option<&[f64]> {
        let n = self.ndim;
        self.points
            .get(i.checked_mul(n)?..i.checked_add(1)?.checked_mul(n)?)
    }
    /// All samples in order.
    pub fn points(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        self.points.chunks_exact(self.ndim.max(1))
    }
    /// The first sample, where step 1 starts connecting.
    pub fn first(&self) -> &[f64] {
        // Never empty: `parse` refuses a file without samples, `from_points` an empty list.
        &self.points[..self.ndim]
    }
    /// The last sample: what the goal averages when the task gives none.
    pub fn last(&self) -> &[f64] {
        // As `first`: at least one whole point of `ndim >= 1` coordinates.
        &self.points[self.points.len() - self.ndim..]
    }
    /// The CSV line sample `i` was read from.
    pub fn line(&self, i: usize) -> usize {
        self.lines.get(i).map_or(0, |&l| l as usize)
    }
    /// Length of the polyline through the samples.
    pub fn length(&self) -> f64 {
        self.points()
            .zip(self.points().skip(1))
            .map(|(a, b)| crate::path::distance(a, b))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_points_refuses_what_is_not_one_or_more_whole_points() {
        let file = Path::new("gen.csv");
        for (ndim, points) in [(2, vec![]), (2, vec![1.0, 2.0, 3.0]), (0, vec![1.0])] {
            let got = points.len();
            let err = Demonstration::from_points(file, ndim, points).unwrap_err();
            assert_eq!(*err.problem, Problem::NotPoints { ndim, got });
            assert_eq!(err.file, file);
        }
        let err = Demonstration::from_points(file, 2, vec![]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "gen.csv: 0 coordinates do not make one or more points of 2 coordinates"
        );
    }

    fn xz() -> Space {
        Space::new(
            &["x".to_owned(), "z".to_owned()],
            &[0.0; 2],
            &[1.0; 2],
            &[0.1],
        )
        .unwrap()
    }

    #[test]
    fn orientation_columns_are_read_normalised_and_sign_continuous() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // The second row is the first's rotation with the sign flipped; the third is 90°
        // about z written slightly off unit norm.
        let text = format!(
            "t,x,z,ow,ox,oy,oz\n0,0.1,0.1,1,0,0,0\n1,0.2,0.1,-1,0,0,0\n2,0.3,0.1,{},0,0,{}\n",
            h * 1.0005,
            h * 1.0005
        );
        let d = Demonstration::parse(&text, Path::new("o.csv"), &xz()).unwrap();
        let o = d.require_orientations().unwrap();
        assert_eq!(o.len(), 3);
        for q in o {
            assert!((q.coords.norm() - 1.0).abs() < 1e-12, "normalised");
        }
        // Same hemisphere as the sample before: the flipped row reads as +1.
        assert_eq!(o[1].coords.w, 1.0);
        assert!(o[1].coords.dot(&o[0].coords) > 0.0 && o[2].coords.dot(&o[1].coords) > 0.0);
        assert!((o[2].angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // A later sample on the other side is flipped too.
        let text = "t,x,z,ow,ox,oy,oz\n0,0.1,0.1,0.8,0,0,0.6\n1,0.2,0.1,-0.6,0,0,-0.8\n";
        let d = Demonstration::parse(text, Path::new("o.csv"), &xz()).unwrap();
        let o = d.orientations().unwrap();
        assert_eq!((o[1].coords.w, o[1].coords.z), (0.6, 0.8));
    }

    #[test]
    fn bad_orientations_are_named_by_line_and_column() {
        let e = |text: &str| Demonstration::parse(text, Path::new("o.csv"), &xz()).unwrap_err();
        let bad = e("t,x,z,ow,ox,oy,oz\n0,0.1,0.1,1,0,0,0\n1,0.2,0.1,0.9,0,0,0\n");
        assert_eq!((bad.line, bad.field.as_str()), (3, "ow,ox,oy,oz"));
        assert!(
            matches!(*bad.problem, Problem::QuaternionNorm { norm, .. } if (norm - 0.9).abs() < 1e-12)
        );
        assert_eq!(
            bad.to_string(),
            "o.csv:3: ow,ox,oy,oz: the orientation quaternion has norm 0.9, not 1 (within 0.001): not a rotation"
        );
        let zero = e("t,x,z,ow,ox,oy,oz\n0,0.1,0.1,0,0,0,0\n");
        assert!(matches!(*zero.problem, Problem::QuaternionNorm { .. }));
        let nan = e("t,x,z,ow,ox,oy,oz\n0,0.1,0.1,1,0,NaN,0\n");
        assert_eq!((nan.line, nan.field.as_str()), (2, "oy"));
        assert!(matches!(*nan.problem, Problem::NotFinite { .. }));
        let inf = e("t,x,z,ow,ox,oy,oz\n0,0.1,0.1,1,0,0,inf\n");
        assert_eq!(inf.field, "oz");
        let word = e("t,x,z,ow,ox,oy,oz\n0,0.1,0.1,one,0,0,0\n");
        assert_eq!(word.field, "ow");
        assert!(matches!(*word.problem, Problem::NotNumber { .. }));
    }

    #[test]
    fn a_file_without_orientation_loads_and_is_refused_only_when_needed() {
        // An old recording: no orientation columns at all.
        let d = Demonstration::parse("t,x,z\n0,0.1,0.1\n", Path::new("old.csv"), &xz()).unwrap();
        assert_eq!(d.orientations(), None);
        let err = d.require_orientations().unwrap_err();
        assert_eq!(
            (err.file.as_path(), err.line, err.field.as_str()),
            (Path::new("old.csv"), 1, "ow")
        );
        // Three of the four: the missing one is named.
        let d = Demonstration::parse(
            "t,x,z,ow,ox,oz\n0,0.1,0.1,1,0,0\n",
            Path::new("part.csv"),
            &xz(),
        )
        .unwrap();
        let err = d.require_orientations().unwrap_err();
        assert_eq!(err.field, "oy");
        assert_eq!(
            err.to_string(),
            "part.csv:1: oy: the header has no column `oy` (it has: t,x,z,ow,ox,oz); replay.orientation = \"demonstrated\" needs the tool's orientation ow,ox,oy,oz in every demonstration"
        );
    }

    #[test]
    fn a_built_demonstration_has_a_first_and_a_last_sample() {
        let one = Demonstration::from_points(Path::new("a.csv"), 2, vec![1.0, 2.0]).unwrap();
        assert_eq!(
            (one.first(), one.last()),
            (&[1.0, 2.0][..], &[1.0, 2.0][..])
        );
        let three =
            Demonstration::from_points(Path::new("b.csv"), 2, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
                .unwrap();
        assert_eq!((three.len(), three.line(2)), (3, 4));
        assert_eq!(
            (three.first(), three.last()),
            (&[1.0, 2.0][..], &[5.0, 6.0][..])
        );
        assert_eq!(three.point(1), Some(&[3.0, 4.0][..]));
        assert_eq!(three.point(3), None);
    }
}
