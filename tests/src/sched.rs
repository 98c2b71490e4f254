//! How long a process ran and how long it waited, runnable, for a CPU: the kernel's scheduler
//! statistics (`/proc/PID/task/*/schedstat`, nanoseconds), summed over its threads. The bus
//! tests print them beside their timing figures, so a run with late frames says whether the
//! machine starved the processes (a TCG guest on a busy host does) or the code was slow.

use std::io;
use std::path::PathBuf;
use std::time::Duration;

use crate::E2eError;

/// Linux's "no such process": what reading a thread's `schedstat` gives while it exits.
const ESRCH: i32 = 3;

/// CPU time and run-queue wait of one process so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SchedTimes {
    /// Time on a CPU, all threads.
    pub ran: Duration,
    /// Time runnable but waiting for a CPU, all threads.
    pub waited: Duration,
}

impl SchedTimes {
    /// The process `pid`'s times, summed over the threads it has now.
    pub fn of(pid: u32) -> Result<SchedTimes, E2eError> {
        let mut total = SchedTimes::default();
        for dir in threads(pid)? {
            let path = dir.join("schedstat");
            let text = match std::fs::read_to_string(&path) {
                Ok(t) => t,
                // The thread ended since the listing: gone (ENOENT), or ending while read
                // (ESRCH, which std has no kind for).
                Err(e)
                    if e.kind() == io::ErrorKind::NotFound || e.raw_os_error() == Some(ESRCH) =>
                {
                    continue;
                }
                Err(source) => {
                    return Err(E2eError::Io {
                        path,
                        op: "read",
                        source,
                    });
                }
            };
            let t = SchedTimes::parse(&text).ok_or_else(|| E2eError::Log {
                path: path.clone(),
                line: 1,
                message: format!("expected `RUN_NS WAIT_NS SLICES`: `{}`", text.trim_end()),
            })?;
            total.ran += t.ran;
            total.waited += t.waited;
        }
        Ok(total)
    }

    /// This process's times.
    pub fn of_self() -> Result<SchedTimes, E2eError> {
        SchedTimes::of(std::process::id())
    }

    /// One `schedstat` line: `RUN_NS WAIT_NS SLICES`.
    fn parse(text: &str) -> Option<SchedTimes> {
        let mut fields = text.split_whitespace().map(str::parse::<u64>);
        let ran = fields.next()?.ok()?;
        let waited = fields.next()?.ok()?;
        Some(SchedTimes {
            ran: Duration::from_nanos(ran),
            waited: Duration::from_nanos(waited),
        })
    }

    /// What accrued since `earlier` (zero where a thread that ended took its share along).
    pub fn since(&self, earlier: &SchedTimes) -> SchedTimes {
        SchedTimes {
            ran: self.ran.saturating_sub(earlier.ran),
            waited: self.waited.saturating_sub(earlier.waited),
        }
    }

    /// `ran 41.0 %, waited 12.5 %` of one CPU over `span`.
    pub fn percent_of(&self, span: Duration) -> String {
        let p = |d: Duration| 100.0 * d.as_secs_f64() / span.as_secs_f64().max(1e-9);
        format!(
            "ran {:.1} %, waited runnable {:.1} %",
            p(self.ran),
            p(self.waited)
        )
    }
}

/// The `/proc/PID/task/TID` directories of the process `pid`'s threads, as they are now.
pub fn threads(pid: u32) -> Result<Vec<PathBuf>, E2eError> {
    let dir = PathBuf::from(format!("/proc/{pid}/task"));
    let io_err = |source| E2eError::Io {
        path: dir.clone(),
        op: "list threads",
        source,
    };
    std::fs::read_dir(&dir)
        .map_err(io_err)?
        .map(|entry| entry.map(|e| e.path()).map_err(io_err))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_schedstat_lines_and_this_process() {
        let t = SchedTimes::parse("166873 2273522 2\n").unwrap();
        assert_eq!(t.ran, Duration::from_nanos(166_873));
        assert_eq!(t.waited, Duration::from_nanos(2_273_522));
        assert_eq!(SchedTimes::parse("12 x 3"), None);
        assert_eq!(SchedTimes::parse("12"), None);

        // The kernel adds a running thread's time at its scheduler ticks, so a few
        // milliseconds of work may not show yet: work until it does, for at most 2 s.
        let before = SchedTimes::of_self().unwrap();
        let start = std::time::Instant::now();
        let mut x = 0u64;
        let mut after = before;
        while after.since(&before).ran == Duration::ZERO && start.elapsed().as_secs() < 2 {
            for i in 0..1_000_000u64 {
                x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(i));
            }
            after = SchedTimes::of_self().unwrap();
        }
        assert!(
            after.since(&before).ran > Duration::ZERO,
            "{before:?} {after:?} after {:?} of work",
            start.elapsed()
        );
        assert_eq!(
            SchedTimes {
                ran: Duration::from_millis(410),
                waited: Duration::from_millis(125)
            }
            .percent_of(Duration::from_secs(1)),
            "ran 41.0 %, waited runnable 12.5 %"
        );
        let e = SchedTimes::of(u32::MAX).unwrap_err();
        assert!(e.to_string().contains("/proc/4294967295/task"), "{e}");
    }
}
