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

use std::io::Write;
use std::path::{Path as FsPath, PathBuf};

use fileio::{FileId, OutputSet};

use crate::demo::Demonstration;
use crate::learn::Learned;
use crate::path::Path;
use crate::picture::{self, Canvas};
use crate::plan::Plan;
use fmm::npy::write_npy_to;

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
    /// The files the run read ([`crate::Task::inputs`]): an output that is one of them is
    /// refused rather than written over it.
    pub inputs: &'a [FileId],
    /// Whether to write the maps (`W.npy`, `D.npy`) and the pictures; without them only the
    /// paths are written (for scripts that want the path: at 2000 x 2000 the maps and
    /// pictures cost more than the planning).
    pub maps: bool,
}

/// Why the outputs could not be written: the output policy's error, naming the file or
/// folder as given (never a temporary name). Nothing in the folder has changed then.
pub type OutputError = fileio::OutputError;

/// Writes one output file's bytes.
type Writer<'a> = Box<dyn Fn(&mut dyn Write) -> std::io::Result<()> + 'a>;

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

/// Writes every file into `dir` (created if needed); returns what it wrote. The files
/// appear together or not at all: each is written under a temporary name first, and only
/// when all are written are they renamed into place. An output that is one of the run's
/// inputs, or a destination that is not a regular file, is refused before anything is
/// written.
pub fn write_outputs(dir: &FsPath, out: &Outputs<'_>) -> Result<Vec<PathBuf>, OutputError> {
    write_outputs_with(dir, out, &mut |_| Ok(()))
}

/// [`write_outputs`] with a hook called before each file is written (tests make it fail on
/// one file to check that nothing of the run is left).
pub fn write_outputs_with(
    dir: &FsPath,
    out: &Outputs<'_>,
    before: &mut dyn FnMut(&FsPath) -> std::io::Result<()>,
) -> Result<Vec<PathBuf>, OutputError> {
    fileio::output::prepare_folder(dir)?;
    // Declared before `files`, whose writers borrow them.
    let mut pictures: Vec<(&'static str, Canvas)> = Vec::new();
    let mut files: Vec<(PathBuf, Writer<'_>)> = Vec::new();
    for (k, p) in out.paths.iter().enumerate() {
        let file = dir.join(path_file_name(k, out.paths.len()));
        files.push((file, Box::new(move |w: &mut dyn Write| p.write_csv(w))));
    }
    if out.maps {
        maps(dir, out, &mut pictures, &mut files);
    }
    for (name, canvas) in &pictures {
        files.push((
            dir.join(name),
            Box::new(move |mut w: &mut dyn Write| canvas.encode(&mut w)),
        ));
    }

    let mut set = OutputSet::new(out.inputs.iter().copied());
    // Every destination checked before the first byte is written.
    for (file, _) in &files {
        set.check(file)?;
    }
    for (file, write) in &files {
        set.write(file, |w| {
            before(file)?;
            write(w)
        })?;
    }
    set.commit()
}

/// The maps' writers and the pictures (drawn here, encoded when written).
fn maps<'a>(
    dir: &FsPath,
    out: &Outputs<'a>,
    pictures: &mut Vec<(&'static str, Canvas)>,
    files: &mut Vec<(PathBuf, Writer<'a>)>,
) {
    let plan = out.plan;
    for (name, g) in [("W.npy", plan.w()), ("D.npy", plan.d())] {
        files.push((
            dir.join(name),
            Box::new(move |mut w: &mut dyn Write| write_npy_to(&mut w, g)),
        ));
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
    pictures.push(("W.png", w));

    let mut d = Canvas::new(space, &slice);
    let max = d.colour(plan.d());
    d.level_lines(plan.d(), max / 20.0, [0, 0, 0], 0.6);
    for s in out.streamlines {
        d.polyline(s.points(), picture::STREAM, 1.0, 0.5);
    }
    overlay(&mut d);
    pictures.push(("D.png", d));

    if let Some(l) = out.learned {
        let mut wp = Canvas::new(space, &slice);
        wp.mask(&l.wp, picture::WP, 1.0);
        pictures.push(("Wp.png", wp));

        let mut dil = Canvas::new(space, &slice);
        let max = l.wp_map.data().iter().copied().fold(0.0, f64::max);
        dil.gray(&l.wp_map, max);
        for demo in out.demos {
            dil.polyline(demo.points(), picture::DEMO, 1.0, 1.0);
        }
        pictures.push(("Wp-dilated.png", dil));
    }
}
