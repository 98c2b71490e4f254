//! Demonstration CSVs: a header line, a `t` column in seconds, then named columns (the
//! pendant writes `t,q1..q6,x,y,z`). The task's `space.columns` pick the columns that make
//! the points; every other column is ignored. Each row is checked and a bad one is reported
//! with its line number.

use std::path::{Path, PathBuf};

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
}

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

        let ndim = space.ndim();
        let mut demo = Demonstration {
            file: file.to_path_buf(),
            t: Vec::new(),
            ndim,
            points: Vec::new(),
            lines: Vec::new(),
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
        })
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
