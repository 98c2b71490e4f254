//! The recorder of demonstrations: samples [`ArmState`] every period T and appends
//! `t,q1..q6,x,y,z,ow,ox,oy,oz` (t in s from the first sample, q in rad, the tool position in
//! m, the tool's orientation as the unit quaternion `ow + ox i + oy j + oz k` of its frame in
//! the root frame, [`arm_model::ORIENTATION_COLUMNS`]; all from the state's tool pose, the
//! forward kinematics of its joints) to `NAME.csv.part` as it goes; [`Recorder::finish`] turns it into `NAME.csv` by an atomic
//! rename, and [`recover`] does the same for a `.part` a crash left behind.
//!
//! Durability: every sample is one `write` of one complete line to an unbuffered file, so a
//! process killed at any point (even SIGKILL) leaves every line it wrote; `sync_data` runs at
//! most every [`DEFAULT_SYNC_INTERVAL`] of recorded time, so a power cut loses at most that
//! (and may tear the last line, which [`recover`] drops). A recording never overwrites a file:
//! it refuses to start when `NAME.csv` or `NAME.csv.part` exists.

use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use arm_interface::{Arm, ArmState, Clock};
use arm_model::{MANFRED_DOF, recorded_columns};

/// How often the data are forced to the disk, in recorded time.
pub const DEFAULT_SYNC_INTERVAL: Duration = Duration::from_secs(1);

/// Fields per line: t, six joints, x, y, z, ow, ox, oy, oz.
const FIELDS: usize = 1 + MANFRED_DOF + 3 + 4;

/// Fields per line of a recording made before the orientation was written: t, six joints,
/// x, y, z ([`recover`] still takes one).
const LEGACY_FIELDS: usize = 1 + MANFRED_DOF + 3;

/// A recording that cannot be made or recovered. Each names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// A file operation failed at the OS level; the `.part` file, if one was made, is left as
    /// it is for [`recover`].
    #[error("{}: {op}: {source}", path.display())]
    Io {
        /// The file operated on: the `.part` for create, write, sync, read, truncate and
        /// rename, and when [`Recording::finish`] finds its thread panicked (what it wrote
        /// until then is there, for [`recover`]).
        path: PathBuf,
        /// The operation, as the message says it (`"create"`, `"write"`, `"sync"`,
        /// `"rename"`, `"start the recording thread"`, ...).
        op: &'static str,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The file a recording would create or become is already there; nothing was touched.
    #[error("{}: already exists; a recording never overwrites a file", path.display())]
    Exists {
        /// The existing `NAME.csv` or `NAME.csv.part`.
        path: PathBuf,
    },
    /// [`Recorder::create`] got a name that is not a plain file name.
    #[error("recording name {name:?}: {problem}")]
    BadName {
        /// The name as given, without `.csv`.
        name: String,
        /// Which rule it breaks (empty, or a path with `/`, `\`, NUL, `.` or `..`).
        problem: &'static str,
    },
    /// [`Recorder::create`] got a zero sample period.
    #[error("sample period {period:?}: must be positive")]
    BadPeriod {
        /// The period given.
        period: Duration,
    },
    /// [`recover`] found a `.part` it cannot turn into a recording; the file is left as it is.
    #[error("{}:{line}: {problem}", path.display())]
    Corrupt {
        /// The `.part` file.
        path: PathBuf,
        /// 1-based line at fault (1 = the header); 0 when the whole file is at fault (not a
        /// `.part` name, not UTF-8).
        line: usize,
        /// What is wrong with that line, e.g. its field count or the field that is not a
        /// number.
        problem: String,
    },
}

fn io<'p>(path: &'p Path, op: &'static str) -> impl FnOnce(std::io::Error) -> RecorderError + 'p {
    move |source| RecorderError::Io {
        path: path.to_owned(),
        op,
        source,
    }
}

/// The header line, without its newline: `t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz`, the
/// columns [`arm_model::recorded_columns`] names for six joints; [`recover`] requires it
/// verbatim (or the header of a recording made before the orientation was written,
/// `t,q1,..,q6,x,y,z`).
pub fn header() -> String {
    recorded_columns(MANFRED_DOF).join(",")
}

/// The header without the orientation columns, as recordings had it before they were
/// written.
fn legacy_header() -> String {
    recorded_columns(MANFRED_DOF)[..LEGACY_FIELDS].join(",")
}

/// Writes one recording, `dir/NAME.csv.part` then `dir/NAME.csv`, from states the caller
/// hands it ([`Recorder::sample`]); the caller's loop decides when, the arm's time stamps
/// decide which samples are kept. [`Recording`] runs one on its own thread. Durability and
/// the no-overwrite rule are in the module documentation.
#[derive(Debug)]
pub struct Recorder {
    file: File,
    part: PathBuf,
    target: PathBuf,
    period: Duration,
    sync_interval: Duration,
    /// Arm time of the first sample.
    start: Option<Duration>,
    /// Recorded time (from `start`) at which the next sample is due.
    next: Duration,
    last_sync: Duration,
    line: String,
    samples: u64,
}

impl Recorder {
    /// Starts `dir/NAME.csv.part` with its header; samples are taken every `period` of the
    /// arm's time.
    pub fn create(dir: &Path, name: &str, period: Duration) -> Result<Recorder, RecorderError> {
        check_name(name)?;
        if period.is_zero() {
            return Err(RecorderError::BadPeriod { period });
        }
        let target = dir.join(format!("{name}.csv"));
        let part = dir.join(format!("{name}.csv.part"));
        if target.exists() {
            return Err(RecorderError::Exists { path: target });
        }
        let mut file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&part)
            .map_err(|source| match source.kind() {
                std::io::ErrorKind::AlreadyExists => RecorderError::Exists { path: part.clone() },
                _ => RecorderError::Io {
                    path: part.clone(),
                    op: "create",
                    source,
                },
            })?;
        let mut head = header();
        head.push('\n');
        file.write_all(head.as_bytes())
            .map_err(io(&part, "write"))?;
        file.sync_data().map_err(io(&part, "sync"))?;
        Ok(Recorder {
            file,
            part,
            target,
            period,
            sync_interval: DEFAULT_SYNC_INTERVAL,
            start: None,
            next: Duration::ZERO,
            last_sync: Duration::ZERO,
            line: String::with_capacity(256),
            samples: 0,
        })
    }

    /// How often to force the data to the disk, in recorded time (zero: every sample).
    pub fn with_sync_interval(mut self, interval: Duration) -> Recorder {
        self.sync_interval = interval;
        self
    }

    /// The sample period, on the arm's clock, as given to [`Recorder::create`].
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Samples written so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// `dir/NAME.csv.part`, the file being written (what [`recover`] takes after a crash).
    pub fn part_path(&self) -> &Path {
        &self.part
    }

    /// The file [`Recorder::finish`] will make.
    pub fn target_path(&self) -> &Path {
        &self.target
    }

    /// Appends `state` if a sample is due at its time stamp (the first call always records,
    /// at t = 0; then one line per period). Samples the caller missed are skipped, never
    /// repeated: after a gap the next line is at the first period mark after it. Returns
    /// whether a line was written.
    pub fn sample(&mut self, state: &ArmState) -> Result<bool, RecorderError> {
        let start = *self.start.get_or_insert(state.time);
        let t = state.time.saturating_sub(start);
        if self.samples > 0 && t < self.next {
            return Ok(false);
        }
        self.line.clear();
        let p = state.tool.translation.vector;
        let o = state.tool.rotation;
        // Writing to a String cannot fail.
        let _ = write!(self.line, "{}", t.as_secs_f64());
        for q in state.position.iter() {
            let _ = write!(self.line, ",{q}");
        }
        let _ = writeln!(
            self.line,
            ",{},{},{},{},{},{},{}",
            p.x, p.y, p.z, o.w, o.i, o.j, o.k
        );
        self.file
            .write_all(self.line.as_bytes())
            .map_err(io(&self.part, "write"))?;
        self.samples += 1;
        // The next period mark after t.
        let period = self.period.as_nanos();
        let marks = t.as_nanos() / period + 1;
        self.next = Duration::from_nanos(u64::try_from(marks * period).unwrap_or(u64::MAX));
        if t.saturating_sub(self.last_sync) >= self.sync_interval {
            self.file.sync_data().map_err(io(&self.part, "sync"))?;
            self.last_sync = t;
        }
        Ok(true)
    }

    /// Forces everything to the disk and renames `NAME.csv.part` to `NAME.csv` atomically.
    pub fn finish(self) -> Result<PathBuf, RecorderError> {
        self.file.sync_all().map_err(io(&self.part, "sync"))?;
        drop(self.file);
        publish(&self.part, &self.target)?;
        Ok(self.target)
    }
}

fn check_name(name: &str) -> Result<(), RecorderError> {
    let bad = |problem| {
        Err(RecorderError::BadName {
            name: name.to_owned(),
            problem,
        })
    };
    if name.is_empty() {
        return bad("is empty");
    }
    if name.contains(['/', '\\', '\0']) || name == "." || name == ".." {
        return bad("must be a file name, not a path");
    }
    Ok(())
}

/// Renames `part` to `target` (refusing to replace it) and makes the rename durable.
fn publish(part: &Path, target: &Path) -> Result<(), RecorderError> {
    if target.exists() {
        return Err(RecorderError::Exists {
            path: target.to_owned(),
        });
    }
    std::fs::rename(part, target).map_err(io(part, "rename"))?;
    if let Some(dir) = target.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        // A directory fsync makes the rename itself durable (POSIX); where directories cannot
        // be opened for it, the rename is still atomic.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// What [`recover`] made of a `.part` file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// The `.csv` it became.
    pub path: PathBuf,
    /// Samples kept.
    pub samples: usize,
    /// Bytes of a torn last line that were dropped (0 after a clean kill).
    pub dropped_bytes: usize,
}

/// Turns a `NAME.csv.part` left by a crash into `NAME.csv`: drops a torn last line, checks
/// the header and that every kept line has its fourteen numbers (ten under the header of a
/// recording made before the orientation was written), and renames atomically.
pub fn recover(part: &Path) -> Result<Recovered, RecorderError> {
    let name = part.to_string_lossy();
    let Some(stem) = name.strip_suffix(".part") else {
        return Err(RecorderError::Corrupt {
            path: part.to_owned(),
            line: 0,
            problem: "not a .part file".to_owned(),
        });
    };
    let target = PathBuf::from(stem);
    let mut text = Vec::new();
    File::open(part)
        .and_then(|mut f| f.read_to_end(&mut text))
        .map_err(io(part, "read"))?;
    let complete = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let dropped_bytes = text.len() - complete;
    let corrupt = |line: usize, problem: String| RecorderError::Corrupt {
        path: part.to_owned(),
        line,
        problem,
    };
    let kept =
        std::str::from_utf8(&text[..complete]).map_err(|e| corrupt(0, format!("not text: {e}")))?;
    let mut lines = kept.lines();
    let fields = match lines.next() {
        Some(h) if h == header() => FIELDS,
        Some(h) if h == legacy_header() => LEGACY_FIELDS,
        Some(h) => return Err(corrupt(1, format!("header {h:?}, expected {:?}", header()))),
        None => return Err(corrupt(1, "no complete header line".to_owned())),
    };
    let mut samples = 0;
    for (i, line) in lines.enumerate() {
        let values: Vec<&str> = line.split(',').collect();
        if values.len() != fields {
            return Err(corrupt(
                i + 2,
                format!("{} fields, expected {fields}", values.len()),
            ));
        }
        if let Some(f) = values.iter().find(|f| f.parse::<f64>().is_err()) {
            return Err(corrupt(i + 2, format!("{f:?} is not a number")));
        }
        samples += 1;
    }
    if dropped_bytes > 0 {
        let f = OpenOptions::new()
            .write(true)
            .open(part)
            .map_err(io(part, "open"))?;
        f.set_len(complete as u64).map_err(io(part, "truncate"))?;
        f.sync_all().map_err(io(part, "sync"))?;
    }
    publish(part, &target)?;
    Ok(Recovered {
        path: target,
        samples,
        dropped_bytes,
    })
}

/// A recorder on its own thread, sampling an [`Arm`]'s state on the wall clock.
#[derive(Debug)]
pub struct Recording {
    stop: Arc<AtomicBool>,
    /// Lines written so far, for a live display while the recorder lives on its thread.
    samples: Arc<AtomicU64>,
    part: PathBuf,
    target: PathBuf,
    thread: Option<JoinHandle<Result<Recorder, RecorderError>>>,
}

/// How many times per sample period the recording thread looks at the arm's state.
const POLLS_PER_PERIOD: u32 = 4;

impl Recording {
    /// Starts sampling `arm` into `recorder` (a thread that polls the arm's snapshot a few
    /// times per period; the sample times come from the arm's own time stamps).
    pub fn start(
        arm: Arc<dyn Arm>,
        clock: Arc<dyn Clock>,
        mut recorder: Recorder,
    ) -> Result<Recording, RecorderError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let samples = Arc::new(AtomicU64::new(recorder.samples));
        let count = Arc::clone(&samples);
        let part = recorder.part.clone();
        let target = recorder.target.clone();
        let poll = recorder.period / POLLS_PER_PERIOD;
        let thread = std::thread::Builder::new()
            .name("marcha-recorder".to_owned())
            .spawn(move || {
                let mut next = clock.now();
                while !flag.load(Ordering::Acquire) {
                    if recorder.sample(&arm.state())? {
                        count.store(recorder.samples, Ordering::Release);
                    }
                    next += poll;
                    let now = clock.now();
                    if next > now {
                        std::thread::sleep(next - now);
                    } else {
                        next = now;
                    }
                }
                Ok(recorder)
            })
            .map_err(io(&part, "start the recording thread"))?;
        Ok(Recording {
            stop,
            samples,
            part,
            target,
            thread: Some(thread),
        })
    }

    /// Samples written so far.
    pub fn samples(&self) -> u64 {
        self.samples.load(Ordering::Acquire)
    }

    /// `NAME.csv.part`, the file the thread is writing (what [`recover`] takes after a crash).
    pub fn part_path(&self) -> &Path {
        &self.part
    }

    /// The file [`Recording::finish`] will make.
    pub fn target_path(&self) -> &Path {
        &self.target
    }

    /// False once the thread has stopped by itself (a write failed); [`Recording::finish`]
    /// then returns that error.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops sampling and finishes the file (atomic rename to `NAME.csv`).
    pub fn finish(mut self) -> Result<PathBuf, RecorderError> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result?.finish(),
            // The `.part` holds what was written before the panic: the file to recover.
            Some(Err(_)) | None => Err(RecorderError::Io {
                path: self.part.clone(),
                op: "join the recording thread",
                source: std::io::Error::other("the recording thread panicked"),
            }),
        }
    }
}

impl Drop for Recording {
    /// Stops sampling; the `.part` file stays as it is (recover it, or finish explicitly).
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arm_model::{Isometry3, Joints};

    fn state(ms: u64, q: f64) -> ArmState {
        ArmState {
            time: Duration::from_millis(ms),
            position: Joints::from_element(q),
            tool: Isometry3::translation(0.5, -0.25, q),
            ..ArmState::default()
        }
    }

    fn lines(path: &Path) -> Vec<String> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    }

    #[test]
    fn samples_every_period_of_arm_time_and_finishes_by_rename() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(dir.path(), "demo", Duration::from_millis(20)).unwrap();
        let part = r.part_path().to_owned();
        // The arm publishes every 4 ms, from t = 1.000 s on; one line per 20 ms.
        let mut written = 0;
        for k in 0..26 {
            if r.sample(&state(1000 + 4 * k, 0.001 * k as f64)).unwrap() {
                written += 1;
            }
        }
        assert_eq!(written, 6, "t = 0, 20, 40, 60, 80, 100 ms");
        // A gap: the next line is at the first mark after it, never a burst.
        assert!(r.sample(&state(1173, 0.5)).unwrap());
        assert!(!r.sample(&state(1179, 0.5)).unwrap());
        assert!(r.sample(&state(1180, 0.5)).unwrap());
        let got = lines(&part);
        assert_eq!(got[0], "t,q1,q2,q3,q4,q5,q6,x,y,z,ow,ox,oy,oz");
        assert_eq!(got[1], "0,0,0,0,0,0,0,0.5,-0.25,0,1,0,0,0");
        assert_eq!(
            got[2],
            "0.02,0.005,0.005,0.005,0.005,0.005,0.005,0.5,-0.25,0.005,1,0,0,0"
        );
        assert!(got[7].starts_with("0.173,"));
        assert!(got[8].starts_with("0.18,"));
        let target = r.finish().unwrap();
        assert_eq!(target, dir.path().join("demo.csv"));
        assert!(!part.exists());
        assert_eq!(lines(&target).len(), 9);
    }

    #[test]
    fn a_recording_thread_samples_a_live_arm() {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
        let model = arm_model::ArmModel::from_urdf_file(urdf, "tool0").unwrap();
        let fake = Arc::new(arm_interface::FakeArm::new(
            model,
            Joints::from_element(0.1),
        ));
        let dir = tempfile::tempdir().unwrap();
        let recorder = Recorder::create(dir.path(), "live", Duration::from_millis(20)).unwrap();
        let clock: Arc<dyn Clock> = Arc::new(arm_interface::SystemClock::new());
        let arm: Arc<dyn Arm> = fake.clone();
        let recording = Recording::start(arm, clock, recorder).unwrap();
        // The arm's clock: 4 ms per step, stepped on the wall clock.
        for _ in 0..60 {
            fake.step(Duration::from_millis(4));
            std::thread::sleep(Duration::from_millis(4));
        }
        // The arm's time is frozen now: once the thread has polled it (every 5 ms) no line
        // is due, so the count and the file agree.
        std::thread::sleep(Duration::from_millis(50));
        assert!(recording.is_running());
        assert_eq!(recording.target_path(), dir.path().join("live.csv"));
        let taken = recording.samples();
        assert!(taken >= 8, "{taken} samples counted while running");
        assert_eq!(
            std::fs::read_to_string(recording.part_path())
                .unwrap()
                .lines()
                .count() as u64,
            taken + 1,
            "the count is of lines on disk (+ the header)"
        );
        let path = recording.finish().unwrap();
        let got = lines(&path);
        assert_eq!(got[0], header());
        let times: Vec<f64> = got[1..]
            .iter()
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect();
        assert!(times.len() >= 8 && times.len() <= 13, "{times:?}");
        // One sample per 20 ms slot of the arm's time, never two (a late poll shifts a
        // sample inside its slot, it does not move the grid).
        let slots: Vec<i64> = times
            .iter()
            .map(|t| (t / 0.02 + 1e-9).floor() as i64)
            .collect();
        assert!(slots.windows(2).all(|w| w[1] > w[0]), "{times:?}");
        let x: f64 = got[1].split(',').nth(7).unwrap().parse().unwrap();
        let tool = fake.state().tool.translation.vector;
        assert!((x - tool.x).abs() < 1e-12, "x is the tool position");
    }

    #[test]
    fn the_recorded_orientation_reads_back_as_the_tool_pose() {
        use nalgebra::{UnitQuaternion, Vector3};
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
        let model = arm_model::ArmModel::from_urdf_file(urdf, "tool0").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(dir.path(), "turn", Duration::from_millis(20)).unwrap();
        // The wrist turning while the arm moves; the tool pose is the model's FK, as the
        // arm's state has it.
        let configs: Vec<Joints> = (0..10)
            .map(|k| {
                let s = k as f64 / 9.0;
                Joints::from_column_slice(&[
                    0.1 * s,
                    0.4,
                    -0.8 + 0.2 * s,
                    0.1,
                    0.6 + 0.5 * s,
                    1.0 * s,
                ])
            })
            .collect();
        for (k, q) in configs.iter().enumerate() {
            let st = ArmState {
                time: Duration::from_millis(20 * k as u64),
                position: *q,
                tool: model.tool_pose(q),
                ..ArmState::default()
            };
            assert!(r.sample(&st).unwrap());
        }
        let path = r.finish().unwrap();
        let space = crate::Space::new(
            &["x".to_owned(), "y".to_owned(), "z".to_owned()],
            &[-2.0; 3],
            &[2.0; 3],
            &[0.1],
        )
        .unwrap();
        let demo = crate::Demonstration::read(&path, &space).unwrap();
        let got = demo.orientations().unwrap();
        assert_eq!(got.len(), configs.len());
        for (k, (o, q)) in got.iter().zip(&configs).enumerate() {
            let pose = model.tool_pose(q);
            assert!(o.angle_to(&pose.rotation) < 1e-12, "sample {k}");
            let p = demo.point(k).unwrap();
            assert!((Vector3::from_column_slice(p) - pose.translation.vector).norm() < 1e-12);
        }
        // The wrist did turn: the last orientation is well away from the first.
        let turned: UnitQuaternion<f64> = got[0].inverse() * got[got.len() - 1];
        assert!(turned.angle() > 0.5, "{}", turned.angle());
    }

    /// An arm whose snapshot panics: what a bug in an `Arm` impl does to the recording
    /// thread.
    struct PanickingArm;

    impl Arm for PanickingArm {
        fn state(&self) -> ArmState {
            panic!("state() of a broken arm")
        }
        fn request(
            &self,
            _: arm_interface::ArmCommand,
        ) -> Result<arm_interface::RequestId, arm_interface::ArmError> {
            Ok(arm_interface::RequestId(1))
        }
    }

    #[test]
    fn a_panicked_recording_thread_is_reported_with_the_part_path() {
        let dir = tempfile::tempdir().unwrap();
        let recorder = Recorder::create(dir.path(), "broken", Duration::from_millis(20)).unwrap();
        let clock: Arc<dyn Clock> = Arc::new(arm_interface::SystemClock::new());
        let recording = Recording::start(Arc::new(PanickingArm), clock, recorder).unwrap();
        let part = recording.part_path().to_owned();
        while recording.is_running() {
            std::thread::sleep(Duration::from_millis(1));
        }
        match recording.finish() {
            Err(RecorderError::Io { path, op, .. }) => {
                assert_eq!(path, part);
                assert_eq!(path, dir.path().join("broken.csv.part"));
                assert_eq!(op, "join the recording thread");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn never_overwrites_and_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.csv"), "x").unwrap();
        let e = Recorder::create(dir.path(), "a", Duration::from_millis(20)).unwrap_err();
        assert!(matches!(&e, RecorderError::Exists { path } if path.ends_with("a.csv")));
        let _r = Recorder::create(dir.path(), "b", Duration::from_millis(20)).unwrap();
        let e = Recorder::create(dir.path(), "b", Duration::from_millis(20)).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("b.csv.part: already exists; a recording never overwrites a file"),
            "{e}"
        );
        for bad in ["", "../x", "a/b", ".."] {
            assert!(matches!(
                Recorder::create(dir.path(), bad, Duration::from_millis(20)),
                Err(RecorderError::BadName { .. })
            ));
        }
        assert!(matches!(
            Recorder::create(dir.path(), "c", Duration::ZERO),
            Err(RecorderError::BadPeriod { .. })
        ));
    }

    #[test]
    fn recovery_drops_a_torn_last_line_and_rejects_damage() {
        let dir = tempfile::tempdir().unwrap();
        let part = dir.path().join("d.csv.part");
        let good = format!(
            "{}\n0,1,2,3,4,5,6,7,8,9,1,0,0,0\n0.02,1,2,3,4,5,6,7,8,9,1,0,0,0\n",
            header()
        );
        std::fs::write(&part, format!("{good}0.04,1,2,3")).unwrap();
        let r = recover(&part).unwrap();
        assert_eq!(
            r,
            Recovered {
                path: dir.path().join("d.csv"),
                samples: 2,
                dropped_bytes: 10
            }
        );
        assert_eq!(std::fs::read_to_string(&r.path).unwrap(), good);
        assert!(!part.exists());

        let part = dir.path().join("e.csv.part");
        std::fs::write(&part, format!("{}\n0,1,2\n", header())).unwrap();
        let e = recover(&part).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("e.csv.part:2: 3 fields, expected 14"),
            "{e}"
        );
        // A recording made before the orientation columns: ten fields under its header.
        let old = dir.path().join("old.csv.part");
        std::fs::write(&old, "t,q1,q2,q3,q4,q5,q6,x,y,z\n0,1,2,3,4,5,6,7,8,9\n").unwrap();
        assert_eq!(recover(&old).unwrap().samples, 1);
        std::fs::write(
            &old,
            "t,q1,q2,q3,q4,q5,q6,x,y,z\n0,1,2,3,4,5,6,7,8,9,1,0,0,0\n",
        )
        .unwrap();
        assert!(
            recover(&old)
                .unwrap_err()
                .to_string()
                .ends_with("old.csv.part:2: 14 fields, expected 10")
        );
        std::fs::write(&part, "t,q1\n").unwrap();
        assert!(matches!(
            recover(&part),
            Err(RecorderError::Corrupt { line: 1, .. })
        ));
        assert!(matches!(
            recover(&dir.path().join("e.csv")),
            Err(RecorderError::Corrupt { line: 0, .. })
        ));
    }
}
