//! Task files and demonstration CSVs: every shipped task parses and learns, the committed
//! demonstrations are what the generator makes, and every broken input in `tests/data/`
//! gives the expected message (file, line, field, problem).

// Tests fail by panicking.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use planner::{Environment, PlanError, Space, Task};

#[path = "support/demos.rs"]
mod demos;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Loads `tests/data/<name>` (and plans / learns from it when it parses) and compares the
/// first error's message with `expected`.
fn check(name: &str, expected: &str) {
    let path = PathBuf::from("tests/data").join(name);
    let got = match Task::load(&path) {
        Err(e) => e.to_string(),
        Ok(task) => match run(&task) {
            Err(e) => e.to_string(),
            Ok(()) => "ok".to_string(),
        },
    };
    if got != expected {
        eprintln!("MISMATCH {name}\n  got:      {got:?}\n  expected: {expected:?}");
        FAILED.store(true, std::sync::atomic::Ordering::SeqCst);
    }
}

static FAILED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// What `marcha plan` / `marcha learn` would do after loading.
fn run(task: &Task) -> Result<(), PlanError> {
    let env = Environment::from_task(task)?;
    if task.learning.is_some() {
        planner::learn_task(task, &env, &mut |_| {})?;
    } else {
        planner::plan_task(task, &env)?;
    }
    Ok(())
}

#[test]
fn broken_task_files_name_file_line_and_field() {
    check(
        "unknown-key.toml",
        "tests/data/unknown-key.toml:8: learning.aio: unknown field `aio`, expected one of `aoi`, `sat`, `smoothing`, `connect`, `method`, `across`, `forget`, `demonstrations`",
    );
    check(
        "aoi-negative.toml",
        "tests/data/aoi-negative.toml:8: learning.aoi: must be > 0, got -1",
    );
    check(
        "sat-range.toml",
        "tests/data/sat-range.toml:9: learning.sat: must be in (0, 1], got 1.5",
    );
    check(
        "forget-range.toml",
        "tests/data/forget-range.toml:9: learning.forget: must be in (0, 1], got 0",
    );
    check(
        "forget-paper.toml",
        "tests/data/forget-paper.toml:10: learning.forget: forgetting needs method = \"flow\": the paper's map merges the demonstrations into one region and has no weight per demonstration",
    );
    check(
        "goal-length.toml",
        "tests/data/goal-length.toml:1: goal: expected 2 values (one per axis of the space), got 3",
    );
    check(
        "goal-outside.toml",
        "tests/data/goal-outside.toml:1: goal: 1.5 on axis 1 (z) lies outside the space's bounds [0, 1]",
    );
    check(
        "column-unknown.toml",
        "tests/data/column-unknown.toml:2: space.columns: axis 1 (w): unknown column; expected x, y, z or q1..q9",
    );
    check(
        "column-mixed.toml",
        "tests/data/column-mixed.toml:2: space.columns: axis 1 (q1) is in rad but axis 0 is in m; a space is either Cartesian (x, y, z) or joint (q1..q9)",
    );
    check(
        "bounds-empty.toml",
        "tests/data/bounds-empty.toml:3: space.lower: axis 1: lower bound 0 must be below upper bound -1",
    );
    check(
        "cell-length.toml",
        "tests/data/cell-length.toml:5: space.cell: expected 1 or 2 values (one for every axis, or one per axis), got 3",
    );
    check(
        "upper-infinite.toml",
        "tests/data/upper-infinite.toml:4: space.upper: axis 1: upper bound inf is not finite",
    );
    check(
        "lower-nan.toml",
        "tests/data/lower-nan.toml:3: space.lower: axis 0: lower bound NaN is not finite",
    );
    check(
        "cell-type.toml",
        "tests/data/cell-type.toml:5: space.cell: invalid type: string \"fine\", expected a number or an array of numbers (one per axis)",
    );
    check(
        "too-many-cells.toml",
        "tests/data/too-many-cells.toml:5: space.cell: the grid would have 10000000000 cells (shape [100000, 100000]); at most 33554432 fit: use larger cells",
    );
    check(
        "syntax.toml",
        "tests/data/syntax.toml:7: unclosed table, expected `]`",
    );
    check(
        "space-missing.toml",
        "tests/data/space-missing.toml:1: missing field `space`",
    );
    check(
        "box-inverted.toml",
        "tests/data/box-inverted.toml:13: obstacles.box[1].upper: lower bound 0.6 of axis 0 is not below upper bound 0.5",
    );
    check(
        "sphere-radius.toml",
        "tests/data/sphere-radius.toml:9: obstacles.sphere[0].radius: must be > 0, got 0",
    );
    check(
        "radius-negative.toml",
        "tests/data/radius-negative.toml:8: robot.radius: must be >= 0, got -0.1",
    );
    check(
        "connect-unknown.toml",
        "tests/data/connect-unknown.toml:9: learning.connect: unknown variant `bezier`, expected `fm2` or `straight`",
    );
    check(
        "csv-missing-file.toml",
        "tests/data/csv-missing-file.toml:11: learning.demonstrations[1]: cannot read tests/data/csv/nope.csv: No such file or directory (os error 2)",
    );
    check(
        "image-not-png.toml",
        "tests/data/image-not-png.toml:8: obstacles.image[0].file: not a valid PNG: Invalid PNG signature.",
    );
    check(
        "image-3d.toml",
        "tests/data/image-3d.toml:8: obstacles.image[0].file: an occupancy image needs a 2-D space, this one has 3 axes",
    );
    check(
        "goal-in-obstacle.toml",
        "tests/data/goal-in-obstacle.toml:1: goal: [0.5, 0.5] lies inside an obstacle (obstacles are enlarged by robot.radius = 0)",
    );
    check(
        "demo-in-obstacle.toml",
        "tests/data/csv/through-obstacle.csv:4: x,z: [0.5, 0.5] lies inside an obstacle (obstacles are enlarged by robot.radius = 0)",
    );
    check(
        "orientation-unknown.toml",
        "tests/data/orientation-unknown.toml:8: replay.orientation: unknown variant `follow`, expected `hold` or `demonstrated`",
    );
    check(
        "orientation-joint.toml",
        "tests/data/orientation-joint.toml:9: replay.orientation: \"demonstrated\" needs a tool-position task (space.columns of x, y, z), and column `q1` is a joint: a joint-space task plans every joint it moves; use \"hold\" (the default)",
    );
    check(
        "orientation-no-columns.toml",
        "tests/data/csv/good.csv:1: ow: the header has no column `ow` (it has: t,q1,x,y,z); replay.orientation = \"demonstrated\" needs the tool's orientation ow,ox,oy,oz in every demonstration",
    );
    check(
        "orientation-no-demos.toml",
        "tests/data/orientation-no-demos.toml:13: replay.orientation: \"demonstrated\" needs learning.demonstrations to take the orientation from",
    );
    check(
        "no-demos.toml",
        "tests/data/no-demos.toml:7: learning: no demonstrations to learn from",
    );
    check(
        "no-goal.toml",
        "tests/data/no-goal.toml:1: goal: no goal: give `goal` or at least one demonstration (whose last points it averages)",
    );
    assert!(
        !FAILED.load(std::sync::atomic::Ordering::SeqCst),
        "see the mismatches above"
    );
}

/// Reads `tests/data/csv/<name>` on the 2-D x, z unit square.
fn check_csv(name: &str, expected: &str) {
    let space = Space::new(
        &["x".to_string(), "z".to_string()],
        &[0.0, 0.0],
        &[1.0, 1.0],
        &[0.05],
    )
    .unwrap();
    let path = PathBuf::from("tests/data/csv").join(name);
    let got = match planner::Demonstration::read(&path, &space) {
        Ok(d) => format!("ok: {} samples", d.len()),
        Err(e) => e.to_string(),
    };
    assert_eq!(got, expected, "for {name}");
}

#[test]
fn broken_demonstrations_name_file_line_and_column() {
    check_csv("good.csv", "ok: 3 samples");
    check_csv(
        "not-number.csv",
        "tests/data/csv/not-number.csv:3: z: not a number: \"abc\"",
    );
    check_csv(
        "field-count.csv",
        "tests/data/csv/field-count.csv:3: expected 3 fields like the header, got 2",
    );
    check_csv(
        "time-repeated.csv",
        "tests/data/csv/time-repeated.csv:4: t: time must increase: 0.1 s after 0.1 s",
    );
    check_csv(
        "nan.csv",
        "tests/data/csv/nan.csv:3: x: must be finite, got NaN",
    );
    check_csv(
        "column-missing.csv",
        "tests/data/csv/column-missing.csv:1: z: the header has no column `z` (it has: t,x,y)",
    );
    check_csv(
        "t-missing.csv",
        "tests/data/csv/t-missing.csv:1: t: the header has no column `t` (it has: time,x,z)",
    );
    check_csv(
        "outside.csv",
        "tests/data/csv/outside.csv:3: z: 1.2 on axis 1 (z) lies outside the space's bounds [0, 1]",
    );
    check_csv(
        "empty.csv",
        "tests/data/csv/empty.csv:1: the file has a header but no samples",
    );
    check_csv("oriented.csv", "ok: 3 samples");
    check_csv(
        "orientation-norm.csv",
        "tests/data/csv/orientation-norm.csv:3: ow,ox,oy,oz: the orientation quaternion has norm 0.9539, not 1 (within 0.001): not a rotation",
    );
    check_csv(
        "duplicate.csv",
        "tests/data/csv/duplicate.csv:1: x: column `x` appears twice in the header",
    );
}

fn shipped_tasks() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(repo().join("config/tasks"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_shipped_task_parses_and_plans() {
    let tasks = shipped_tasks();
    let names: Vec<String> = tasks
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for expected in [
        "default.toml",
        "fig7-aoi10.toml",
        "fig7-aoi30.toml",
        "fig10.toml",
        "box3d.toml",
        "joint4.toml",
        "turn.toml",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} missing: {names:?}"
        );
    }
    for path in &tasks {
        let task = Task::load(path).unwrap_or_else(|e| panic!("{e}"));
        let env = Environment::from_task(&task).unwrap();
        let plan = planner::plan_task(&task, &env).unwrap_or_else(|e| panic!("{e}"));
        assert!(plan.d().data().iter().any(|d| d.is_finite() && *d > 0.0));
        if !task.demonstrations.is_empty() {
            let (_, learned) = planner::learn_task(&task, &env, &mut |_| {})
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let start = task.demonstrations[0].first();
            let p = learned.path_from(start, &task.path).unwrap();
            assert_eq!(p.last().unwrap(), learned.goal());
        }
    }
}

#[test]
fn committed_demonstrations_are_the_generated_ones() {
    let dir = repo().join("config/tasks/demos");
    for (name, text) in demos::all() {
        let committed = std::fs::read_to_string(dir.join(name)).unwrap();
        assert!(
            committed == text,
            "{name} differs from what `cargo run -p planner --example make_demos` writes"
        );
    }
}

#[test]
fn occupancy_images_are_read_and_thresholded() {
    let dir = tempfile::tempdir().unwrap();
    // 4 x 2 gray picture: black, dark, light, white on both rows.
    let png = dir.path().join("map.png");
    {
        let f = std::fs::File::create(&png).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), 4, 2);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&[0, 100, 200, 255, 0, 100, 200, 255])
            .unwrap();
    }
    let text = "[space]\ncolumns = [\"x\", \"y\"]\nlower = [0.0, 0.0]\nupper = [4.0, 2.0]\ncell = 1.0\nwalls = false\n\n[[obstacles.image]]\nfile = \"map.png\"\nthreshold = 150\n";
    let task = Task::parse(text, Path::new("t.toml"), dir.path()).unwrap();
    let env = Environment::from_task(&task).unwrap();
    let b = env.blocked();
    let blocked: Vec<bool> = (0..4).map(|i| *b.get(&[i, 0]).unwrap()).collect();
    assert_eq!(blocked, vec![true, true, false, false]);
}
