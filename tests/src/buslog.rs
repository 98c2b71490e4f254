//! A `candump -L` log read back: frames with the kernel's time stamps, in time-stamp order,
//! and the CANopen traffic classes the tests look for in it (SYNC, PDOs, heartbeats,
//! boot-ups), with the matching of synchronous answers to the SYNCs they answer.

use std::path::Path;

use crate::E2eError;

/// One logged frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedFrame {
    /// Kernel time stamp, s from the first frame of the log (candump prints microseconds
    /// since the epoch; they are subtracted as integers, so nothing is lost to rounding).
    pub time: f64,
    /// 11-bit identifier.
    pub id: u32,
    /// Payload, 0 to 8 bytes.
    pub data: Vec<u8>,
}

/// The COB-ID of SYNC.
pub const SYNC: u32 = 0x080;

/// Reads `candump -L` lines: `(1702463000.123456) vcan0 181#0700080000000000`. Lines of
/// other interfaces are refused (the tests log one); error frames and remote frames too; and
/// so is a capture that lost frames (candump `-d` prints a `DROPCOUNT:` line when its socket
/// queue overflowed), since nothing it shows could then be trusted to be the whole traffic.
///
/// The frames come back in time-stamp order, not in the order candump read them: the kernel
/// stamps a frame when it queues it on the sending CPU's backlog, and on a machine with
/// several CPUs a backlog whose CPU is descheduled (a virtual CPU, typically) is drained late,
/// so the log's order can lag the time stamps by tens of milliseconds (seen: 25 ms on a
/// 2-CPU TCG guest). The time stamps keep every sender's own order.
pub fn parse_candump(text: &str, path: &Path, iface: &str) -> Result<Vec<LoggedFrame>, E2eError> {
    let mut stamped: Vec<(i64, u32, Vec<u8>)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let bad = |message: String| E2eError::Log {
            path: path.to_owned(),
            line: i + 1,
            message: format!("{message}: `{line}`"),
        };
        let line_trim = line.trim();
        if line_trim.is_empty() {
            continue;
        }
        if line_trim.starts_with("DROPCOUNT:") {
            return Err(bad(
                "the capture lost frames (candump's socket queue overflowed)".into(),
            ));
        }
        let mut parts = line_trim.split_whitespace();
        let (Some(stamp), Some(name), Some(frame), None) =
            (parts.next(), parts.next(), parts.next(), parts.next())
        else {
            return Err(bad("expected `(TIME) IFACE ID#DATA`".into()));
        };
        let micros = stamp
            .strip_prefix('(')
            .and_then(|s| s.strip_suffix(')'))
            .and_then(|s| s.split_once('.'))
            .filter(|(_, us)| us.len() == 6)
            .and_then(|(sec, us)| {
                Some(sec.parse::<i64>().ok()? * 1_000_000 + us.parse::<i64>().ok()?)
            })
            .ok_or_else(|| bad("bad time stamp (want `(SECONDS.MICROS)`)".into()))?;
        if name != iface {
            return Err(bad(format!("a frame of {name}, not {iface}")));
        }
        let (id, data) = frame
            .split_once('#')
            .ok_or_else(|| bad("no `#` in the frame".into()))?;
        if id.len() != 3 {
            return Err(bad("not a standard (11-bit) data frame".into()));
        }
        let id = u32::from_str_radix(id, 16).map_err(|e| bad(format!("identifier: {e}")))?;
        if data.len() % 2 != 0 || data.len() > 16 {
            return Err(bad("data is not 0..8 whole bytes".into()));
        }
        let data = (0..data.len())
            .step_by(2)
            .map(|k| u8::from_str_radix(&data[k..k + 2], 16))
            .collect::<Result<Vec<u8>, _>>()
            .map_err(|e| bad(format!("data: {e}")))?;
        stamped.push((micros, id, data));
    }
    // Stable: frames with equal stamps keep the log's order.
    stamped.sort_by_key(|(micros, _, _)| *micros);
    let first = stamped.first().map_or(0, |(micros, _, _)| *micros);
    Ok(stamped
        .into_iter()
        .map(|(micros, id, data)| LoggedFrame {
            time: (micros - first) as f64 * 1e-6,
            id,
            data,
        })
        .collect())
}

/// Time stamps of the frames with identifier `id`, in order.
pub fn times_of(frames: &[LoggedFrame], id: u32) -> Vec<f64> {
    frames
        .iter()
        .filter(|f| f.id == id)
        .map(|f| f.time)
        .collect()
}

/// Differences between consecutive time stamps.
pub fn intervals(times: &[f64]) -> Vec<f64> {
    times.windows(2).map(|w| w[1] - w[0]).collect()
}

/// How the frames with one identifier answer the SYNCs of a capture, when every SYNC is
/// answered by exactly one such frame, in order (a drive's synchronous TPDO) and the capture
/// went on until the last SYNC was answered.
#[derive(Debug, Clone, PartialEq)]
pub struct Answers {
    /// Answers at the start of the capture to SYNCs sent before it began (the drive was that
    /// many SYNCs behind when the capture started).
    pub early: usize,
    /// For each SYNC in the capture, the time from it to its answer, s.
    pub latency: Vec<f64>,
}

/// Matches the frames `id` to the SYNCs they answer (see [`Answers`]). The `k`-th answer after
/// the early ones answers the `k`-th SYNC, so a lost answer shows up as fewer answers than
/// SYNCs, and a lost or doubled one in the middle as an answer logged before its SYNC.
pub fn answers(frames: &[LoggedFrame], id: u32) -> Result<Answers, String> {
    let syncs = times_of(frames, SYNC);
    let replies = times_of(frames, id);
    let early = replies.len().checked_sub(syncs.len()).ok_or_else(|| {
        format!(
            "0x{id:03X}: {} frames for {} SYNCs: answers lost, or the capture ended before the \
             last SYNC was answered",
            replies.len(),
            syncs.len()
        )
    })?;
    let latency: Vec<f64> = syncs
        .iter()
        .zip(&replies[early..])
        .map(|(s, r)| r - s)
        .collect();
    if let Some(k) = latency.iter().position(|l| *l < 0.0) {
        return Err(format!(
            "0x{id:03X}: the answer to SYNC #{k} (at {:.6} s) is logged {:.3} ms before it: an \
             answer is missing or doubled before that ({early} answers to earlier SYNCs at the \
             start)",
            syncs[k],
            -latency[k] * 1e3
        ));
    }
    Ok(Answers { early, latency })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_candump_log_lines_and_names_bad_ones() {
        let text = "(1702463000.000100) vcan0 080#\n(1702463000.000350) vcan0 181#0700080000000000\n\n(1702463000.004100) vcan0 080#\n";
        let f = parse_candump(text, Path::new("x.log"), "vcan0").unwrap();
        assert_eq!(f.len(), 3);
        assert_eq!(f[1].id, 0x181);
        assert_eq!(f[1].data, vec![7, 0, 8, 0, 0, 0, 0, 0]);
        assert!(f[0].data.is_empty());
        let t = times_of(&f, SYNC);
        let d = intervals(&t);
        assert_eq!(f[0].time, 0.0);
        assert!((d[0] - 0.004).abs() < 1e-12);
        let e =
            parse_candump("(1.000000) vcan0 1X1#00\n", Path::new("x.log"), "vcan0").unwrap_err();
        assert!(e.to_string().starts_with("x.log:1: identifier"), "{e}");
        let e =
            parse_candump("(1.000000) vcan1 101#00\n", Path::new("x.log"), "vcan0").unwrap_err();
        assert!(e.to_string().contains("vcan1"), "{e}");
        let e = parse_candump("(1.000000) vcan0 101#0\n", Path::new("x.log"), "vcan0").unwrap_err();
        assert!(e.to_string().contains("whole bytes"), "{e}");
        let e = parse_candump("(1.5) vcan0 101#00\n", Path::new("x.log"), "vcan0").unwrap_err();
        assert!(e.to_string().contains("time stamp"), "{e}");
        let text = "(1.000000) vcan0 080#\nDROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 3)\n";
        let e = parse_candump(text, Path::new("x.log"), "vcan0").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("x.log:2: the capture lost frames"),
            "{e}"
        );
    }

    #[test]
    fn frames_come_back_in_time_stamp_order() {
        // Logged late: the second SYNC's RPDO, drained from a descheduled CPU's backlog.
        let text = "(10.004000) vcan0 080#\n(10.004100) vcan0 181#00\n(10.000200) vcan0 201#00\n(10.000000) vcan0 080#\n(10.004000) vcan0 77F#05\n";
        let f = parse_candump(text, Path::new("x.log"), "vcan0").unwrap();
        let order: Vec<u32> = f.iter().map(|f| f.id).collect();
        // Equal stamps (10.004000) keep the log's order.
        assert_eq!(order, [0x080, 0x201, 0x080, 0x77F, 0x181]);
        assert_eq!(f[0].time, 0.0);
        assert!((f[4].time - 0.0041).abs() < 1e-12);
    }

    fn frame(time: f64, id: u32) -> LoggedFrame {
        LoggedFrame {
            time,
            id,
            data: Vec::new(),
        }
    }

    #[test]
    fn answers_are_matched_to_their_syncs_in_order() {
        // One early answer (to a SYNC before the capture), then SYNC 0 answered late, after
        // SYNC 1, and SYNC 1 and 2 answered at once.
        let f = [
            frame(0.000, 0x181),
            frame(0.001, SYNC),
            frame(0.005, SYNC),
            frame(0.0055, 0x181),
            frame(0.006, 0x181),
            frame(0.009, SYNC),
            frame(0.0092, 0x181),
        ];
        let a = answers(&f, 0x181).unwrap();
        assert_eq!(a.early, 1);
        let ms: Vec<f64> = a.latency.iter().map(|l| (l * 1e4).round() / 10.0).collect();
        assert_eq!(ms, [4.5, 1.0, 0.2]);

        // The last SYNC unanswered: fewer answers than SYNCs.
        let e = answers(&f[1..6], 0x181).unwrap_err();
        assert!(e.contains("2 frames for 3 SYNCs"), "{e}");
        // SYNC 1's answer lost, SYNC 0's doubled: the count balances, the order does not.
        let g = [
            frame(0.001, SYNC),
            frame(0.002, 0x181),
            frame(0.003, 0x181),
            frame(0.005, SYNC),
            frame(0.009, SYNC),
            frame(0.0092, 0x181),
        ];
        let e = answers(&g, 0x181).unwrap_err();
        assert!(
            e.contains("the answer to SYNC #1 (at 0.005000 s) is logged 2.000 ms before it"),
            "{e}"
        );
    }
}
