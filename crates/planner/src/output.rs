//! What `marcha plan` and `marcha learn` leave in their output folder: the paths as CSV, the
//! maps as `.npy`, and the pictures.
//!
//! | file | contents |
//! |---|---|
//! | `path.csv`, or `path-<k>.csv` for the k-th start (from 1) when there are several | `s` (arc length), the space's columns, `D` (see [`Path::write_csv`]) |
//! | `W.npy`, `D.npy` | the velocity map the second wave ran on, and D (f64, C order, inf = unreachable) |
//! | `W.png` | W in gray (black 0, white 1) with the demonstrations (red), paths (cyan), starts (yellow), goal (green) |
//! | `D.png` | D in colour (viridis up to its 98th percentile, black = unreachable) with level lines every 1/20 of that, streamlines from a 12 x 12 lattice of starts (white), demonstrations, paths, starts, goal |
//! | `Wp.png` | (learning) step 1: the cells of the connected demonstrations, white on black |
//! | `Wp-dilated.png` | (learning) step 3: the dilated Wp after Fast Marching, gray, black outside the area of influence, with the demonstrations |

use std::path::{Path as FsPath, PathBuf};

use crate::demo::Demonstration;
use crate::learn::Learned;
use crate::path::Path;
use crate::picture::{self, Canvas, PictureError};
use crate::plan::Plan;
use fmm::npy::{NpyError, write_npy};

/// Everything that goes into the output folder.
#[derive(Debug, Clone, Copy)]
pub struct Outputs<'a> {
    /// The plan whose W and D are written (`W.npy`, `D.npy`, `W.png`, `D.png`).
    pub plan: &'a Plan,
    /// FM Learning's intermediate maps (`Wp.png`, `Wp-dilated.png`); `None` for plain FM².
    pub learned: Option<&'a Learned>,
    /// Demonstrations drawn on the pictures.
    pub demos: &'a [Demonstration],
    /// One path per start, each written as a CSV and drawn.
    pub paths: &'a [Path],
    /// Drawn on `D.png` only, not written as CSV.
    pub streamlines: &'a [Path],
}

/// Why the outputs could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Creating the folder or writing a path CSV failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The folder or file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Writing `W.npy` or `D.npy` failed (the error names the file).
    #[error(transparent)]
    Npy(#[from] NpyError),
    /// Writing a PNG failed (the error names the file).
    #[error(transparent)]
    Picture(#[from] PictureError),
}

/// Starts per axis of the streamline lattice in `D.png`.
pub const STREAMLINES_PER_AXIS: usize = 12;

/// The name of the k-th path file (0-based `k` of `count`).
pub fn path_file_name(k: usize, count: usize) -> String {
    if count == 1 {
        "path.csv".to_string()
    } else {
        format!("path-{}.csv", k + 1)
    }
}

/// Writes every file into `dir` (created if needed); returns what it wrote.
pub fn write_outputs(dir: &FsPath, out: &Outputs<'_>) -> Result<Vec<PathBuf>, OutputError> {
    let io = |path: &FsPath| {
        let path = path.to_path_buf();
        move |source| OutputError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut written = Vec::new();
    for (k, p) in out.paths.iter().enumerate() {
        let file = dir.join(path_file_name(k, out.paths.len()));
        let f = std::fs::File::create(&file).map_err(io(&file))?;
        p.write_csv(std::io::BufWriter::new(f)).map_err(io(&file))?;
        written.push(file);
    }
    let plan = out.plan;
    for (name, g) in [("W.npy", plan.w()), ("D.npy", plan.d())] {
        let file = dir.join(name);
        write_npy(&file, g)?;
        written.push(file);
    }

    let space = plan.space();
    let slice = space
        .cell_index(plan.goal())
        .unwrap_or_else(|| vec![0; space.ndim()]);
    let overlay = |c: &mut Canvas| {
        for d in out.demos {
            c.polyline(d.points(), picture::DEMO, 2.0, 1.0);
        }
        for p in out.paths {
            c.polyline(p.points(), picture::PATH, 3.0, 1.0);
        }
        for p in out.paths {
            if let Some(s) = p.first() {
                c.marker(s, picture::START, 4.0);
            }
        }
        c.marker(plan.goal(), picture::GOAL, 5.0);
    };

    let mut w = Canvas::new(space, &slice);
    w.gray(plan.w(), 1.0);
    overlay(&mut w);
    written.push(save(&w, dir, "W.png")?);

    let mut d = Canvas::new(space, &slice);
    let max = d.colour(plan.d());
    d.level_lines(plan.d(), max / 20.0, [0, 0, 0], 0.6);
    for s in out.streamlines {
        d.polyline(s.points(), picture::STREAM, 1.0, 0.5);
    }
    overlay(&mut d);
    written.push(save(&d, dir, "D.png")?);

    if let Some(l) = out.learned {
        let mut wp = Canvas::new(space, &slice);
        wp.mask(&l.wp, picture::WP, 1.0);
        written.push(save(&wp, dir, "Wp.png")?);

        let mut dil = Canvas::new(space, &slice);
        let max = l.wp_map.data().iter().copied().fold(0.0, f64::max);
        dil.gray(&l.wp_map, max);
        for demo in out.demos {
            dil.polyline(demo.points(), picture::DEMO, 1.0, 1.0);
        }
        written.push(save(&dil, dir, "Wp-dilated.png")?);
    }
    Ok(written)
}

fn save(c: &Canvas, dir: &FsPath, name: &str) -> Result<PathBuf, PictureError> {
    let file = dir.join(name);
    c.save(&file)?;
    Ok(file)
}
