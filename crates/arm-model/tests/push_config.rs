//! The `[push]` table of the arm description: read as shipped, defaults when absent, and
//! each bad value named by file, line and field.

#![allow(clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use arm_model::{ArmConfig, PushConfig};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/arm")
}

fn texts() -> (String, String) {
    (
        std::fs::read_to_string(root().join("manfred.toml")).unwrap(),
        std::fs::read_to_string(root().join("manfred.urdf")).unwrap(),
    )
}

fn parse(text: &str) -> Result<ArmConfig, arm_model::ConfigError> {
    let (_, urdf) = texts();
    ArmConfig::from_texts(text, Path::new("arm.toml"), &urdf)
}

#[test]
fn the_shipped_push_table_is_read_and_an_absent_one_is_the_default() {
    let (text, _) = texts();
    let c = parse(&text).unwrap();
    assert!(c.push.enabled);
    assert_eq!(c.push.torque, vec![12.0, 12.0, 8.0, 2.5, 2.5, 2.5]);
    assert_eq!(c.push.rest_time, Duration::from_millis(300));
    assert_eq!(c.push.time, Duration::from_millis(50));
    let start = text.find("[push]").unwrap();
    let end = start + text[start..].find("[[joints]]").unwrap();
    let without = format!("{}{}", &text[..start], &text[end..]);
    assert_eq!(parse(&without).unwrap().push, PushConfig::default());
}

#[test]
fn bad_push_values_name_the_line_and_field() {
    let (text, _) = texts();
    for (from, to, field) in [
        (
            "torque = [12.0, 12.0, 8.0, 2.5, 2.5, 2.5]",
            "torque = [12.0, 12.0, 8.0]",
            "push.torque",
        ),
        (
            "torque = [12.0, 12.0, 8.0, 2.5, 2.5, 2.5]",
            "torque = [12.0, 12.0, 8.0, 2.5, -2.5, 2.5]",
            "push.torque",
        ),
        ("rest_speed = 0.02", "rest_speed = 0.0", "push.rest_speed"),
        ("max_time = 10.0", "max_time = 0.0", "push.max_time"),
        // 0.5 s is 125 control cycles at 250 Hz: beyond the driver's ring of estimates.
        ("time = 0.05 ", "time = 0.5 ", "push.time"),
        (
            "tool_speed_max = 1.0 #",
            "tool_speed_max = -1.0 #",
            "push.tool_speed_max",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        let e = parse(&text.replacen(from, to, 1)).unwrap_err().to_string();
        let line = text[..text.find(from).unwrap()].lines().count() + 1;
        assert!(
            e.starts_with(&format!("arm.toml:{line}: {field}")),
            "{to}: {e}"
        );
    }
}
