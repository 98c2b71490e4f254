//! Bad files met as a careless or hostile user would (issue 18): absurd parameters,
//! decompression bombs, files that are not files, paths out of the task's folder, outputs
//! over inputs or special files, half-written output folders, starts in the robot-radius
//! margin. Each case names the class it covers; none may panic, hang or grow without bound.

// Tests fail by panicking.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use planner::output::{Outputs, write_outputs, write_outputs_with};
use planner::task::Containment;
use planner::{Environment, PlanError, Task};

/// A task folder in a temporary directory: `task.toml` with `body` after a 2-D space of
/// 100 x 100 cells over [0, 1]², and a good demonstration `demo.csv`.
struct Folder {
    dir: tempfile::TempDir,
}

impl Folder {
    fn new() -> Folder {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("task")).unwrap();
        let f = Folder { dir };
        f.write("task/demo.csv", "t,x,y\n0,0.2,0.2\n1,0.5,0.5\n2,0.8,0.8\n");
        f
    }
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).unwrap();
        p
    }
    fn task(&self, body: &str) -> PathBuf {
        self.write(
            "task/task.toml",
            &format!(
                "goal = [0.8, 0.8]\n[space]\ncolumns = [\"x\", \"y\"]\nlower = [0, 0]\nupper = [1, 1]\ncell = 0.01\n{body}"
            ),
        )
    }
    fn learning(&self, demo: &str, extra: &str) -> PathBuf {
        self.task(&format!(
            "[learning]\naoi = 0.05\n{extra}demonstrations = [\"{demo}\"]\n"
        ))
    }
}

/// The message of loading `task` (with `containment`), or `ok`.
fn load(task: &Path, containment: Containment) -> String {
    match Task::load_with(task, containment) {
        Ok(_) => "ok".to_string(),
        Err(e) => e.to_string(),
    }
}

fn contains(got: &str, want: &str) {
    assert!(got.contains(want), "`{got}` lacks `{want}`");
}

// Class 1: absurd smoothing is refused before anything is allocated, naming file, line and
// key; the kernel itself is cut at the grid (see `filter::tests`).
#[test]
fn absurd_smoothing_is_refused_with_its_key() {
    let f = Folder::new();
    for (sigma, shown) in [("1e300", "1e300"), ("1e9", "1e9"), ("1e5", "100000")] {
        let task = f.learning("demo.csv", &format!("smoothing = {sigma}\n"));
        let got = load(&task, Containment::Inside);
        assert_eq!(
            got,
            format!(
                "{}:9: learning.smoothing: must be at most 1 (the space's largest extent), got {shown}",
                task.display()
            )
        );
    }
    // The largest accepted sigma learns in bounded time and memory.
    let task = f.learning("demo.csv", "smoothing = 1\n");
    let task = Task::load(&task).unwrap();
    let env = Environment::from_task(&task).unwrap();
    planner::learn_task(&task, &env, &mut |_| {}).unwrap();
}

/// A gray PNG of `w` x `h` white pixels (compresses to almost nothing).
fn blank_png(path: &Path, w: u32, h: u32) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().unwrap();
    let mut stream = writer.stream_writer().unwrap();
    let row = vec![255u8; w as usize];
    for _ in 0..h {
        std::io::Write::write_all(&mut stream, &row).unwrap();
    }
    stream.finish().unwrap();
}

// Class 2: a picture over the grid's pixel budget is refused from its header.
#[test]
fn a_decompression_bomb_is_refused_from_its_header() {
    let f = Folder::new();
    blank_png(&f.path("task/bomb.png"), 3000, 3000);
    let task = f.task("[[obstacles.image]]\nfile = \"bomb.png\"\n");
    let got = load(&task, Containment::Inside);
    assert_eq!(
        got,
        format!(
            "{}:8: obstacles.image[0].file: 3000 x 3000 pixels is more than the 4194304 this grid allows (a picture needs at most a few pixels per cell)",
            task.display()
        )
    );
    blank_png(&f.path("task/fine.png"), 400, 400);
    let task = f.task("[[obstacles.image]]\nfile = \"fine.png\"\n");
    assert_eq!(load(&task, Containment::Inside), "ok");
}

// Class 3: inputs must be regular files; a FIFO or a device is refused at once.
#[test]
fn fifos_and_devices_are_refused_without_reading() {
    let f = Folder::new();
    let fifo = f.path("task/pipe.csv");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let task = f.learning("pipe.csv", "");
    // Opening a FIFO would block until a writer comes: this must return at once.
    let got = load(&task, Containment::Inside);
    assert_eq!(
        got,
        format!(
            "{}:9: learning.demonstrations[0]: {} is a FIFO (named pipe), not a regular file",
            task.display(),
            f.path("task/pipe.csv").display()
        )
    );
    let task = f.learning("/dev/zero", "");
    contains(
        &load(&task, Containment::Anywhere),
        "/dev/zero is a character device, not a regular file",
    );
    // The task file itself too, and a folder.
    contains(
        &load(Path::new("/dev/zero"), Containment::Inside),
        "/dev/zero is a character device, not a regular file",
    );
    assert_eq!(
        load(&f.path("task"), Containment::Inside),
        format!(
            "{} is a directory, not a regular file",
            f.path("task").display()
        )
    );
}

// Class 3: a demonstration is streamed; its bound is checked on the metadata.
#[test]
fn a_long_demonstration_is_streamed_row_by_row() {
    let f = Folder::new();
    let mut text = String::from("t,x,y\n");
    for i in 0..200_000 {
        text.push_str(&format!("{i},0.5,0.5\n"));
    }
    f.write("task/long.csv", &text);
    let task = Task::load(&f.learning("long.csv", "")).unwrap();
    assert_eq!(task.demonstrations[0].len(), 200_000);
    assert_eq!(task.demonstrations[0].line(199_999), 200_001);
}

// Class 6: paths in a task stay inside its folder unless the user allows otherwise, and a
// foreign file's text is never echoed beyond a short excerpt.
#[test]
fn task_paths_stay_inside_the_task_folder() {
    let f = Folder::new();
    f.write("outside.csv", "t,x,y\n0,0.2,0.2\n");
    std::os::unix::fs::symlink(f.path("outside.csv"), f.path("task/link.csv")).unwrap();
    for name in [
        "../outside.csv",
        "../../../../../../../../etc/passwd",
        "/etc/shadow",
        "/etc/passwd",
        "link.csv",
    ] {
        let task = f.learning(name, "");
        let got = load(&task, Containment::Inside);
        contains(&got, "lies outside the task's folder");
        contains(&got, "--allow-outside-task");
        contains(&got, "learning.demonstrations[0]");
        assert!(!got.contains("root:"), "{got}");
    }
    let task = f.learning("../outside.csv", "");
    assert_eq!(load(&task, Containment::Anywhere), "ok");
    // Images too.
    blank_png(&f.path("out.png"), 10, 10);
    let task = f.task("[[obstacles.image]]\nfile = \"../out.png\"\n");
    contains(
        &load(&task, Containment::Inside),
        "lies outside the task's folder",
    );
    // Allowed, a foreign file's header is quoted as a short printable excerpt only.
    let secret = format!("root:$6$secret\x1b[2J{}\n", "x".repeat(200));
    f.write("secret", &secret);
    let task = f.learning("../secret", "");
    let got = load(&task, Containment::Anywhere);
    contains(
        &got,
        "the header has no column `t` (it has: root:$6$secret\\u{1b}[2J",
    );
    assert!(got.len() < 300, "{got}");
    assert!(!got.contains('\x1b'), "{got}");
}

/// A learned plan of the folder's task, for the output tests.
fn learned(f: &Folder) -> (Task, planner::Learned, planner::Plan) {
    let task = Task::load(&f.learning("demo.csv", "")).unwrap();
    let env = Environment::from_task(&task).unwrap();
    let (learned, plan) = planner::learn_task(&task, &env, &mut |_| {}).unwrap();
    (task, learned, plan)
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

// Class 4: an output is never written over an input or over anything but a regular file.
#[test]
fn outputs_never_replace_inputs_or_special_files() {
    let f = Folder::new();
    // The demonstration is called path.csv and the output folder is its folder.
    let demo = "t,x,y\n0,0.2,0.2\n1,0.5,0.5\n2,0.8,0.8\n";
    f.write("task/path.csv", demo);
    let task = Task::load(&f.learning("path.csv", "")).unwrap();
    let env = Environment::from_task(&task).unwrap();
    let (learned, plan) = planner::learn_task(&task, &env, &mut |_| {}).unwrap();
    let path = plan.path_from(&[0.2, 0.2], &task.path).unwrap();
    let outputs = |inputs| Outputs {
        plan: &plan,
        learned: Some(&learned),
        demos: &task.demonstrations,
        paths: std::slice::from_ref(&path),
        streamlines: &[],
        inputs,
        maps: true,
    };
    let before = listing(&f.path("task"));
    let err = write_outputs(&f.path("task"), &outputs(&task.inputs)).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "{} is also an input of this run: writing it would destroy the input",
            f.path("task/path.csv").display()
        )
    );
    assert_eq!(
        std::fs::read_to_string(f.path("task/path.csv")).unwrap(),
        demo
    );
    assert_eq!(listing(&f.path("task")), before);

    // A symbolic link, a folder, a FIFO where an output goes: refused, by kind.
    let out = f.path("out");
    std::fs::create_dir(&out).unwrap();
    std::os::unix::fs::symlink(f.path("task/demo.csv"), out.join("W.npy")).unwrap();
    let err = write_outputs(&out, &outputs(&[])).unwrap_err();
    contains(
        &err.to_string(),
        "W.npy is a symbolic link: only a regular file is replaced",
    );
    std::fs::remove_file(out.join("W.npy")).unwrap();
    std::fs::create_dir(out.join("D.png")).unwrap();
    let err = write_outputs(&out, &outputs(&[])).unwrap_err();
    contains(
        &err.to_string(),
        "D.png is a directory: only a regular file is replaced",
    );
    assert_eq!(listing(&out), ["D.png"]);
    // An output folder that is a file.
    let err = write_outputs(&f.path("task/demo.csv"), &outputs(&[])).unwrap_err();
    contains(&err.to_string(), "demo.csv is a regular file, not a folder");
}

// Class 5: a run's outputs appear together or not at all.
#[test]
fn a_failed_write_leaves_the_previous_outputs_whole() {
    let f = Folder::new();
    let (task, learned, plan) = learned(&f);
    let path = plan.path_from(&[0.2, 0.2], &task.path).unwrap();
    let out = f.path("out");
    let outputs = Outputs {
        plan: &plan,
        learned: Some(&learned),
        demos: &task.demonstrations,
        paths: std::slice::from_ref(&path),
        streamlines: &[],
        inputs: &task.inputs,
        maps: true,
    };
    let written = write_outputs(&out, &outputs).unwrap();
    assert_eq!(written.len(), 7);
    let old: Vec<Vec<u8>> = written.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let names = listing(&out);
    // Mark the old run so a replaced file shows.
    std::fs::write(out.join("path.csv"), "old run\n").unwrap();
    let err = write_outputs_with(&out, &outputs, &mut |file| {
        if file.ends_with("D.png") {
            Err(std::io::Error::other("no space left on device"))
        } else {
            Ok(())
        }
    })
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "cannot write {}: no space left on device",
            out.join("D.png").display()
        )
    );
    assert_eq!(listing(&out), names, "a temporary file was left behind");
    assert_eq!(
        std::fs::read_to_string(out.join("path.csv")).unwrap(),
        "old run\n"
    );
    for (p, bytes) in written.iter().zip(&old).skip(1) {
        assert_eq!(&std::fs::read(p).unwrap(), bytes, "{} changed", p.display());
    }
}

// Issue 18, class 7: a start in the robot-radius margin but free leaves the margin along
// the first wave's gradient; a start in the obstacle itself names it.
#[test]
fn a_start_in_the_margin_leaves_it_and_one_in_an_obstacle_is_named() {
    let f = Folder::new();
    let task = f.task(
        "[robot]\nradius = 0.05\n[[obstacles.box]]\nlower = [0.4, 0.4]\nupper = [0.6, 0.6]\n",
    );
    let task = Task::load(&task).unwrap();
    let env = Environment::from_task(&task).unwrap();
    let plan = planner::plan_task(&task, &env).unwrap();
    // 0.02 from the wall x = 1 and 0.03 from the box: both inside the 0.05 margin.
    for start in [[0.98, 0.2], [0.37, 0.5], [0.2, 0.01]] {
        assert!(matches!(
            plan.path_from(&start, &task.path),
            Err(PlanError::StartBlocked { .. })
        ));
        let (path, escape) = planner::margin::path_from(&task, &plan, &start).unwrap();
        let escape = escape.unwrap();
        assert!(escape.clearance < 0.05, "{escape:?}");
        assert_eq!(path.first().unwrap(), &start[..]);
        let end = path.last().unwrap();
        assert!(
            planner::path::distance(end, &[0.8, 0.8]) <= 0.011,
            "{end:?}"
        );
        assert!(
            path.values().windows(2).all(|w| w[1] < w[0]),
            "D must decrease along the path from {start:?}: {:?}",
            &path.values()[..path.values().len().min(12)]
        );
    }
    let err = planner::margin::path_from(&task, &plan, &[0.5, 0.45]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "start [0.5, 0.45] lies inside obstacles.box[0]"
    );
    // A free start is untouched.
    let (_, escape) = planner::margin::path_from(&task, &plan, &[0.2, 0.2]).unwrap();
    assert!(escape.is_none());
}
