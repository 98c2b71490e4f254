//! `marcha learn`: FM Learning from a task file's demonstrations, the paths from each start,
//! and the output folder with the maps and pictures of every step.

use std::path::PathBuf;

use planner::output::{Outputs, STREAMLINES_PER_AXIS, path_file_name, write_outputs};

use super::plan::{
    Progress, containment, ms, parse_point, print_escape, print_path, print_task, print_written,
    timed,
};

/// FM Learning: learn a velocity map from the task's demonstrations and plan from it.
///
/// Runs the paper's six steps (connect the demonstrated points, dilate by `aoi`, Fast
/// Marching on the result rescaled to `1 - sat`, add to the saturated FM² map, restore the
/// obstacles, optional smoothing), then the second wave from the goal (the task's `goal`, or
/// the mean of the demonstrations' last points), and descends it from each start. Writes
/// `path.csv` (or `path-<k>.csv` for the k-th start), `W.npy`, `D.npy` and the pictures
/// `W.png`, `D.png`, `Wp.png`, `Wp-dilated.png` (with `--no-maps` only the paths), and prints
/// a summary.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task file (TOML); demonstration CSV paths in it are relative to the file.
    #[arg(value_name = "TASK.toml")]
    pub task: PathBuf,
    /// Start point in the task's space, comma separated, one value per `space.columns` entry,
    /// in metres (x, y, z) or radians (q1..q9): `0.1,0.2`. Repeat for several starts.
    /// Default: the first demonstration's first point.
    #[arg(long, value_name = "A,B[,C...]", allow_hyphen_values = true)]
    pub start: Vec<String>,
    /// Folder for the paths, maps and pictures (created if missing). Its files appear
    /// together or not at all; an input of the run (a demonstration called `path.csv`, say)
    /// or anything but a regular file there is never replaced.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Read the demonstrations and images the task names even where they lie outside the
    /// task file's folder tree (by `..`, an absolute path or a symbolic link).
    #[arg(long)]
    pub allow_outside_task: bool,
    /// Write only the paths: no `W.npy`, `D.npy` nor pictures (for scripts that want the
    /// path; at fine cells the maps and pictures cost more than planning).
    #[arg(long)]
    pub no_maps: bool,
    /// With `--no-maps`: run the whole second wave anyway (by default it stops once the
    /// starts are settled; the paths are the same).
    #[arg(long)]
    pub whole_wave: bool,
}

/// Loads the task (and its demonstrations), learns, plans from each `--start` (or from the
/// first demonstration's first point when none is given) and writes the output folder;
/// every error names its file or argument, and `main` prints it.
pub fn run(args: Args) -> anyhow::Result<()> {
    let progress = Progress::new();
    let task = planner::Task::load_with(&args.task, containment(args.allow_outside_task))?;
    let mut starts = args
        .start
        .iter()
        .map(|s| parse_point(s, &task.space))
        .collect::<anyhow::Result<Vec<_>>>()?;
    if starts.is_empty()
        && let Some(d) = task.demonstrations.first()
    {
        starts.push(d.first().to_vec());
    }

    progress.stage("first wave (obstacles and walls)");
    let (env, t_first) = timed(|| planner::Environment::from_task(&task))?;
    let goal = planner::task_goal(&task, &env)?;
    let mut on_stage = |stage| match stage {
        planner::Stage::Connect { done, total } => {
            if done.is_multiple_of(16) || done == total {
                progress.stage(&format!(
                    "learning: connecting demonstrated points {done}/{total}"
                ));
            }
        }
        other => progress.stage(&format!("learning: {other:?}")),
    };
    // Without maps only the paths from `starts` are wanted: the learner takes the first
    // wave's map over and makes none of the pictures' maps, and the second wave stops once
    // the starts are settled (`--whole-wave` keeps the whole D). With maps, the first wave's
    // maps are freed before the second wave, the largest stage.
    let (plan, learned_maps, t_learn, t_second) = if args.no_maps {
        let (map, t_learn) = timed(|| planner::learn_map_only(&task, env, &mut on_stage))?;
        progress.stage("second wave (from the goal)");
        let until: &[Vec<f64>] = if args.whole_wave { &[] } else { &starts };
        let (plan, t) = timed(|| planner::Plan::from_learned(&task.space, map, &goal, until))?;
        (plan, None, t_learn, t)
    } else {
        let (mut learned, t_learn) = timed(|| planner::learn_only(&task, &env, &mut on_stage))?;
        progress.stage("second wave (from the goal)");
        drop(env);
        let (plan, t) = timed(|| planner::Plan::take_learned(&task.space, &mut learned, &goal))?;
        (plan, Some(learned), t_learn, t)
    };
    let mut paths = Vec::with_capacity(starts.len());
    let mut times = Vec::with_capacity(starts.len());
    let mut escapes = Vec::with_capacity(starts.len());
    for (k, s) in starts.iter().enumerate() {
        progress.stage(&format!("gradient descent {}/{}", k + 1, starts.len()));
        let ((p, escape), t) = timed(|| planner::margin::path_from(&task, &plan, s))?;
        escapes.push(escape);
        paths.push(p);
        times.push(t);
    }
    if !args.no_maps {
        progress.stage("pictures");
    }
    let streamlines = if args.no_maps {
        Vec::new()
    } else {
        plan.streamlines(STREAMLINES_PER_AXIS, &task.path)
    };
    let written = write_outputs(
        &args.out,
        &Outputs {
            plan: &plan,
            learned: learned_maps.as_ref(),
            demos: &task.demonstrations,
            paths: &paths,
            streamlines: &streamlines,
            inputs: &task.inputs,
            maps: !args.no_maps,
        },
    )?;
    progress.finish();

    print_task(&task);
    if let Some(l) = &task.learning {
        println!(
            "learning  {} ({} demonstrations, method {:?}, aoi {} {u}, sat {}, smoothing {} {u}, connect {:?})",
            ms(t_learn),
            task.demonstrations.len(),
            l.method,
            l.aoi,
            l.sat,
            l.smoothing,
            l.connect,
            u = task.space.unit()
        );
        if l.forget < 1.0 {
            let weights = l.weights(task.demonstrations.len());
            println!("forget    {} (weights, oldest first):", l.forget);
            for (d, w) in task.demonstrations.iter().zip(weights) {
                let forgotten = if w < planner::task::FORGOTTEN {
                    "  (forgotten)"
                } else {
                    ""
                };
                println!("  {w:.4}  {}{forgotten}", d.file.display());
            }
        }
    }
    println!("first wave    {}", ms(t_first));
    println!("second wave   {}", ms(t_second));
    for (k, (p, t)) in paths.iter().zip(&times).enumerate() {
        if let Some(Some(e)) = escapes.get(k) {
            print_escape(e, &task);
        }
        let name = path_file_name(k, paths.len());
        print_path(name.trim_end_matches(".csv"), p, &task, *t);
    }
    print_written(&written);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learn_writes_one_path_per_start_and_the_learning_pictures() {
        let dir = tempfile::tempdir().unwrap();
        let task = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks/fig10.toml");
        run(Args {
            task,
            start: vec!["0.10,0.30".to_string(), "0.05,0.45".to_string()],
            out: dir.path().to_path_buf(),
            allow_outside_task: false,
            no_maps: false,
            whole_wave: false,
        })
        .unwrap();
        for f in [
            "path-1.csv",
            "path-2.csv",
            "W.npy",
            "D.npy",
            "W.png",
            "D.png",
            "Wp.png",
            "Wp-dilated.png",
        ] {
            assert!(dir.path().join(f).is_file(), "{f} missing");
        }
        assert!(!dir.path().join("path.csv").exists());
    }

    #[test]
    fn learn_with_no_maps_writes_the_paths_alone() {
        let dir = tempfile::tempdir().unwrap();
        let task = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks/fig10.toml");
        run(Args {
            task,
            start: vec!["0.10,0.30".to_string(), "0.05,0.45".to_string()],
            out: dir.path().to_path_buf(),
            allow_outside_task: false,
            no_maps: true,
            whole_wave: false,
        })
        .unwrap();
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["path-1.csv", "path-2.csv"]);
    }

    #[test]
    fn stopping_the_wave_at_the_starts_keeps_the_paths() {
        // Both learners: the paper's isotropic W (block solver) and the flow metric. One
        // thread, so that the two runs round alike.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let tasks = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/tasks");
        for (name, start) in [
            ("fig10.toml", "0.10,0.30"),
            ("box3d.toml", "0.05,0.30,0.10"),
        ] {
            let paths = |whole_wave: bool| {
                let dir = tempfile::tempdir().unwrap();
                pool.install(|| {
                    run(Args {
                        task: tasks.join(name),
                        start: vec![start.to_string()],
                        out: dir.path().to_path_buf(),
                        allow_outside_task: false,
                        no_maps: true,
                        whole_wave,
                    })
                })
                .unwrap();
                std::fs::read_to_string(dir.path().join("path.csv")).unwrap()
            };
            let early = paths(false);
            assert!(early.lines().count() > 20, "{name}: {early}");
            assert_eq!(early, paths(true), "{name}");
        }
    }
}
