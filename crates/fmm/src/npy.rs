//! NumPy `.npy` files in and out of [`Grid`]s (feature `npy`): f64 speed maps and times,
//! bool masks; C order only, the layout `Grid` keeps.
//!
//! Parsing is `npyz`'s; this module checks what a solver needs (dtype, order, shape) and
//! names the file in every error. Files are read under the workspace's input policy
//! (`fileio`: regular files only), the header is bounded ([`MAX_HEADER`]) before it is
//! read, and the file's length must be exactly what the header's shape says, checked
//! before the data is read (a longer file is not silently cut, a shorter one not
//! allocated for). Files are written next to their destination and renamed into place
//! (`fileio`'s output policy), so a reader never sees half a file and nothing but a
//! regular file is ever replaced.

use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};

use fileio::input::{Input, InputFileError, ReadLimit};
use fileio::output::{OutputError, OutputSet};

use crate::{Grid, GridError};

/// Most bytes of a `.npy` header read. NumPy writes a few hundred and by default refuses to
/// read more than 10000; a larger one is refused before it is allocated.
pub const MAX_HEADER: usize = 1 << 16;

/// Why a `.npy` file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// Opening or reading failed at the OS level.
    #[error("{path}: {source}")]
    Io {
        /// The file read.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is not one the input policy reads (not a regular file, missing).
    #[error(transparent)]
    Input(#[from] InputFileError),
    /// The destination is not one the output policy replaces, or writing failed; the error
    /// names the destination as given.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The bytes are not a `.npy` file: bad magic or header, a header over [`MAX_HEADER`],
    /// or data shorter or longer than the header's shape.
    #[error("{path}: not a NumPy .npy file ({reason})")]
    Format {
        /// The file read.
        path: PathBuf,
        /// What is wrong; "data ends early (...)" for a truncated payload.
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

/// The size bound of a `.npy` input: none of its own, since the length must match the
/// header exactly (checked in [`open`]) and the grid's size is bounded by [`Grid`].
const NPY_LIMIT: ReadLimit = ReadLimit {
    max_bytes: u64::MAX,
    what: "a .npy file",
};

/// Opens a file under the input policy: the reader and the file's length.
fn open_file(path: &Path) -> Result<(Input, u64), NpyError> {
    let input = fileio::input::open(path, NPY_LIMIT)?;
    let len = input.len;
    Ok((input, len))
}

/// Reads the header from `input` (`file_len` bytes long, named `path` in errors), checks
/// dtype (one of `accept`), order, shape and length, and returns the reader (at the data)
/// and shape.
fn open<R: Read>(
    mut input: R,
    file_len: u64,
    path: &Path,
    accept: &[&str],
    expected: &'static str,
) -> Result<(Header<R>, Vec<usize>), NpyError> {
    let format = |reason: String| NpyError::Format {
        path: path.to_path_buf(),
        reason,
    };
    // Magic (6), version (2), header length (2 in version 1, 4 later): bounded before the
    // header is allocated.
    let mut head = vec![0u8; 10];
    read_exact(&mut input, &mut head, path)
        .map_err(|_| format("shorter than a .npy header".to_string()))?;
    if &head[..6] != b"\x93NUMPY" {
        return Err(format(
            "bad magic: it does not start with \\x93NUMPY".to_string(),
        ));
    }
    let header_len = if head[6] == 1 {
        usize::from(u16::from_le_bytes([head[8], head[9]]))
    } else {
        let mut more = [0u8; 2];
        read_exact(&mut input, &mut more, path)
            .map_err(|_| format("shorter than a .npy header".to_string()))?;
        head.extend_from_slice(&more);
        u32::from_le_bytes([head[8], head[9], more[0], more[1]]) as usize
    };
    if header_len > MAX_HEADER {
        return Err(format(format!(
            "a header of {header_len} bytes; at most {MAX_HEADER} are read"
        )));
    }
    let offset = head.len() + header_len;
    let mut header = vec![0u8; header_len];
    read_exact(&mut input, &mut header, path)
        .map_err(|_| format("data ends early (inside the header)".to_string()))?;
    // npyz multiplies the shape out unchecked: a shape whose cell count overflows is refused
    // here first.
    if let Some(dims) = shape_literal(&header)
        && dims
            .iter()
            .try_fold(1u64, |n, &d| n.checked_mul(d))
            .is_none()
    {
        return Err(format(format!(
            "the shape {dims:?} has more cells than any grid can hold"
        )));
    }
    head.extend_from_slice(&header);
    // npyz parses the header alone; the data is read in one piece by [`read_bulk`].
    let npy = npyz::NpyFile::new(Cursor::new(head)).map_err(|e| {
        if e.kind() == std::io::ErrorKind::InvalidData
            || e.kind() == std::io::ErrorKind::UnexpectedEof
        {
            // npyz's parse errors draw the header over several lines: the first says it.
            let message = e.to_string();
            format(message.lines().next().unwrap_or("").trim().to_string())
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
    // Every accepted dtype is 8 or 1 bytes wide.
    let item = if found == "|b1" { 1u64 } else { 8u64 };
    let data = file_len.saturating_sub(offset as u64);
    let want = npy.len().checked_mul(item);
    match want {
        Some(want) if want == data => {}
        Some(want) if data < want => {
            return Err(format(format!(
                "data ends early: {data} bytes of data, the shape {:?} needs {want}",
                npy.shape()
            )));
        }
        _ => {
            return Err(format(format!(
                "the data is longer than the header says: {data} bytes, the shape {:?} needs {}",
                npy.shape(),
                want.unwrap_or(u64::MAX)
            )));
        }
    }
    Ok((Header { npy, data: input }, shape))
}

/// A checked header and the reader at the first byte of the data.
struct Header<R> {
    npy: npyz::NpyFile<Cursor<Vec<u8>>>,
    data: R,
}

/// The numbers of the header's `'shape': (...)` tuple, when it can be read as such.
fn shape_literal(header: &[u8]) -> Option<Vec<u64>> {
    let text = std::str::from_utf8(header).ok()?;
    let rest = &text[text.find("'shape'")?..];
    let open = rest.find('(')?;
    let close = rest[open..].find(')')? + open;
    rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.trim_end_matches('L').parse::<u64>().ok())
        .collect()
}

fn read_exact(input: &mut impl Read, buf: &mut [u8], path: &Path) -> Result<(), NpyError> {
    input
        .read_exact(buf)
        .map_err(|e| NpyError::Input(fileio::input::error_of(path, e)))
}

/// Reads `count` items of `width` bytes into `buf` in one `read_exact` (no per-element
/// decoding: the values are the file's bytes, reordered after when the file's byte order is
/// not the machine's).
fn read_bulk<R: Read>(path: &Path, mut data: R, buf: &mut [u8]) -> Result<(), NpyError> {
    data.read_exact(buf).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            NpyError::Format {
                path: path.to_path_buf(),
                reason: format!("data ends early ({e})"),
            }
        } else {
            NpyError::Input(fileio::input::error_of(path, e))
        }
    })
}

/// Reads an f64 array (either byte order) in C order, of 1 to [`crate::MAX_DIM`] axes, as a
/// grid of cell size `cell` (one entry, or one per axis).
pub fn read_npy_with_cell(path: &Path, cell: &[f64]) -> Result<Grid<f64>, NpyError> {
    let (input, len) = open_file(path)?;
    grid_from(input, len, path, cell)
}

/// [`read_npy_with_cell`] on the bytes of a `.npy` file held in memory (`name` names it in
/// errors): the same checks, for data that did not come from a file (and for fuzzing).
pub fn parse_npy_with_cell(bytes: &[u8], name: &Path, cell: &[f64]) -> Result<Grid<f64>, NpyError> {
    grid_from(bytes, bytes.len() as u64, name, cell)
}

/// [`read_npy_mask`] on the bytes of a `.npy` file held in memory.
pub fn parse_npy_mask(bytes: &[u8], name: &Path) -> Result<Grid<bool>, NpyError> {
    mask_from(bytes, bytes.len() as u64, name)
}

fn grid_from<R: Read>(
    input: R,
    len: u64,
    path: &Path,
    cell: &[f64],
) -> Result<Grid<f64>, NpyError> {
    let (header, shape) = open(input, len, path, &["<f8", ">f8"], "float64 (<f8)")?;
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
    let big_endian = header.npy.dtype().descr().contains(">f8");
    let mut data = vec![0.0f64; header.npy.len() as usize];
    read_bulk(path, header.data, bytemuck::cast_slice_mut(&mut data))?;
    if big_endian != cfg!(target_endian = "big") {
        for v in &mut data {
            *v = f64::from_bits(v.to_bits().swap_bytes());
        }
    }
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
    let (input, len) = open_file(path)?;
    mask_from(input, len, path)
}

fn mask_from<R: Read>(input: R, len: u64, path: &Path) -> Result<Grid<bool>, NpyError> {
    let (header, shape) = open(input, len, path, &["|b1"], "bool (|b1)")?;
    let mut bytes = vec![0u8; header.npy.len() as usize];
    read_bulk(path, header.data, &mut bytes)?;
    // NumPy writes 0 and 1; any other byte is read as true, as npyz reads it.
    let data: Vec<bool> = bytes.iter().map(|&b| b != 0).collect();
    Grid::from_vec(&shape, &[1.0], data).map_err(|source| NpyError::Shape {
        path: path.to_path_buf(),
        shape: shape.iter().map(|&n| n as u64).collect(),
        source,
    })
}

/// Writes a grid as a little-endian f64 array in C order (the cell size is not stored).
/// The file appears whole or not at all, and only a missing or regular file is replaced
/// (a caller with inputs to protect, or several outputs, uses an [`OutputSet`] and
/// [`write_npy_to`]).
pub fn write_npy(path: impl AsRef<Path>, grid: &Grid<f64>) -> Result<(), NpyError> {
    let mut set = OutputSet::new([]);
    set.write(path.as_ref(), |w| write_npy_to(w, grid))?;
    set.commit()?;
    Ok(())
}

/// Writes a grid as a little-endian f64 `.npy` array in C order into `out`: the header
/// (format 1.0, padded to 64 bytes as NumPy pads it), then the values' bytes in one write
/// on a little-endian machine (converted in chunks on a big-endian one).
pub fn write_npy_to(out: &mut impl Write, grid: &Grid<f64>) -> std::io::Result<()> {
    let dims: Vec<String> = grid.shape().iter().map(|n| n.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let len = u16::try_from(header.len()).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "a shape too long for a .npy 1.0 header",
        )
    })?;
    out.write_all(b"\x93NUMPY\x01\x00")?;
    out.write_all(&len.to_le_bytes())?;
    out.write_all(header.as_bytes())?;
    if cfg!(target_endian = "little") {
        out.write_all(bytemuck::cast_slice(grid.data()))
    } else {
        for chunk in grid.data().chunks(1 << 13) {
            let bytes: Vec<u8> = chunk.iter().flat_map(|v| v.to_le_bytes()).collect();
            out.write_all(&bytes)?;
        }
        Ok(())
    }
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
    fn writes_numpys_layout_and_reads_both_byte_orders() {
        // The bytes NumPy's `np.save` writes for these arrays (1-D and 3-D), header padded
        // to 64 bytes: the values are copied out whole, not element by element.
        let values = [0.25, -1.0, f64::INFINITY, 3.5, 1e-300, 7.0];
        for (shape, literal) in [(vec![6usize], "(6,)"), (vec![1, 2, 3], "(1, 2, 3)")] {
            let g = Grid::from_vec(&shape, &[1.0], values.to_vec()).unwrap();
            let mut out = Vec::new();
            write_npy_to(&mut out, &g).unwrap();
            let dict = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {literal}, }}");
            assert_eq!(out, npy_bytes(&dict, &f64_payload(&values)), "{shape:?}");
            let back = parse_npy_with_cell(&out, Path::new("m.npy"), &[1.0]).unwrap();
            assert_eq!(back.data(), g.data());
        }
        let big: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
        let bytes = npy_bytes(
            "{'descr': '>f8', 'fortran_order': False, 'shape': (2, 3), }",
            &big,
        );
        let back = parse_npy_with_cell(&bytes, Path::new("b.npy"), &[1.0]).unwrap();
        assert_eq!(back.data(), &values);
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
        assert!(
            matches!(err, NpyError::Input(InputFileError::Io { .. })),
            "{err}"
        );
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

    #[test]
    fn the_length_must_be_what_the_header_says() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("long.npy");
        let dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }";
        std::fs::write(&p, npy_bytes(dict, &f64_payload(&[1.0, 2.0, 3.0]))).unwrap();
        let err = read_npy(&p).unwrap_err();
        assert!(matches!(err, NpyError::Format { .. }), "{err}");
        assert!(
            err.to_string().contains("longer than the header says"),
            "{err}"
        );
        let p = dir.path().join("mask.npy");
        let dict = "{'descr': '|b1', 'fortran_order': False, 'shape': (2,), }";
        std::fs::write(&p, npy_bytes(dict, &[1, 0, 1])).unwrap();
        assert!(matches!(
            read_npy_mask(&p).unwrap_err(),
            NpyError::Format { .. }
        ));
    }

    #[test]
    fn a_huge_header_is_refused_before_it_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big-header.npy");
        // Version 2: a u32 header length of 50 MB, and a file far shorter than that.
        let mut bytes = b"\x93NUMPY\x02\x00".to_vec();
        bytes.extend_from_slice(&50_000_000u32.to_le_bytes());
        bytes.extend_from_slice(b"{'descr': '<f8'");
        std::fs::write(&p, bytes).unwrap();
        let err = read_npy(&p).unwrap_err();
        assert!(
            err.to_string().contains("a header of 50000000 bytes"),
            "{err}"
        );
    }

    #[test]
    fn only_regular_files_are_read_and_replaced() {
        let err = read_npy("/dev/zero").unwrap_err();
        assert!(
            matches!(
                err,
                NpyError::Input(InputFileError::NotRegular {
                    kind: fileio::Kind::CharDevice,
                    ..
                })
            ),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        let g = Grid::from_vec(&[2], &[1.0], vec![1.0, 2.0]).unwrap();
        let target = dir.path().join("target.npy");
        std::fs::write(&target, "keep").unwrap();
        let link = dir.path().join("link.npy");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let err = write_npy(&link, &g).unwrap_err();
        assert!(err.to_string().contains("is a symbolic link"), "{err}");
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep");
        let missing = dir.path().join("no/such/t.npy");
        let err = write_npy(&missing, &g).unwrap_err();
        assert!(
            err.to_string()
                .starts_with(&format!("cannot write {}", missing.display())),
            "{err}"
        );
        let tmp = format!(".{}.tmp", std::process::id());
        assert!(!err.to_string().contains(&tmp), "{err}");
    }
}
