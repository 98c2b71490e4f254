//! The table of bad inputs (issue 18): every key of a task file, every column of a
//! demonstration, every kind of file where one is read or written, and `.npy` files that lie,
//! each run through the shipped binary as a careless or hostile user would. Every case must
//! end within its time limit and its memory bound (no hang, no runaway allocation), never
//! panic or abort, fail with exit 1 and one message that names the file, line and key (or
//! the flag) once, and leave every input and special file as it was. Cases that are valid
//! say so (`OK`): they must succeed.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)] // test helpers

use std::path::{Path, PathBuf};
use std::process::Command;

/// Address space a bad-input run may use (`prlimit --as`): the 100 x 100 grids below need a
/// few tens of MB; the failures of issue 18 took 475 MB to 1.6 GB or aborted.
const MEMORY: u64 = 1 << 30;
/// Seconds a run may take (`timeout`): a FIFO opened for reading would hang for ever.
const SECONDS: u32 = 60;

/// What a case must print: `OK` for a valid input (exit 0), or text the error must hold.
const OK: &str = "";
/// In a wanted message, separates the location (which the message must start with, after
/// `marcha: error: `) from the problem (which must follow it somewhere).
const PROBLEM: &str = "\u{1}";

/// The task of every case: 100 x 100 cells over [0, 1]², every section present, so each
/// key can be broken on its own line.
const TASK: &str = r#"goal = [0.8, 0.8]

[space]
columns = ["x", "y"]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
cell = 0.01

[robot]
radius = 0.02

[[obstacles.box]]
lower = [0.4, 0.4]
upper = [0.6, 0.6]

[[obstacles.sphere]]
centre = [0.2, 0.7]
radius = 0.05

[[obstacles.image]]
file = "map.png"
threshold = 128

[fm2]
sat = 1.0

[learning]
aoi = 0.05
sat = 0.5
smoothing = 0.0
connect = "fm2"
demonstrations = ["demo.csv"]

[path]
step = 0.005
tolerance = 0.01

[replay]
approach = "nearest-free"
orientation = "hold"
"#;

const DEMO: &str = "t,x,y\n0,0.1,0.1\n1,0.3,0.2\n2,0.8,0.3\n3,0.8,0.8\n";

/// One run: the files of the task folder (as changed by the case), the arguments, and what
/// must come out.
struct Case {
    name: String,
    task: String,
    demo: Vec<u8>,
    args: Vec<String>,
    want: String,
}

fn marcha() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_marcha"))
}

/// A white 20 x 20 PNG with a black square (an obstacle in the lower right).
fn map_png() -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, 20, 20);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        let mut px = vec![255u8; 400];
        for r in 15..18 {
            for c in 15..18 {
                px[r * 20 + c] = 0;
            }
        }
        w.write_image_data(&px).unwrap();
    }
    out
}

/// The 1-based line of `TASK` (as changed) that holds `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.trim() == needle)
        .map_or(0, |i| i + 1)
}

fn learn_args() -> Vec<String> {
    ["learn", "task.toml", "--start", "0.1,0.2", "--out", "out"]
        .map(String::from)
        .to_vec()
}

/// Task-key cases: `line` (a whole line of `TASK`) replaced by `key = value` for each bad
/// value; the error must name `task.toml:<line>: <field>`.
fn key_cases(cases: &mut Vec<Case>, line: &str, field: &str, values: &[(&str, &str)]) {
    assert!(TASK.contains(line), "{line}");
    let key = line.split(" = ").next().unwrap();
    for (value, want) in values {
        let changed = format!("{key} = {value}");
        let task = TASK.replacen(line, &changed, 1);
        let at = line_of(&task, &changed);
        // The location first, then the problem (which may follow a quoted value).
        let want = if want.is_empty() {
            OK.to_string()
        } else {
            format!("task.toml:{at}: {field}: {PROBLEM}{want}")
        };
        cases.push(Case {
            name: format!("{field} = {value}"),
            task,
            demo: DEMO.as_bytes().to_vec(),
            args: learn_args(),
            want,
        });
    }
}

/// The bad values every positive number gets, and what they must say.
const POSITIVE: &[(&str, &str)] = &[
    ("-1", "must be > 0, got -1"),
    ("0", "must be > 0, got 0"),
    ("nan", "must be > 0, got NaN"),
    ("inf", "must be > 0, got inf"),
    ("-inf", "must be > 0, got -inf"),
    ("\"0.1\"", "invalid type"),
    ("true", "invalid type"),
    ("[0.1]", "invalid type"),
];

/// The bad values every point gets.
const POINT: &[(&str, &str)] = &[
    ("[]", "expected 2 values"),
    ("[0.5]", "expected 2 values"),
    ("[0.5, 0.5, 0.5]", "expected 2 values"),
    ("[nan, 0.5]", "NaN"),
    ("[inf, 0.5]", "inf"),
    ("[\"a\", 0.5]", "invalid type"),
    ("0.5", "invalid type"),
];

fn task_cases(cases: &mut Vec<Case>) {
    let mut goal = POINT.to_vec();
    goal.extend([
        ("[2.0, 0.5]", "lies outside the space's bounds [0, 1]"),
        ("[1e300, 0.5]", "1e300 on axis 0 (x) lies outside"),
        ("[0.5, 0.5]", "lies inside an obstacle"),
        ("[0.41, 0.5]", "lies inside an obstacle"),
    ]);
    key_cases(cases, "goal = [0.8, 0.8]", "goal", &goal);
    key_cases(
        cases,
        "columns = [\"x\", \"y\"]",
        "space.columns",
        &[
            ("[]", "1 to"),
            ("[\"x\", \"q1\"]", "a space is either Cartesian"),
            ("[\"x\", \"x\"]", "twice"),
            ("[\"w\", \"y\"]", "w"),
            (
                "[\"x\", \"y\", \"z\", \"q1\", \"q2\", \"q3\", \"q4\"]",
                "1 to",
            ),
            ("\"x\"", "invalid type"),
            ("[1, 2]", "invalid type"),
        ],
    );
    let mut bounds = POINT.to_vec();
    bounds.extend([(
        "[1e300, 0.0]",
        "lower bound 1e300 must be below upper bound 1",
    )]);
    key_cases(cases, "lower = [0.0, 0.0]", "space.lower", &bounds);
    key_cases(
        cases,
        "upper = [1.0, 1.0]",
        "space.upper",
        &[
            ("[nan, 1.0]", "upper bound NaN is not finite"),
            ("[1.0]", "expected 2 values"),
        ],
    );
    // `[0.1]` is a valid cell (one size for every axis).
    let mut cell: Vec<_> = POSITIVE
        .iter()
        .filter(|(v, _)| *v != "[0.1]")
        .copied()
        .collect();
    cell.extend([
        (
            "1e-300",
            "the grid would have inf cells (shape [1e300, 1e300])",
        ),
        ("0.00001", "the grid would have 10000000000 cells"),
        ("[0.01, 0.01, 0.01]", "expected 1 or 2 values"),
        ("[0.01, -1]", "must be > 0"),
    ]);
    key_cases(cases, "cell = 0.01", "space.cell", &cell);
    key_cases(
        cases,
        "radius = 0.02",
        "robot.radius",
        &[
            ("-1", "must be >= 0, got -1"),
            ("nan", "must be >= 0, got NaN"),
            ("inf", "must be >= 0, got inf"),
            ("0", OK),
            ("\"big\"", "invalid type"),
        ],
    );
    key_cases(
        cases,
        "lower = [0.4, 0.4]",
        "obstacles.box[0].lower",
        &[
            ("[0.4]", "expected 2 values"),
            ("[nan, 0.4]", "must be finite, got NaN"),
            ("\"a\"", "invalid type"),
        ],
    );
    key_cases(
        cases,
        "upper = [0.6, 0.6]",
        "obstacles.box[0].upper",
        &[
            ("[0.6]", "expected 2 values"),
            ("[inf, 0.6]", "must be finite, got inf"),
        ],
    );
    key_cases(
        cases,
        "centre = [0.2, 0.7]",
        "obstacles.sphere[0].centre",
        POINT,
    );
    key_cases(
        cases,
        "radius = 0.05",
        "obstacles.sphere[0].radius",
        POSITIVE,
    );
    key_cases(
        cases,
        "threshold = 128",
        "obstacles.image[0].threshold",
        &[
            ("0", "must be in 1..=255 (whole numbers), got 0"),
            ("256", "got 256"),
            ("-1", "got -1"),
            ("1.5", "got 1.5"),
            ("\"x\"", "invalid type"),
        ],
    );
    key_cases(
        cases,
        "file = \"map.png\"",
        "obstacles.image[0].file",
        &[
            ("\"missing.png\"", "No such file"),
            ("\"demo.csv\"", "not a valid PNG"),
            ("\"../map.png\"", "cannot read ../map.png: No such file"),
            ("\"/etc/passwd\"", "lies outside the task's folder"),
            ("\"/dev/zero\"", "lies outside the task's folder"),
            ("\".\"", "is a directory, not a regular file"),
            ("\"pipe\"", "is a FIFO (named pipe), not a regular file"),
            ("\"zero\"", "zero lies outside the task's folder"),
            (
                "\"bomb.png\"",
                "20000 x 20000 pixels is more than the 4194304",
            ),
            ("\"huge.bin\"", "is larger than 67108864 bytes"),
            ("\"cut.png\"", "cannot read cut.png: unexpected end of file"),
            ("1", "invalid type"),
        ],
    );
    let sat: &[(&str, &str)] = &[
        ("0", "(0, 1]"),
        ("-0.5", "(0, 1]"),
        ("1.5", "(0, 1]"),
        ("nan", "(0, 1]"),
        ("inf", "(0, 1]"),
        ("\"x\"", "invalid type"),
    ];
    key_cases(cases, "sat = 1.0", "fm2.sat", sat);
    key_cases(cases, "sat = 0.5", "learning.sat", sat);
    key_cases(cases, "aoi = 0.05", "learning.aoi", POSITIVE);
    key_cases(
        cases,
        "smoothing = 0.0",
        "learning.smoothing",
        &[
            ("-1", "must be >= 0, got -1"),
            ("nan", "must be >= 0, got NaN"),
            ("inf", "must be >= 0, got inf"),
            (
                "1e300",
                "must be at most 1 (the space's largest extent), got 1e300",
            ),
            ("1e9", "got 1e9"),
            ("100000", "got 100000"),
            ("1.0", OK),
            ("0.02", OK),
        ],
    );
    key_cases(
        cases,
        "connect = \"fm2\"",
        "learning.connect",
        &[
            ("\"curvy\"", "unknown variant"),
            ("1", "wanted string"),
            ("\"straight\"", OK),
        ],
    );
    key_cases(
        cases,
        "demonstrations = [\"demo.csv\"]",
        "learning.demonstrations[0]",
        &[
            ("[\"missing.csv\"]", "No such file"),
            (
                "[\"../../../../../../etc/passwd\"]",
                "lies outside the task's folder",
            ),
            ("[\"/etc/shadow\"]", "lies outside the task's folder"),
            ("[\"/dev/zero\"]", "lies outside the task's folder"),
            ("[\"out-link.csv\"]", "lies outside the task's folder"),
            ("[\"pipe\"]", "is a FIFO (named pipe), not a regular file"),
            ("[\"zero\"]", "zero lies outside the task's folder"),
            ("[\".\"]", "is a directory, not a regular file"),
            ("[\"huge.bin\"]", "is larger than 1073741824 bytes"),
        ],
    );
    key_cases(
        cases,
        "demonstrations = [\"demo.csv\"]",
        "learning.demonstrations",
        &[("\"demo.csv\"", "invalid type"), ("[1]", "invalid type")],
    );
    key_cases(cases, "step = 0.005", "path.step", POSITIVE);
    key_cases(cases, "tolerance = 0.01", "path.tolerance", POSITIVE);
    key_cases(
        cases,
        "approach = \"nearest-free\"",
        "replay.approach",
        &[
            ("\"closest\"", "unknown variant"),
            ("\"demonstration\"", OK),
        ],
    );
    key_cases(
        cases,
        "orientation = \"hold\"",
        "replay.orientation",
        &[
            ("\"turn\"", "expected `hold` or `demonstrated`"),
            ("1", "wanted string"),
            ("\"hold\"", OK),
        ],
    );

    // Whole-file mistakes.
    let whole: &[(&str, String, &str)] = &[
        (
            "duplicate key",
            TASK.replace("sat = 0.5\n", "sat = 0.5\nsat = 0.6\n"),
            "task.toml:30: learning.sat: duplicate key: given twice in its table",
        ),
        (
            "unknown key",
            TASK.replace("aoi = 0.05\n", "aoi = 0.05\naio = 1\n"),
            "task.toml:29: learning.aio: unknown field `aio`",
        ),
        (
            "syntax",
            TASK.replace("cell = 0.01", "cell = = 0.01"),
            "task.toml:7: ",
        ),
        ("empty", String::new(), "task.toml:1: missing field `space`"),
        (
            "binary",
            "\u{0}\u{1b}[2J\u{7f}".repeat(100),
            "task.toml:1: ",
        ),
        (
            "1e400",
            TASK.replace("aoi = 0.05", "aoi = 1e400"),
            "task.toml:28: learning.aoi: floating-point number overflowed",
        ),
    ];
    for (name, task, want) in whole {
        cases.push(Case {
            name: (*name).to_string(),
            task: task.clone(),
            demo: DEMO.as_bytes().to_vec(),
            args: learn_args(),
            want: (*want).to_string(),
        });
    }
}

/// Demonstration cases: the CSV replaced; the error must name `demo.csv:<line>: <column>`.
fn demo_cases(cases: &mut Vec<Case>) {
    // A task that follows the demonstrated orientation needs the four columns.
    let demonstrated = TASK.replace("orientation = \"hold\"", "orientation = \"demonstrated\"");
    for (name, demo, want) in [
        (
            "without orientation",
            DEMO.as_bytes(),
            "demo.csv:1: ow: the header has no column `ow` (it has: t,x,y)",
        ),
        (
            "with orientation",
            b"t,x,y,ow,ox,oy,oz\n0,0.1,0.1,1,0,0,0\n1,0.8,0.8,0.8,0,0,0.6\n".as_slice(),
            OK,
        ),
    ] {
        cases.push(Case {
            name: format!("orientation demonstrated, demo {name}"),
            task: demonstrated.clone(),
            demo: demo.to_vec(),
            args: learn_args(),
            want: want.to_string(),
        });
    }
    let list: &[(&str, &[u8], &str)] = &[
        (
            "no t",
            b"x,y\n0.1,0.1\n",
            "demo.csv:1: t: the header has no column `t` (it has: x,y)",
        ),
        (
            "no y",
            b"t,x\n0,0.1\n",
            "demo.csv:1: y: the header has no column `y`",
        ),
        ("twice", b"t,x,x,y\n0,0.1,0.1,0.1\n", "demo.csv:1: x: "),
        ("empty", b"", "demo.csv:1: "),
        ("header only", b"t,x,y\n", "demo.csv:1: "),
        ("word", b"t,x,y\n0,0.1,0.1\n1,zero,0.1\n", "demo.csv:3: x: "),
        ("nan", b"t,x,y\n0,0.1,0.1\n1,nan,0.1\n", "demo.csv:3: x: "),
        ("inf", b"t,x,y\n0,0.1,0.1\n1,0.1,inf\n", "demo.csv:3: y: "),
        (
            "1e400",
            b"t,x,y\n0,0.1,0.1\n1,0.1,1e400\n",
            "demo.csv:3: y: ",
        ),
        (
            "time back",
            b"t,x,y\n0,0.1,0.1\n0,0.2,0.1\n",
            "demo.csv:3: t: time must increase: 0 s after 0 s",
        ),
        ("time nan", b"t,x,y\nnan,0.1,0.1\n", "demo.csv:2: t: "),
        (
            "outside",
            b"t,x,y\n0,0.1,0.1\n1,2.0,0.1\n",
            "demo.csv:3: x: 2 on axis 0 (x) lies outside",
        ),
        (
            "huge",
            b"t,x,y\n0,0.1,0.1\n1,1e300,0.1\n",
            "demo.csv:3: x: 1e300 on axis 0",
        ),
        ("in box", b"t,x,y\n0,0.1,0.1\n1,0.5,0.5\n", "demo.csv:3: "),
        ("fields", b"t,x,y\n0,0.1,0.1\n1,0.2\n", "demo.csv:3: "),
        ("binary", b"\x00\xff\xfe\x1b[2J\n\x00\x00", "demo.csv:1: "),
        (
            "long header",
            &[b'a'; 5000],
            "(it has: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa...)",
        ),
        ("comments only", b"# a comment\n", "demo.csv:"),
        ("png bytes", b"\x89PNG\r\n\x1a\n\x00\x00", "demo.csv:1: "),
        ("ok with extra", b"t,x,y,z\n0,0.1,0.1,9\n1,0.8,0.8,9\n", OK),
        (
            "quaternion norm",
            b"t,x,y,ow,ox,oy,oz\n0,0.1,0.1,2,0,0,0\n1,0.8,0.8,1,0,0,0\n",
            "demo.csv:2: ow,ox,oy,oz: the orientation quaternion has norm 2",
        ),
        (
            "quaternion nan",
            b"t,x,y,ow,ox,oy,oz\n0,0.1,0.1,1,0,nan,0\n",
            "demo.csv:2: oy: ",
        ),
        (
            "ok with orientation",
            b"t,x,y,ow,ox,oy,oz\n0,0.1,0.1,1,0,0,0\n1,0.8,0.8,0,0,0,-1\n",
            OK,
        ),
    ];
    for (name, demo, want) in list {
        cases.push(Case {
            name: format!("demo {name}"),
            task: TASK.to_string(),
            demo: demo.to_vec(),
            args: learn_args(),
            want: (*want).to_string(),
        });
    }
}

/// Argument and output-path cases.
fn arg_cases(cases: &mut Vec<Case>) {
    let run = |args: &[&str]| args.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let arm = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/arm/manfred.toml")
        .display()
        .to_string();
    let list: Vec<(&str, Vec<String>, &str)> = vec![
        (
            "start 1e400",
            run(&["learn", "task.toml", "--start", "1e400,0.1"]),
            "--start 1e400,0.1: `1e400` is not a finite number",
        ),
        (
            "start word",
            run(&["learn", "task.toml", "--start", "a,0.1"]),
            "--start a,0.1: `a` is not a number",
        ),
        (
            "start axes",
            run(&["learn", "task.toml", "--start", "0.1"]),
            "--start",
        ),
        (
            "start outside",
            run(&["learn", "task.toml", "--start", "5,0.1"]),
            "lies outside the space",
        ),
        (
            "start in box",
            run(&["learn", "task.toml", "--start", "0.5,0.5"]),
            "start [0.5, 0.5] lies inside obstacles.box[0]",
        ),
        (
            "start in sphere",
            run(&["learn", "task.toml", "--start", "0.2,0.7"]),
            "lies inside obstacles.sphere[0]",
        ),
        (
            "start in image",
            run(&["learn", "task.toml", "--start", "0.83,0.17"]),
            "lies inside obstacles.image[0]",
        ),
        (
            "start in margin",
            run(&["learn", "task.toml", "--start", "0.39,0.5", "--out", "out"]),
            OK,
        ),
        (
            "task missing",
            run(&["learn", "nope.toml"]),
            "cannot read nope.toml: No such file",
        ),
        (
            "task dir",
            run(&["learn", "."]),
            ". is a directory, not a regular file",
        ),
        (
            "task fifo",
            run(&["learn", "pipe"]),
            "pipe is a FIFO (named pipe), not a regular file",
        ),
        (
            "task device",
            run(&["learn", "/dev/zero"]),
            "/dev/zero is a character device, not a regular file",
        ),
        (
            "task huge",
            run(&["learn", "huge.bin"]),
            "huge.bin is larger than 4194304 bytes",
        ),
        (
            "out is the task folder",
            run(&["learn", "task.toml", "--out", ".", "--start", "0.1,0.2"]),
            OK,
        ),
        (
            "out is a file",
            run(&["learn", "task.toml", "--out", "demo.csv"]),
            "demo.csv is a regular file, not a folder",
        ),
        (
            "out is a device",
            run(&["learn", "task.toml", "--out", "/dev/null"]),
            "/dev/null is a character device, not a folder",
        ),
        (
            "out holds a fifo",
            run(&["learn", "task.toml", "--out", "fifo-out"]),
            "W.npy is a FIFO (named pipe): only a regular file is replaced",
        ),
        (
            "out holds a link",
            run(&["learn", "task.toml", "--out", "link-out"]),
            "path.csv is a symbolic link: only a regular file is replaced",
        ),
        (
            "plan out over demo",
            run(&["plan", "task2.toml", "--start", "0.1,0.2", "--out", "."]),
            "path.csv is also an input of this run",
        ),
        (
            "replay speed",
            run(&["replay", "task.toml", "--speed", "2"]),
            "--speed 2: give a factor in (0, 1]",
        ),
        (
            "replay arm missing",
            run(&["replay", "task.toml", "--arm", "nope.toml"]),
            "cannot read nope.toml: No such file",
        ),
        (
            "replay arm fifo",
            run(&["replay", "task.toml", "--arm", "pipe"]),
            "pipe is a FIFO (named pipe), not a regular file",
        ),
        (
            "replay arm device",
            run(&["replay", "task.toml", "--arm", "/dev/zero"]),
            "/dev/zero is a character device",
        ),
        (
            "sim arm fifo",
            run(&["sim", "--arm", "pipe", "--eds", "eds"]),
            "pipe is a FIFO (named pipe), not a regular file",
        ),
        (
            "sim eds over a link",
            run(&["sim", "--arm", &arm, "--eds", "link-out"]),
            "is a symbolic link: only a regular file is replaced",
        ),
        (
            "sim eds a device",
            run(&["sim", "--arm", &arm, "--eds", "/dev/null"]),
            "/dev/null is a character device, not a folder",
        ),
    ];
    for (name, args, want) in list {
        cases.push(Case {
            name: name.to_string(),
            task: TASK.to_string(),
            demo: DEMO.as_bytes().to_vec(),
            args,
            want: want.to_string(),
        });
    }
}

/// A v1.0 `.npy` header for `dict`, padded as NumPy does.
fn npy_header(dict: &str) -> Vec<u8> {
    let mut header = dict.to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

fn f64s(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// `marcha solve` cases: the speed file's bytes, extra arguments, what must come out.
fn solve_cases(cases: &mut Vec<Case>) {
    let f8 =
        |shape: &str| format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
    let good = [npy_header(&f8("(3, 3)")), f64s(&[1.0; 9])].concat();
    let with = |header: Vec<u8>, data: Vec<u8>| [header, data].concat();
    let list: Vec<(&str, Vec<u8>, Vec<&str>, &str)> = vec![
        ("good", good.clone(), vec![], OK),
        (
            "longer",
            with(npy_header(&f8("(3, 3)")), f64s(&[1.0; 10])),
            vec![],
            "the data is longer than the header says: 80 bytes, the shape [3, 3] needs 72",
        ),
        (
            "shorter",
            with(npy_header(&f8("(3, 3)")), f64s(&[1.0; 8])),
            vec![],
            "data ends early: 64 bytes of data, the shape [3, 3] needs 72",
        ),
        ("empty", Vec::new(), vec![], "shorter than a .npy header"),
        (
            "magic",
            b"NUMPY\x01\x00garbage-garbage".to_vec(),
            vec![],
            "bad magic",
        ),
        (
            "i8",
            with(
                npy_header("{'descr': '<i8', 'fortran_order': False, 'shape': (3, 3), }"),
                f64s(&[1.0; 9]),
            ),
            vec![],
            "<i8",
        ),
        (
            "f4",
            with(
                npy_header("{'descr': '<f4', 'fortran_order': False, 'shape': (3, 3), }"),
                vec![0; 36],
            ),
            vec![],
            "<f4",
        ),
        (
            "fortran",
            with(
                npy_header("{'descr': '<f8', 'fortran_order': True, 'shape': (3, 3), }"),
                f64s(&[1.0; 9]),
            ),
            vec![],
            "Fortran",
        ),
        (
            "9 axes",
            with(
                npy_header(&f8("(1, 1, 1, 1, 1, 1, 1, 1, 2)")),
                f64s(&[1.0; 2]),
            ),
            vec![],
            "is not a grid",
        ),
        (
            "0 axes",
            with(npy_header(&f8("()")), f64s(&[1.0])),
            vec![],
            "is not a grid",
        ),
        (
            "zero length",
            with(npy_header(&f8("(0, 3)")), vec![]),
            vec![],
            "is not a grid",
        ),
        (
            "huge shape",
            with(npy_header(&f8("(100000000000, 100000000000)")), vec![]),
            vec![],
            "has more cells than any grid can hold",
        ),
        (
            "bad dict",
            with(
                npy_header("{'descr': '<f8', 'shape': (3, 3"),
                f64s(&[1.0; 9]),
            ),
            vec![],
            "not a NumPy .npy file",
        ),
        (
            "tiny speeds",
            with(npy_header(&f8("(3, 3)")), f64s(&[1e-320; 9])),
            vec![],
            "every cell but the sources has T = inf",
        ),
        (
            "negative speeds",
            with(npy_header(&f8("(3, 3)")), f64s(&[-1.0; 9])),
            vec![],
            "speed",
        ),
        (
            "nan speeds",
            with(npy_header(&f8("(3, 3)")), f64s(&[f64::NAN; 9])),
            vec![],
            "speed",
        ),
        (
            "big header",
            {
                let mut b = b"\x93NUMPY\x02\x00".to_vec();
                b.extend_from_slice(&50_000_000u32.to_le_bytes());
                b.extend_from_slice(b"{'descr'");
                b
            },
            vec![],
            "a header of 50000000 bytes; at most 65536 are read",
        ),
        (
            "source outside",
            good.clone(),
            vec!["--source", "7,7"],
            "source",
        ),
        (
            "source word",
            good.clone(),
            vec!["--source", "a,0"],
            "--source `a,0`: `a` is not a cell index",
        ),
        ("source axes", good.clone(), vec!["--source", "0"], "source"),
        (
            "cell zero",
            good.clone(),
            vec!["--cell", "0"],
            "--cell 0: the cell size must be finite and positive",
        ),
        (
            "cell nan",
            good.clone(),
            vec!["--cell", "nan"],
            "--cell NaN",
        ),
        (
            "solver",
            good.clone(),
            vec!["--solver", "magic"],
            "--solver",
        ),
    ];
    for (name, bytes, extra, want) in list {
        let mut args: Vec<String> = ["solve", "--speed", "F.npy", "--out", "T.npy"]
            .map(String::from)
            .to_vec();
        if !extra.contains(&"--source") {
            args.extend(["--source".to_string(), "0,0".to_string()]);
        }
        args.extend(extra.iter().map(|s| s.to_string()));
        cases.push(Case {
            name: format!("solve {name}"),
            task: TASK.to_string(),
            demo: bytes,
            args,
            want: want.to_string(),
        });
    }
    // The output over the input, a link, devices, a folder.
    for (name, out, want) in [
        ("out = speed", "F.npy", "F.npy is also an input of this run"),
        (
            "out = hard link",
            "hard.npy",
            "hard.npy is also an input of this run",
        ),
        (
            "out = ./speed",
            "./F.npy",
            "./F.npy is also an input of this run",
        ),
        (
            "out = link",
            "link.npy",
            "link.npy is a symbolic link: only a regular file is replaced",
        ),
        (
            "out = /dev/null",
            "/dev/null",
            "/dev/null is a character device: only a regular file is replaced",
        ),
        (
            "out = /dev/full",
            "/dev/full",
            "/dev/full is a character device: only a regular file is replaced",
        ),
        (
            "out = folder",
            ".",
            ". is a directory: only a regular file is replaced",
        ),
        (
            "out = fifo",
            "pipe",
            "pipe is a FIFO (named pipe): only a regular file is replaced",
        ),
        (
            "out no folder",
            "no/such/T.npy",
            "cannot write no/such/T.npy: the folder no/such does not exist",
        ),
    ] {
        cases.push(Case {
            name: format!("solve {name}"),
            task: TASK.to_string(),
            demo: good.clone(),
            args: ["solve", "--speed", "F.npy", "--source", "0,0", "--out", out]
                .map(String::from)
                .to_vec(),
            want: want.to_string(),
        });
    }
    for (name, speed, want) in [
        (
            "speed missing",
            "nope.npy",
            "cannot read nope.npy: No such file",
        ),
        (
            "speed fifo",
            "pipe",
            "pipe is a FIFO (named pipe), not a regular file",
        ),
        (
            "speed device",
            "/dev/zero",
            "/dev/zero is a character device, not a regular file",
        ),
        ("speed folder", ".", ". is a directory, not a regular file"),
    ] {
        cases.push(Case {
            name: format!("solve {name}"),
            task: TASK.to_string(),
            demo: good.clone(),
            args: [
                "solve", "--speed", speed, "--source", "0,0", "--out", "T.npy",
            ]
            .map(String::from)
            .to_vec(),
            want: want.to_string(),
        });
    }
}

/// Every file and special file a case may meet, fresh for each case.
fn set_up(dir: &Path, case: &Case) {
    let p = |n: &str| dir.join(n);
    std::fs::write(p("task.toml"), &case.task).unwrap();
    std::fs::write(p("task2.toml"), TASK.replace("demo.csv", "path.csv")).unwrap();
    let solving = case.args.first().is_some_and(|a| a == "solve");
    std::fs::write(
        p("demo.csv"),
        if solving { DEMO.as_bytes() } else { &case.demo },
    )
    .unwrap();
    std::fs::write(p("path.csv"), DEMO).unwrap();
    std::fs::write(p("F.npy"), if solving { &case.demo[..] } else { b"" }).unwrap();
    std::fs::hard_link(p("F.npy"), p("hard.npy")).unwrap();
    std::os::unix::fs::symlink(p("F.npy"), p("link.npy")).unwrap();
    std::fs::write(p("map.png"), map_png()).unwrap();
    let png = map_png();
    std::fs::write(p("cut.png"), &png[..png.len() / 2]).unwrap();
    std::fs::write(p("bomb.png"), bomb_png()).unwrap();
    // Sparse: 2 GiB of nothing, past every read bound.
    std::fs::File::create(p("huge.bin"))
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    let outside = dir.parent().unwrap().join(format!(
        "outside-{}.csv",
        dir.file_name().unwrap().to_string_lossy()
    ));
    std::fs::write(&outside, DEMO).unwrap();
    std::os::unix::fs::symlink(&outside, p("out-link.csv")).unwrap();
    assert!(
        Command::new("mkfifo")
            .arg(p("pipe"))
            .status()
            .unwrap()
            .success()
    );
    std::os::unix::fs::symlink("/dev/zero", p("zero")).unwrap();
    std::fs::create_dir(p("fifo-out")).unwrap();
    assert!(
        Command::new("mkfifo")
            .arg(p("fifo-out/W.npy"))
            .status()
            .unwrap()
            .success()
    );
    std::fs::create_dir(p("link-out")).unwrap();
    std::os::unix::fs::symlink(p("demo.csv"), p("link-out/path.csv")).unwrap();
    std::os::unix::fs::symlink(p("demo.csv"), p("link-out/joint1_shoulder_pan_joint.eds")).unwrap();
}

/// A 20000 x 20000 white PNG: a few hundred kB that inflate to 400 MB.
fn bomb_png() -> Vec<u8> {
    use std::sync::OnceLock;
    static BOMB: OnceLock<Vec<u8>> = OnceLock::new();
    BOMB.get_or_init(|| {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, 20000, 20000);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().unwrap();
            let mut s = w.stream_writer().unwrap();
            let row = vec![255u8; 20000];
            for _ in 0..20000 {
                std::io::Write::write_all(&mut s, &row).unwrap();
            }
            s.finish().unwrap();
        }
        out
    })
    .clone()
}

/// Every regular file's bytes, and the kind of every other entry, of `dir` (recursively,
/// links not followed): what must not change under a failing run.
fn snapshot(dir: &Path) -> Vec<(PathBuf, String)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            let t = meta.file_type();
            let what = if t.is_symlink() {
                format!("link -> {}", std::fs::read_link(&p).unwrap().display())
            } else if t.is_dir() {
                stack.push(p.clone());
                "dir".to_string()
            } else if t.is_file() && meta.len() < 1 << 20 {
                format!("{:x?}", std::fs::read(&p).unwrap())
            } else {
                format!("{:?} {}", t, meta.len())
            };
            out.push((p, what));
        }
    }
    out.sort();
    out
}

/// Runs one case; `None` when it behaved, else what went wrong.
fn check(root: &Path, k: usize, case: &Case) -> Option<String> {
    let dir = root.join(format!("case{k}"));
    std::fs::create_dir(&dir).unwrap();
    set_up(&dir, case);
    let before = snapshot(&dir);
    let out = Command::new("timeout")
        .arg(SECONDS.to_string())
        .arg("prlimit")
        .arg(format!("--as={MEMORY}"))
        .arg("--")
        .arg(marcha())
        .args(&case.args)
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    let code = out.status.code();
    let fail = |why: &str| Some(format!("{}: {why} (exit {code:?}):\n{err}", case.name));
    if code == Some(124) {
        return fail("hung");
    }
    if err.contains("panicked") || err.contains("memory allocation") || code.is_none() {
        return fail("panicked or aborted");
    }
    if case.want.is_empty() {
        let _ = std::fs::remove_dir_all(&dir);
        return (code != Some(0)).then(|| format!("{}: must succeed:\n{err}", case.name));
    }
    if code != Some(1) {
        return fail("must fail with exit 1");
    }
    let (at, problem) = case.want.split_once(PROBLEM).unwrap_or(("", &case.want));
    if !err.starts_with(&format!("marcha: error: {at}")) {
        return fail(&format!("stderr does not start with `{at}`"));
    }
    if !err.contains(problem) {
        return fail(&format!("stderr lacks `{problem}`"));
    }
    if err.trim().lines().count() != 1 || !err.starts_with("marcha: error: ") {
        return fail("must be one line `marcha: error: ...`");
    }
    let parts: Vec<&str> = err.trim().split(": ").filter(|p| p.len() > 12).collect();
    for (i, p) in parts.iter().enumerate() {
        if parts[i + 1..].contains(p) {
            return fail(&format!("`{p}` said twice"));
        }
    }
    let temporary = [".tmp ", ".tmp:", ".tmp)"].iter().any(|t| err.contains(t))
        || err.trim_end().ends_with(".tmp");
    if temporary || err.contains("root:") || err.len() > 600 {
        return fail("a temporary name, a foreign file's text or a flood");
    }
    let after = snapshot(&dir);
    if after != before {
        return fail("the folder changed although the run failed");
    }
    use std::os::unix::fs::FileTypeExt;
    for dev in ["/dev/null", "/dev/full", "/dev/zero"] {
        if !std::fs::metadata(dev).is_ok_and(|m| m.file_type().is_char_device()) {
            return fail(&format!("{dev} was replaced"));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    None
}

#[test]
fn every_bad_input_fails_once_named_bounded_and_harmless() {
    let mut cases = Vec::new();
    task_cases(&mut cases);
    demo_cases(&mut cases);
    arg_cases(&mut cases);
    solve_cases(&mut cases);
    assert!(cases.len() >= 200, "{} cases", cases.len());
    let root = tempfile::tempdir().unwrap();
    let failures: Vec<String> = cases
        .iter()
        .enumerate()
        .filter_map(|(k, c)| check(root.path(), k, c))
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} cases misbehaved:\n\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n\n")
    );
}
