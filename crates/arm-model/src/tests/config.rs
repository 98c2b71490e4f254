//! The shipped arm config parses to the documented values; broken variants of it fail with
//! `file:line: field: message`.

use std::path::PathBuf;
use std::time::Duration;

use super::config_dir;
use crate::{ArmConfig, ArmModel};

fn shipped_path() -> PathBuf {
    config_dir().join("manfred.toml")
}

fn shipped_text() -> String {
    std::fs::read_to_string(shipped_path()).unwrap()
}

#[test]
fn the_shipped_config_parses() {
    let c = ArmConfig::load(shipped_path()).unwrap();
    assert_eq!(c.bus.bitrate, 1_000_000);
    assert_eq!(c.bus.interface, "can0");
    assert_eq!(c.bus.cycle_rate, 250.0);
    assert_eq!(c.cycle_period(), Duration::from_millis(4));
    assert!((c.estimated_bus_load() - 0.41875).abs() < 1e-12);
    assert_eq!(c.heartbeat.master_producer, Duration::from_millis(50));
    assert_eq!(c.heartbeat.drive_timeout, Duration::from_millis(60));
    assert_eq!(c.teach.enable_timeout, Duration::from_millis(200));
    assert_eq!(c.recorder.sample_period, Duration::from_millis(20));
    assert_eq!(c.tool_frame, "tool0");
    assert!(c.urdf_path().ends_with("manfred.urdf") && c.urdf_path().exists());
    let names: Vec<&str> = c.joint_names().collect();
    assert_eq!(
        names,
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint"
        ]
    );
    let ids: Vec<u8> = c.joints.iter().map(|j| j.node_id).collect();
    assert_eq!(ids, [1, 2, 3, 4, 5, 6]);
    let j = &c.joints[0];
    assert!(
        (j.increments_per_rad - 4096.0 * 4.0 * j.gear_ratio / std::f64::consts::TAU).abs() < 1e-6
    );
    assert_eq!(
        c.joints.iter().map(|j| j.torque_max).collect::<Vec<_>>(),
        [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
    );
    // The quick-stop ramp: 10 rad/s², so 0.45 rad from 3 rad/s.
    assert!(c.joints.iter().all(|j| j.quick_stop_deceleration() == 10.0));
    assert!((j.stopping_distance(3.0) - 0.45).abs() < 1e-12);
    let mut without = j.clone();
    without.quick_stop_deceleration = None;
    assert_eq!(without.quick_stop_deceleration(), j.acceleration_max);
    // Friction: viscous plus smoothed Coulomb, opposing motion.
    assert!((j.friction_torque(0.5, 0.01) - (2.0 * 0.5 + 3.0 * 50f64.tanh())).abs() < 1e-12);
    assert_eq!(j.friction_torque(0.0, 0.0), 0.0);
    assert_eq!(j.friction_torque(-1.0, 0.0), -5.0);

    // The model built from it carries the config's limits, not the URDF's.
    let model: ArmModel = ArmModel::from_config(&c).unwrap();
    assert_eq!(model.limits()[2].upper, 2.9670597283903604);
    assert_eq!(model.limits()[0].upper, std::f64::consts::PI);
    let home: crate::Joints = c.home_position().unwrap();
    assert_eq!(home, super::home());
    model.check_limits(&home).unwrap();
    assert!(c.home_position::<5>().is_none());
}

/// 1-based line of the first occurrence of `needle` in `text`.
fn line_of(text: &str, needle: &str) -> usize {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("`{needle}` not in the text"));
    text[..at].matches('\n').count() + 1
}

/// Replace `from` (which must occur exactly once) by `to` in the shipped config and expect
/// `<path>:<line of at_line>: <field>: <message>` where the message contains `message`.
#[track_caller]
fn check(from: &str, to: &str, at_line: &str, field: &str, message: &str) {
    let text = shipped_text();
    assert_eq!(text.matches(from).count(), 1, "`{from}` must occur once");
    let broken = text.replacen(from, to, 1);
    let err = ArmConfig::from_toml_str(&broken, &shipped_path())
        .unwrap_err()
        .to_string();
    let want = format!(
        "{}:{}: {field}: ",
        shipped_path().display(),
        line_of(&broken, at_line)
    );
    assert!(err.starts_with(&want), "expected `{want}...`, got `{err}`");
    assert!(err.contains(message), "expected `{message}` in `{err}`");
}

#[test]
fn broken_configs_name_file_line_and_field() {
    check(
        "node_id = 3",
        "node_id = 1",
        "node_id = 1\nincrements_per_rad = 260759.4587617613\ngear_ratio = 100.0\nrated_torque = 100.0\nposition_min = -2.96",
        "joints[2].node_id",
        "1 is already the node id of joints[0] (`shoulder_pan_joint`)",
    );
    check(
        "node_id = 5",
        "node_id = 0",
        "node_id = 0",
        "joints[4].node_id",
        "0 is not in 1..=127",
    );
    check(
        "node_id = 6",
        "node_id = 300",
        "node_id = 300",
        "joints[5].node_id",
        "expected u8",
    );
    check(
        "node_id = 4",
        "node_id = \"four\"",
        "node_id = \"four\"",
        "joints[3].node_id",
        "invalid type: string \"four\"",
    );
    check(
        "name = \"elbow_joint\"",
        "name = \"elbow\"",
        "name = \"elbow\"",
        "joints[2].name",
        "`elbow` is not joint 3 of manfred.urdf (that is `elbow_joint`)",
    );
    check(
        "interface = \"can0\"",
        "interface = \"can0\"\ncolour = \"red\"",
        "colour",
        "bus.colour",
        "unknown field `colour`",
    );
    check(
        "cycle_rate = 250.0",
        "cycle_rate = 600.0",
        "cycle_rate = 600.0",
        "bus.cycle_rate",
        "600 Hz with 6 drives needs about 100 % of a 1000000 bit/s bus",
    );
    check(
        "cycle_rate = 250.0",
        "cycle_rate = \"fast\"",
        "cycle_rate = \"fast\"",
        "bus.cycle_rate",
        "invalid type: string \"fast\", expected f64",
    );
    check(
        "bitrate = 1_000_000",
        "bitrate = 300_000",
        "bitrate = 300_000",
        "bus.bitrate",
        "300000 bit/s is not a CiA 301 bit rate",
    );
    check(
        "drive_timeout = 0.060",
        "drive_timeout = 0.020",
        "drive_timeout = 0.020",
        "heartbeat.drive_timeout",
        "must be longer than drive_producer",
    );
    check(
        "drive_producer = 0.020",
        "drive_producer = 0.0205",
        "drive_producer = 0.0205",
        "heartbeat.drive_producer",
        "must be a whole number of milliseconds",
    );
    check(
        "enable_timeout = 0.200",
        "enable_timeout = -1.0",
        "enable_timeout = -1.0",
        "teach.enable_timeout",
        "-1 is not a duration",
    );
    check(
        "damping = [2.0, 2.0, 1.5, 0.3, 0.3, 0.2]",
        "damping = [2.0, 2.0, 1.5, 0.3, 0.3]",
        "damping = [",
        "teach.damping",
        "5 values for 6 joints",
    );
    check(
        "damping = [2.0, 2.0, 1.5, 0.3, 0.3, 0.2]",
        "damping = [2.0, 2.0, 1.5, -0.3, 0.3, 0.2]",
        "damping = [",
        "teach.damping[3]",
        "must be a non-negative damping",
    );
    check(
        "friction_compensation = 0.8",
        "friction_compensation = 1.5",
        "friction_compensation = 1.5",
        "teach.friction_compensation",
        "must be in 0..=1",
    );
    check(
        "sample_period = 0.020",
        "sample_period = 0.001",
        "sample_period = 0.001",
        "recorder.sample_period",
        "shorter than the control cycle (0.004 s)",
    );
    check(
        "coulomb_friction = 0.6",
        "coulomb_friction = -0.6",
        "coulomb_friction = -0.6",
        "joints[5].coulomb_friction",
        "-0.6: must be non-negative",
    );
    check(
        "position_max = 2.9670597283903604\nvelocity_max",
        "position_max = 3.5\nvelocity_max",
        "position_max = 3.5",
        "joints[2].position_max",
        "3.5 is beyond the URDF's limit upper = 3.14159",
    );
    check(
        "acceleration_max = 4.0\ntorque_max = 150.0\nfollowing_error_window = 0.05\nviscous_friction = 1.5",
        "acceleration_max = 4.0\ntorque_max = 200.0\nfollowing_error_window = 0.05\nviscous_friction = 1.5",
        "torque_max = 200.0",
        "joints[2].torque_max",
        "200 is beyond the URDF's limit effort = 150",
    );
    check(
        "coulomb_friction = 0.6\nquick_stop_deceleration = 10.0",
        "coulomb_friction = 0.6\nquick_stop_deceleration = 0.0",
        "quick_stop_deceleration = 0.0",
        "joints[5].quick_stop_deceleration",
        "0: must be positive",
    );
    check(
        "rated_torque = 100.0\nposition_min = -2.96",
        "rated_torque = 0.0\nposition_min = -2.96",
        "rated_torque = 0.0",
        "joints[2].rated_torque",
        "0: must be positive",
    );
    check(
        "home = [0.0, -1.5707963267948966",
        "home = [4.0, -1.5707963267948966",
        "home = [4.0",
        "home[0]",
        "4 rad is outside `shoulder_pan_joint`'s limits",
    );
    check(
        "urdf = \"manfred.urdf\"",
        "urdf = \"nope.urdf\"",
        "urdf = \"nope.urdf\"",
        "urdf",
        "nope.urdf: No such file",
    );
    check(
        "tool_frame = \"tool0\"",
        "tool_frame = \"wrist_2_link\"",
        "tool_frame = ",
        "tool_frame",
        "joint `wrist_3_joint` moves a branch off the chain from `base_link` to `wrist_2_link`",
    );
    check(
        "tool_frame = \"tool0\"",
        "tool_frame = \"tool9\"",
        "tool_frame = ",
        "tool_frame",
        "tool link `tool9` is not defined",
    );
}

#[test]
fn missing_and_syntax_errors_are_located_too() {
    let text = shipped_text();
    // The last joint without its gear ratio: reported at its table with the field's name.
    let at = text.rfind("gear_ratio = 100.0\n").unwrap();
    let broken = format!(
        "{}{}",
        &text[..at],
        &text[at + "gear_ratio = 100.0\n".len()..]
    );
    let err = ArmConfig::from_toml_str(&broken, &shipped_path())
        .unwrap_err()
        .to_string();
    let last_table = broken[..at].rfind("[[joints]]").unwrap();
    let line = broken[..last_table].matches('\n').count() + 1;
    assert!(
        err.starts_with(&format!(
            "{}:{line}: joints[5].gear_ratio: missing field `gear_ratio`",
            shipped_path().display()
        )),
        "{err}"
    );
    // One drive short of the URDF's six joints.
    let last = text.rfind("[[joints]]").unwrap();
    let err = ArmConfig::from_toml_str(&text[..last], &shipped_path())
        .unwrap_err()
        .to_string();
    let line = line_of(&text, "[[joints]]");
    assert!(
        err.starts_with(&format!(
            "{}:{line}: joints: 5 joints listed, manfred.urdf has 6 moving joints",
            shipped_path().display()
        )),
        "{err}"
    );
    let broken = text.replacen("cycle_rate = 250.0", "cycle_rate = = 250.0", 1);
    let err = ArmConfig::from_toml_str(&broken, &shipped_path())
        .unwrap_err()
        .to_string();
    let line = line_of(&broken, "cycle_rate = =");
    assert!(
        err.starts_with(&format!("{}:{line}: ", shipped_path().display())),
        "{err}"
    );
    let err = ArmConfig::load("/nonexistent/arm.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("cannot read /nonexistent/arm.toml: No such file"),
        "{err}"
    );
}

#[test]
fn a_config_and_its_urdf_load_from_text_with_no_file_behind_them() {
    // A name in a folder that does not exist: nothing may be read from it.
    let name = PathBuf::from("/nonexistent-marcha-test/built-in/manfred.toml");
    let urdf = std::fs::read_to_string(config_dir().join("manfred.urdf")).unwrap();
    let c = ArmConfig::from_texts(&shipped_text(), &name, &urdf).unwrap();
    assert_eq!(c.source(), name);
    let from_text: ArmModel<6> = ArmModel::from_config(&c).unwrap();
    let from_file: ArmModel<6> =
        ArmModel::from_config(&ArmConfig::load(shipped_path()).unwrap()).unwrap();
    let q = c.home_position::<6>().unwrap();
    assert_eq!(from_text.tool_position(&q), from_file.tool_position(&q));
    assert_eq!(from_text.limits(), from_file.limits());
    // A broken URDF text is the config's `urdf` field, named by the config's name.
    let err = ArmConfig::from_texts(&shipped_text(), &name, "<robot")
        .unwrap_err()
        .to_string();
    let line = line_of(&shipped_text(), "urdf = ");
    assert!(
        err.starts_with(&format!("{}:{line}: urdf: ", name.display())),
        "{err}"
    );
}

#[test]
fn the_tool_speed_is_the_reduced_speed_unless_the_file_says_otherwise() {
    let c = ArmConfig::load(shipped_path()).unwrap();
    assert_eq!(c.safety.tool_speed_max, crate::REDUCED_TOOL_SPEED);
    assert_eq!(crate::REDUCED_TOOL_SPEED, 0.25);
    // Without the table: the same default.
    let text = shipped_text();
    let at = text.find("[safety]").unwrap();
    let end = at + text[at..].find("\n\n").unwrap();
    let without = format!("{}{}", &text[..at], &text[end..]);
    let c = ArmConfig::from_toml_str(&without, &shipped_path()).unwrap();
    assert_eq!(c.safety.tool_speed_max, 0.25);
    // Faster by choice, and a bad value named at its line.
    let faster = text.replace("tool_speed_max = 0.25", "tool_speed_max = 1.0");
    let c = ArmConfig::from_toml_str(&faster, &shipped_path()).unwrap();
    assert_eq!(c.safety.tool_speed_max, 1.0);
    let bad = text.replace("tool_speed_max = 0.25", "tool_speed_max = -1.0");
    let err = ArmConfig::from_toml_str(&bad, &shipped_path())
        .unwrap_err()
        .to_string();
    let line = line_of(&text, "tool_speed_max = ");
    assert_eq!(
        err,
        format!(
            "{}:{line}: safety.tool_speed_max: -1: must be a positive speed in m/s",
            shipped_path().display()
        )
    );
}

#[test]
fn the_payload_is_parsed_into_the_model_and_each_bad_field_is_named() {
    use nalgebra::Vector3;
    let text = shipped_text();
    let c = ArmConfig::load(shipped_path()).unwrap();
    let p = c.payload.unwrap();
    assert_eq!((p.mass, p.com), (0.0, [0.0; 3]));
    // A payload of 2 kg, 5 cm out along the tool's z: the model built from the file carries
    // it, and g(q) grows by J^T of its weight.
    let loaded = text
        .replace("mass = 0.0 ", "mass = 2.0 ")
        .replace("com = [0.0, 0.0, 0.0]", "com = [0.0, 0.0, 0.05]");
    let c2 = ArmConfig::from_toml_str(&loaded, &shipped_path()).unwrap();
    let p2 = c2.payload.unwrap();
    assert_eq!((p2.mass, p2.com), (2.0, [0.0, 0.0, 0.05]));
    let bare: ArmModel = ArmModel::from_config(&c).unwrap();
    let with: ArmModel = ArmModel::from_config(&c2).unwrap();
    assert_eq!(
        with.dynamics().payload(),
        Some(&crate::Payload::point(2.0, Vector3::new(0.0, 0.0, 0.05)))
    );
    let q = super::home();
    let extra = with.dynamics().gravity_torques(&q) - bare.dynamics().gravity_torques(&q);
    assert!(extra.norm() > 1.0, "2 kg changed g(q) by only {extra}");
    // No table: no payload. The com may be left out (the tool frame's origin).
    let at = text.find("[payload]").unwrap();
    let end = at + text[at..].find("\n\n").unwrap();
    let without = format!("{}{}", &text[..at], &text[end..]);
    let c3 = ArmConfig::from_toml_str(&without, &shipped_path()).unwrap();
    assert!(c3.payload.is_none());
    let m3: ArmModel = ArmModel::from_config(&c3).unwrap();
    assert!(m3.dynamics().payload().is_none());
    let no_com = text.replace("com = [0.0, 0.0, 0.0]  # m", "# m");
    let c4 = ArmConfig::from_toml_str(&no_com, &shipped_path()).unwrap();
    assert_eq!(c4.payload.unwrap().com, [0.0; 3]);

    // Each bad field, at its line.
    check(
        "mass = 0.0 ",
        "mass = -1.0 ",
        "mass = -1.0",
        "payload.mass",
        "-1: must be a finite, non-negative mass in kg",
    );
    check(
        "mass = 0.0 ",
        "mass = nan ",
        "mass = nan",
        "payload.mass",
        "NaN: must be a finite, non-negative mass in kg",
    );
    check(
        "com = [0.0, 0.0, 0.0]",
        "com = [0.0, inf, 0.0]",
        "com = [0.0, inf",
        "payload.com[1]",
        "inf: must be a finite distance in m",
    );
    check(
        "com = [0.0, 0.0, 0.0]",
        "com = [0.0, 0.0, 50.0]",
        "com = [0.0, 0.0, 50.0]",
        "payload.com",
        "50.0000 m from the tool frame: beyond 1 m",
    );
    check(
        "com = [0.0, 0.0, 0.0]",
        "com = [0.0, 0.0]",
        "com = [0.0, 0.0]",
        "payload.com",
        "expected an array of length 3",
    );
    check(
        "mass = 0.0 ",
        "mass = 0.0 \nweight = 1.0\n",
        "weight = 1.0",
        "payload.weight",
        "unknown field `weight`",
    );
    // Beyond the joints' torque capacity: named with the joint that cannot hold it.
    check(
        "mass = 0.0 ",
        "mass = 500.0 ",
        "mass = 500.0",
        "payload.mass",
        "500 kg: holding it at the home pose takes",
    );
    // A sensible tool passes the capacity check.
    let tool = text.replace("mass = 0.0 ", "mass = 3.0 ");
    ArmConfig::from_toml_str(&tool, &shipped_path()).unwrap();
}

#[test]
fn encoders_and_homing_settings_parse_and_bad_ones_name_the_joint() {
    use crate::homing::{Encoder, INDEX_POSITIVE};
    let c = ArmConfig::load(shipped_path()).unwrap();
    for (j, h) in c.joints.iter().zip(&c.home) {
        assert_eq!(j.encoder, Encoder::Incremental, "{}", j.name);
        let homing = j.homing.as_ref().unwrap();
        assert_eq!(homing.method, INDEX_POSITIVE);
        assert!((homing.offset - (h + 0.05)).abs() < 1e-3, "{}", j.name);
        assert_eq!(homing.timeout, Duration::from_secs(10));
    }
    let last = "coulomb_friction = 0.6\nquick_stop_deceleration = 10.0\nencoder = \"incremental\"\n[joints.homing]\nmethod = 34\nsearch_speed = 0.2\nzero_speed = 0.1\nacceleration = 1.0\noffset = 0.05\ntimeout = 10.0\n";
    let bad = |from: &str, to: &str, line: &str, field: &str, message: &str| {
        check(last, &last.replace(from, to), line, field, message)
    };
    bad(
        "encoder = \"incremental\"",
        "encoder = \"optical\"",
        "encoder = \"optical\"",
        "joints[5].encoder",
        "unknown variant `optical`, expected `incremental` or `absolute`",
    );
    bad(
        "offset = 0.05",
        "offset = 4.0",
        "offset = 4.0",
        "joints[5].homing.offset",
        "within the joint's limits",
    );
    bad(
        "timeout = 10.0",
        "timeout = 0.000",
        "timeout = 0.000",
        "joints[5].homing.timeout",
        "must be positive",
    );
    bad(
        "method = 34",
        "method = 36",
        "method = 36",
        "joints[5].homing.method",
        "36 is not a CiA 402 homing method",
    );
    bad(
        "zero_speed = 0.1",
        "zero_speed = 9.0",
        "zero_speed = 9.0",
        "joints[5].homing.zero_speed",
        "at most velocity_max",
    );
    bad(
        "acceleration = 1.0",
        "acceleration = -1.0",
        "acceleration = -1.0",
        "joints[5].homing.acceleration",
        "must be a positive acceleration",
    );
    // An absolute joint needs no homing table; an incremental one (also by default) does.
    let text = shipped_text();
    let tail = "coulomb_friction = 0.6\nquick_stop_deceleration = 10.0\n";
    let absolute = text.replacen(last, &format!("{tail}encoder = \"absolute\"\n"), 1);
    let c = ArmConfig::from_toml_str(&absolute, &shipped_path()).unwrap();
    assert_eq!(c.joints[5].encoder, Encoder::Absolute);
    assert!(c.joints[5].homing.is_none());
    let by_default = text.replacen(last, tail, 1);
    let err = ArmConfig::from_toml_str(&by_default, &shipped_path())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(": joints[5].homing: missing: an incremental encoder (the default"),
        "{err}"
    );
}
