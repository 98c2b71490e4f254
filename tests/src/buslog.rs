//! A `candump -L` log read back: frames with the kernel's receive time stamps, and the
//! CANopen traffic classes the tests look for in it (SYNC, PDOs, heartbeats, boot-ups).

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
/// other interfaces are refused (the tests log one); error frames and remote frames too.
pub fn parse_candump(text: &str, path: &Path, iface: &str) -> Result<Vec<LoggedFrame>, E2eError> {
    let mut frames = Vec::new();
    let mut first: Option<i64> = None;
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
        let time = (micros - *first.get_or_insert(micros)) as f64 * 1e-6;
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
        frames.push(LoggedFrame { time, id, data });
    }
    Ok(frames)
}

/// Time stamps of the frames with identifier `id`, in log order.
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

/// The frames strictly between the `k`-th and the next SYNC (the last one: to the end).
pub fn sync_windows(frames: &[LoggedFrame]) -> Vec<&[LoggedFrame]> {
    let starts: Vec<usize> = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.id == SYNC)
        .map(|(i, _)| i)
        .collect();
    starts
        .iter()
        .enumerate()
        .map(|(k, &s)| {
            let end = starts.get(k + 1).copied().unwrap_or(frames.len());
            &frames[s + 1..end]
        })
        .collect()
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
        let w = sync_windows(&f);
        assert_eq!(w.len(), 2);
        assert_eq!(w[0].len(), 1);
        assert!(w[1].is_empty());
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
    }
}
