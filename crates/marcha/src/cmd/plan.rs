//! `marcha plan`: plain (saturated) FM² from a task file, and the helpers `learn` and
//! `replay` share with it (start parsing, stage timing, the summary lines, the spinner).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use planner::output::{Outputs, STREAMLINES_PER_AXIS, write_outputs};

/// Plain (saturated) FM²: plan from START to the task's goal around its obstacles, ignoring
/// the demonstrations.
///
/// Runs the first wave from the obstacles and walls (enlarged by `robot.radius`), saturates
/// it at `fm2.sat`, runs the second wave from the goal and descends it from START. Writes
/// `path.csv`, `W.npy`, `D.npy`, `W.png` and `D.png` into DIR and prints a summary.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task file (TOML); see config/tasks/README.md for its keys.
    #[arg(value_name = "TASK.toml")]
    pub task: PathBuf,
    /// Start point in the task's space, comma separated, one value per `space.columns` entry,
    /// in metres (x, y, z) or radians (q1..q9): `0.3,0.4`.
    #[arg(long, value_name = "A,B[,C...]", allow_hyphen_values = true)]
    pub start: String,
    /// Folder for the path, maps and pictures (created if missing). Its files appear
    /// together or not at all; an input of the run or anything but a regular file there is
    /// never replaced.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Read the demonstrations and images the task names even where they lie outside the
    /// task file's folder tree (by `..`, an absolute path or a symbolic link). Without it
    /// such a path is an error, so a task file from someone else cannot read other files.
    #[arg(long)]
    pub allow_outside_task: bool,
    /// Write only the path: no `W.npy`, `D.npy` nor pictures (for scripts that want the
    /// path; at fine cells the maps and pictures cost more than planning). The second wave
    /// then stops once the start is settled; the path is the same.
    #[arg(long)]
    pub no_maps: bool,
}

/// The containment `--allow-outside-task` asks for.
pub(crate) fn containment(allow_outside_task: bool) -> planner::task::Containment {
    if allow_outside_task {
        planner::task::Containment::Anywhere
    } else {
        planner::task::Containment::Inside
    }
}

/// Loads the task, runs saturated FM² from `--start` to the goal and writes the output
/// folder, printing the time of each stage.
pub fn run(args: Args) -> anyhow::Result<()> {
    let progress = Progress::new();
    let task = planner::Task::load_with(&args.task, containment(args.allow_outside_task))?;
    let start = parse_point(&args.start, &task.space)?;

    progress.stage("first wave (obstacles and walls)");
    let (env, t_first) = timed(|| planner::Environment::from_task(&task))?;
    progress.stage("second wave (from the goal)");
    // Without maps only the path from `start` is wanted: the wave stops once it is settled.
    let until = if args.no_maps {
        vec![start.clone()]
    } else {
        Vec::new()
    };
    let (plan, t_second) = timed(|| planner::plan_task_until(&task, &env, &until))?;
    progress.stage("gradient descent");
    let ((path, escape), t_descent) = timed(|| planner::margin::path_from(&task, &plan, &start))?;
    if !args.no_maps {
        progress.stage("pictures");
    }
    let streamlines = if args.no_maps {
        Vec::new()
    } else {
        plan.streamlines(STREAMLINES_PER_AXIS, &task.path)
    };
    let paths = [path];
    let written = write_outputs(
        &args.out,
        &Outputs {
            plan: &plan,
            learned: None,
            demos: &[],
            paths: &paths,
            streamlines: &streamlines,
            inputs: &task.inputs,
            maps: !args.no_maps,
        },
    )?;
    progress.finish();

    print_task(&task);
    println!("first wave    {}", ms(t_first));
    println!("second wave   {}", ms(t_second));
    if let Some(e) = &escape {
        print_escape(e, &task);
    }
    print_path("path", &paths[0], &task, t_descent);
    print_written(&written);
    Ok(())
}

/// Parses `A,B[,C...]` into a point of the task's space.
pub(crate) fn parse_point(text: &str, space: &planner::Space) -> anyhow::Result<Vec<f64>> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| {
            let v = fileio::excerpt(v.trim());
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                Ok(_) => anyhow::bail!(
                    "--start {}: `{v}` is not a finite number (beyond the range of f64, or inf or NaN)",
                    fileio::excerpt(text)
                ),
                Err(_) => anyhow::bail!("--start {}: `{v}` is not a number", fileio::excerpt(text)),
            }
        })
        .collect::<anyhow::Result<_>>()?;
    let names: Vec<&str> = space.axes().iter().map(|a| a.name.as_str()).collect();
    if values.len() != names.len() {
        anyhow::bail!(
            "--start {text}: expected {} values ({}), got {}",
            names.len(),
            names.join(","),
            values.len()
        );
    }
    Ok(values)
}

/// Runs `f` and measures it on the wall clock, for the stage times the commands print (not
/// a benchmark: those are in `crates/planner/benches`).
pub(crate) fn timed<T, E>(f: impl FnOnce() -> Result<T, E>) -> Result<(T, Duration), E> {
    let t0 = Instant::now();
    let out = f()?;
    Ok((out, t0.elapsed()))
}

/// `d` in milliseconds, right-aligned to line up the summary's columns.
pub(crate) fn ms(d: Duration) -> String {
    format!("{:9.1} ms", d.as_secs_f64() * 1e3)
}

/// The summary's `task` line: file, dimension, axes, grid shape and cell size.
pub(crate) fn print_task(task: &planner::Task) {
    let s = &task.space;
    let names: Vec<&str> = s.axes().iter().map(|a| a.name.as_str()).collect();
    let shape: Vec<String> = s.shape().iter().map(|n| n.to_string()).collect();
    let cells: Vec<String> = s.cell().iter().map(|h| format!("{h}")).collect();
    println!(
        "task          {}: {}-D space {}, {} cells of {} {}",
        task.file.display(),
        s.ndim(),
        names.join(","),
        shape.join(" x "),
        cells.join(" x "),
        s.unit()
    );
}

/// The summary line of one path (`name` is `path` or `path <k>`): length in the space's
/// unit, points, how the descent went, and its time `t`.
pub(crate) fn print_path(name: &str, p: &planner::Path, task: &planner::Task, t: Duration) {
    println!(
        "{name:<13} length {:.4} {}, {} points ({} gradient steps, {} neighbour steps), descent {}",
        p.length(),
        task.space.unit(),
        p.len(),
        p.gradient_steps,
        p.neighbour_steps,
        ms(t).trim()
    );
}

/// The line saying that a start in the robot-radius margin was left along the first wave's
/// gradient before the descent.
pub(crate) fn print_escape(e: &planner::margin::Escape, task: &planner::Task) {
    println!(
        "start         {} is {} {u} from the nearest obstacle or wall, inside robot.radius = {} {u}: left the margin along the first wave's gradient to {}",
        fileio::text::point(&e.from),
        fileio::Num(e.clearance),
        fileio::Num(e.radius),
        fileio::text::point(&e.to),
        u = task.space.unit()
    );
}

/// The summary's `wrote` line: every file written, in order.
pub(crate) fn print_written(files: &[PathBuf]) {
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    println!("wrote         {}", names.join(" "));
}

/// A spinner on stderr naming the current stage; silent when stderr is not a terminal.
pub(crate) struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    /// A ticking spinner when stderr is a terminal, nothing otherwise (pipes, CI logs).
    pub(crate) fn new() -> Progress {
        if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::new_spinner();
            bar.enable_steady_tick(Duration::from_millis(100));
            Progress(Some(bar))
        } else {
            Progress(None)
        }
    }

    /// Names the stage now running.
    pub(crate) fn stage(&self, what: &str) {
        if let Some(b) = &self.0 {
            b.set_message(what.to_string());
        }
    }

    /// Clears the spinner before the summary is printed (also done on drop).
    pub(crate) fn finish(&self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/tasks")
            .join(name)
    }

    #[test]
    fn starts_are_parsed_and_checked_against_the_space() {
        let t = planner::Task::load(&task("default.toml")).unwrap();
        assert_eq!(parse_point("0.3, 0.4", &t.space).unwrap(), vec![0.3, 0.4]);
        let e = parse_point("0.3,x", &t.space).unwrap_err().to_string();
        assert_eq!(e, "--start 0.3,x: `x` is not a number");
        let e = parse_point("0.3", &t.space).unwrap_err().to_string();
        assert_eq!(e, "--start 0.3: expected 2 values (x,z), got 1");
    }

    #[test]
    fn plan_writes_the_path_maps_and_pictures() {
        let dir = tempfile::tempdir().unwrap();
        run(Args {
            task: task("default.toml"),
            start: "0.25,0.40".to_string(),
            out: dir.path().to_path_buf(),
            allow_outside_task: false,
            no_maps: false,
        })
        .unwrap();
        for f in ["path.csv", "W.npy", "D.npy", "W.png", "D.png"] {
            assert!(dir.path().join(f).is_file(), "{f} missing");
        }
        let csv = std::fs::read_to_string(dir.path().join("path.csv")).unwrap();
        assert!(csv.starts_with("s,x,z,D\n0.000000000,0.250000000,0.400000000,"));
        let last = csv.lines().last().unwrap();
        assert!(
            last.contains(",0.620000000,0.080000000,0.000000000"),
            "{last}"
        );
    }

    #[test]
    fn plan_with_no_maps_writes_the_path_alone() {
        let dir = tempfile::tempdir().unwrap();
        run(Args {
            task: task("default.toml"),
            start: "0.25,0.40".to_string(),
            out: dir.path().to_path_buf(),
            allow_outside_task: false,
            no_maps: true,
        })
        .unwrap();
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["path.csv"]);
    }

    #[test]
    fn the_path_without_maps_is_the_path_with_them() {
        // Without maps the wave stops at the start. One thread, so both runs round alike.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let path = |no_maps: bool| {
            let dir = tempfile::tempdir().unwrap();
            pool.install(|| {
                run(Args {
                    task: task("default.toml"),
                    start: "0.25,0.40".to_string(),
                    out: dir.path().to_path_buf(),
                    allow_outside_task: false,
                    no_maps,
                })
            })
            .unwrap();
            std::fs::read_to_string(dir.path().join("path.csv")).unwrap()
        };
        let early = path(true);
        assert!(early.lines().count() > 20, "{early}");
        assert_eq!(early, path(false));
    }
}
