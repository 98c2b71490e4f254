//! NumPy `.npy` files in and out of [`Grid`]s (feature `npy`): f64 speed maps and times,
//! bool masks; C order only, the layout `Grid` keeps.
//!
//! Parsing is `npyz`'s; this module checks what a solver needs (dtype, order, shape) and
//! names the file in every error. Files are written next to their destination and renamed
//! into place, so a reader never sees half a file.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::{Grid, GridError};

/// Why a `.npy` file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// Opening, reading, creating, writing or renaming failed at the OS level.
    #[error("{path}: {source}")]
    Io {
        /// The file read, or when writing, the temporary file beside the destination (the
        /// destination itself if the final rename fails).
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The bytes are not a `.npy` file: bad magic or header, or data shorter than the
    /// header's shape.
    #[error("{path}: not a NumPy .npy file ({reason})")]
    Format {
        /// The file read.
        path: PathBuf,
        /// `npyz`'s message; "data ends early (...)" for a truncated payload.
        reason: String,
    },
    /// An element type this reader does not take (e.g. `<i8` or `<f4` where f64 is read).
    #[error("{path}: dtype is {found}, expected {expected}")]
    Dtype {
        /// The file read.
        path: PathBuf,
        /// The header's `descr`, quotes removed (`<i8`, `|b1`, ...).
        found: String,
        /// What the called reader accepts, in words and NumPy code (`float64 (<f8)`).
        expected: &'static str,
    },
    /// A Fortran-order array with more than one axis longer than 1 (with at most one such
    /// axis both orders lay out the same bytes, so those are accepted).
    #[error(
        "{path}: array is in Fortran order; save it in C order (numpy.ascontiguousarray) first"
    )]
    FortranOrder {
        /// The file read.
        path: PathBuf,
    },
    /// The header's shape cannot make a [`Grid`] (0 axes, an empty or too long axis, more
    /// than [`MAX_DIM`](crate::MAX_DIM) axes); checked before the data is read.
    #[error("{path}: shape {shape:?} is not a grid: {source}")]
    Shape {
        /// The file read.
        path: PathBuf,
        /// The header's shape, cells per axis.
        shape: Vec<u64>,
        /// Which layout rule fails.
        source: GridError,
    },
    /// The cell sizes given to [`read_npy_with_cell`] do not fit the file's shape: neither
    /// one size nor one per axis ([`GridError::CellCount`], checked before the data is
    /// read), or a size that is not finite and positive ([`GridError::BadCell`]). The file
    /// is fine; the caller's sizes are at fault.
    #[error("{path}: cell sizes {cell:?} for shape {shape:?}: {source}")]
    Cell {
        /// The file read.
        path: PathBuf,
        /// The header's shape, cells per axis.
        shape: Vec<u64>,
        /// The cell sizes given.
        cell: Vec<f64>,
        /// [`GridError::CellCount`] (names the count expected and got) or
        /// [`GridError::BadCell`].
        source: GridError,
    },
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> NpyError + '_ {
    move |source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens a file, checks dtype (one of `accept`) and order, and returns the reader and shape.
fn open(
    path: &Path,
    accept: &[&str],
    expected: &'static str,
) -> Result<(npyz::NpyFile<BufReader<File>>, Vec<usize>), NpyError> {
    let file = File::open(path).map_err(io(path))?;
    let npy = npyz::NpyFile::new(BufReader::new(file)).map_err(|e| {
        if e.kind() == std::io::ErrorKind::InvalidData
            || e.kind() == std::io::ErrorKind::UnexpectedEof
        {
            NpyError::Format {
                path: path.to_path_buf(),
                reason: e.to_string(),
            }
        } else {
            io(path)(e)
        }
    })?;
    // `descr` is the Python literal, quotes included for plain types.
    let found = npy.dtype().descr().trim_matches('\'').to_string();
    if !accept.contains(&found.as_str()) {
        return Err(NpyError::Dtype {
            path: path.to_path_buf(),
            found,
            expected,
        });
    }
    if npy.order() == npyz::Order::Fortran && npy.shape().iter().filter(|&&n| n > 1).count() > 1 {
        return Err(NpyError::FortranOrder {
            path: path.to_path_buf(),
        });
    }
    let shape_err = |source| NpyError::Shape {
        path: path.to_path_buf(),
        shape: npy.shape().to_vec(),
        source,
    };
    let shape: Vec<usize> = npy
        .shape()
        .iter()
        .map(|&n| usize::try_from(n))
        .collect::<Result<_, _>>()
        .map_err(|_| shape_err(GridError::TooLarge { shape: Vec::new() }))?;
    // Check the shape before reading, so a bad one is named and not allocated.
    if shape.is_empty() {
        return Err(shape_err(GridError::NoAxes));
    }
    if let Err(e) = Grid::new(&shape, &[1.0], ()) {
        return Err(shape_err(e));
    }
    Ok((npy, shape))
}

fn read_vec<T: npyz::Deserialize>(
    path: &Path,
    npy: npyz::NpyFile<BufReader<File>>,
) -> Result<Vec<T>, NpyError> {
    npy.into_vec::<T>().map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            NpyError::Format {
                path: path.to_path_buf(),
                reason: format!("data ends early ({e})"),
            }
        } else {
            io(path)(e)
        }
    })
}

/// Reads an f64 array (either byte order) in C order, of 1 to [`crate::MAX_DIM`] axes, as a
/// grid of cell size `cell` (one entry, or one per axis).
pub fn read_npy_with_cell(path: &Path, cell: &[f64]) -> Result<Grid<f64>, NpyError> {
    let (npy, shape) = open(path, &["<f8", ">f8"], "float64 (<f8)")?;
    let cell_err = |source| NpyError::Cell {
        path: path.to_path_buf(),
        shape: shape.iter().map(|&n| n as u64).collect(),
        cell: cell.to_vec(),
        source,
    };
    if cell.len() != 1 && cell.len() != shape.len() {
        return Err(cell_err(GridError::CellCount {
            ndim: shape.len(),
            got: cell.len(),
        }));
    }
    let data = read_vec::<f64>(path, npy)?;
    Grid::from_vec(&shape, cell, data).map_err(|source| match source {
        GridError::CellCount { .. } | GridError::BadCell { .. } => cell_err(source),
        _ => NpyError::Shape {
            path: path.to_path_buf(),
            shape: shape.iter().map(|&n| n as u64).collect(),
            source,
        },
    })
}

/// Reads an f64 array (either byte order) in C order, cell size 1.
pub fn read_npy(path: impl AsRef<Path>) -> Result<Grid<f64>, NpyError> {
    read_npy_with_cell(path.as_ref(), &[1.0])
}

/// Reads a bool array (NumPy `|b1`) in C order, cell size 1 (masks for [`crate::distance`]).
pub fn read_npy_mask(path: impl AsRef<Path>) -> Result<Grid<bool>, NpyError> {
    let path = path.as_ref();
    let (npy, shape) = open(path, &["|b1"], "bool (|b1)")?;
    let data = read_vec::<bool>(path, npy)?;
    Grid::from_vec(&shape, &[1.0], data).map_err(|source| NpyError::Shape {
        path: path.to_path_buf(),
        shape: shape.iter().map(|&n| n as u64).collect(),
        source,
    })
}

/// Writes a grid as a little-endian f64 array in C order (the cell size is not stored).
/// The file appears whole or not at all.
pub fn write_npy(path: impl AsRef<Path>, grid: &Grid<f64>) -> Result<(), NpyError> {
    let path = path.as_ref();
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = write_to(&tmp, grid).and_then(|()| std::fs::rename(&tmp, path).map_err(io(path)));
    if result.is_err() {
        // Best effort: the temporary file is ours and useless now.
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn write_to(tmp: &Path, grid: &Grid<f64>) -> Result<(), NpyError> {
    use npyz::WriterBuilder;
    let file = File::create(tmp).map_err(io(tmp))?;
    let shape: Vec<u64> = grid.shape().iter().map(|&n| n as u64).collect();
    let mut out = BufWriter::with_capacity(1 << 20, file);
    {
        let mut writer = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&shape)
            .writer(&mut out)
            .begin_nd()
            .map_err(io(tmp))?;
        writer
            .extend(grid.data().iter().copied())
            .map_err(io(tmp))?;
        writer.finish().map_err(io(tmp))?;
    }
    out.flush().map_err(io(tmp))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A v1.0 `.npy` file with the given header dict and payload.
    fn npy_bytes(dict: &str, payload: &[u8]) -> Vec<u8> {
        let mut header = dict.to_string();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(payload);
        out
    }

    fn f64_payload(v: &[f64]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn round_trip_keeps_shape_and_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.npy");
        let g = Grid::from_vec(
            &[2, 3],
            &[1.0],
            vec![0.0, 1.5, -2.0, f64::INFINITY, 4.0, 5.0],
        )
        .unwrap();
        write_npy(&path, &g).unwrap();
        let back = read_npy(&path).unwrap();
        assert_eq!(back.shape(), &[2, 3]);
        assert_eq!(back.data(), g.data());
        // No temporary file left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn reads_a_hand_made_file_and_a_mask() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.npy");
        let bytes = npy_bytes(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }",
            &f64_payload(&[1.0, 2.0, 3.0]),
        );
        std::fs::write(&path, bytes).unwrap();
        assert_eq!(read_npy(&path).unwrap().data(), &[1.0, 2.0, 3.0]);
        let mpath = dir.path().join("m.npy");
        let bytes = npy_bytes(
            "{'descr': '|b1', 'fortran_order': False, 'shape': (2, 2), }",
            &[1, 0, 0, 1],
        );
        std::fs::write(&mpath, bytes).unwrap();
        assert_eq!(
            read_npy_mask(&mpath).unwrap().data(),
            &[true, false, false, true]
        );
    }

    #[test]
    fn bad_files_get_named_errors() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, bytes: &[u8]| {
            let p = dir.path().join(name);
            std::fs::write(&p, bytes).unwrap();
            p
        };
        let missing = dir.path().join("missing.npy");
        let err = read_npy(&missing).unwrap_err();
        assert!(matches!(err, NpyError::Io { .. }), "{err}");
        assert!(err.to_string().contains("missing.npy"), "{err}");

        let p = write(
            "i.npy",
            &npy_bytes(
                "{'descr': '<i8', 'fortran_order': False, 'shape': (2,), }",
                &[0; 16],
            ),
        );
        let err = read_npy(&p).unwrap_err();
        assert!(
            matches!(&err, NpyError::Dtype { found, .. } if found == "<i8"),
            "{err}"
        );

        let p = write(
            "f.npy",
            &npy_bytes(
                "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 2), }",
                &f64_payload(&[1.0; 4]),
            ),
        );
        assert!(matches!(
            read_npy(&p).unwrap_err(),
            NpyError::FortranOrder { .. }
        ));

        let p = write(
            "short.npy",
            &npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 2), }",
                &f64_payload(&[1.0; 3]),
            ),
        );
        let err = read_npy(&p).unwrap_err();
        assert!(matches!(err, NpyError::Format { .. }), "{err}");

        let p = write("junk.npy", b"hello world, not numpy at all");
        assert!(matches!(read_npy(&p).unwrap_err(), NpyError::Format { .. }));

        let p = write(
            "scalar.npy",
            &npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (), }",
                &f64_payload(&[1.0]),
            ),
        );
        assert!(matches!(
            read_npy(&p).unwrap_err(),
            NpyError::Shape {
                source: GridError::NoAxes,
                ..
            }
        ));

        // Cell sizes that do not fit are the caller's, and the message says so.
        let p = write(
            "grid.npy",
            &npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }",
                &f64_payload(&[0.0; 6]),
            ),
        );
        let err = read_npy_with_cell(&p, &[0.1, 0.2, 0.3]).unwrap_err();
        assert!(
            matches!(
                &err,
                NpyError::Cell {
                    source: GridError::CellCount { ndim: 2, got: 3 },
                    ..
                }
            ),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            format!(
                "{}: cell sizes [0.1, 0.2, 0.3] for shape [2, 3]: expected 1 or 2 cell sizes (one per axis), got 3",
                p.display()
            )
        );
        assert!(matches!(
            read_npy_with_cell(&p, &[0.1, -1.0]).unwrap_err(),
            NpyError::Cell {
                source: GridError::BadCell { axis: 1, .. },
                ..
            }
        ));
        assert_eq!(
            read_npy_with_cell(&p, &[0.1, 0.2]).unwrap().shape(),
            &[2, 3]
        );

        let p = write(
            "empty.npy",
            &npy_bytes(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 0), }",
                &[],
            ),
        );
        assert!(matches!(
            read_npy(&p).unwrap_err(),
            NpyError::Shape {
                source: GridError::EmptyAxis { axis: 1 },
                ..
            }
        ));
    }
}
