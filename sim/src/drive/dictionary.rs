//! The object dictionary of a simulated drive: the CiA 301 communication area (identity,
//! heartbeats, PDO parameters with the power-on mapping of the bus contract, as
//! `canopen::cia402::process_data` defines it) and the EPOS-like CiA 402 objects, with their
//! power-on values from the arm's config.

use canopen::cia402::{Mode, device, typical_pdos};
use canopen::od::comm::{self, CommProfile, Identity};
use canopen::pdo::PdoCobId;
use canopen::{Access, Entry, NodeId, Object, ObjectAddr, ObjectDictionary, Value};

use crate::config::{JointSim, SimConfig};

/// Addresses of the CiA 402 objects the drives have (the canopen crate's, which also has
/// the three only this drive implements: 0x6007, 0x6062, 0x60F4).
pub use canopen::cia402::obj;

/// 0x1000 of a CiA 402 servo drive.
pub use canopen::cia402::DEVICE_TYPE_SERVO;
/// 0x1008.
pub const DEVICE_NAME: &str = "Marcha simulated servo drive";
/// 0x1018:01: no CiA vendor id is claimed for a simulator.
pub const VENDOR_ID: u32 = 0x0000_0000;
/// 0x1018:02.
pub const PRODUCT_CODE: u32 = 0x4D53_0402;
/// Modes the drives support (0x6502): homing, CSP, CSV, CST.
pub const MODES: [Mode; 4] = [
    Mode::Homing,
    Mode::CyclicSyncPosition,
    Mode::CyclicSyncVelocity,
    Mode::CyclicSyncTorque,
];

fn u32_sat(x: f64) -> u32 {
    if x.is_nan() {
        0
    } else {
        x.round().clamp(0.0, f64::from(u32::MAX)) as u32
    }
}

fn u16_sat(x: f64) -> u16 {
    if x.is_nan() {
        0
    } else {
        x.round().clamp(0.0, f64::from(u16::MAX)) as u16
    }
}

/// Changes entry `addr` of `od` in place (nothing if it has none).
fn edit(od: &mut ObjectDictionary, addr: ObjectAddr, change: impl FnOnce(&mut Entry)) {
    let Some(mut o) = od.object(addr.index.0).cloned() else {
        return;
    };
    if let Some(e) = o.entries.get_mut(&addr.sub.0) {
        change(e);
    }
    od.insert(addr.index.0, o);
}

/// Sets the default of an entry too, so a reset and the EDS keep the value.
fn set_default(od: &mut ObjectDictionary, addr: ObjectAddr, value: Value) {
    edit(od, addr, |e| {
        // A node-relative default (a COB-ID) keeps its base, with the new flag bits.
        if let (Some(base), Value::U32(v)) = (e.node_base, &value) {
            e.node_base = Some((base & 0x7FF) | (v & !0x7FF));
        }
        e.default = value.clone();
        e.value = value;
    });
}

/// The dictionary of the drive of `joint` (index into `config.joints`).
pub fn build(config: &SimConfig, joint: &JointSim, serial: u32) -> ObjectDictionary {
    let node: NodeId = joint.node_id;
    let profile = CommProfile {
        device_type: DEVICE_TYPE_SERVO,
        device_name: DEVICE_NAME.into(),
        hardware_version: "sim".into(),
        software_version: env!("CARGO_PKG_VERSION").into(),
        identity: Identity {
            vendor_id: VENDOR_ID,
            product_code: PRODUCT_CODE,
            revision: 1,
            serial,
        },
        heartbeat_ms: u16_sat(config.drive_heartbeat.as_secs_f64() * 1000.0),
        consumer_entries: 4,
        rpdos: 4,
        tpdos: 4,
    };
    let s = &joint.scale;
    let mut od = device::dictionary(node, &profile, &MODES, u32_sat(s.rated_torque() * 1000.0));
    // The master's heartbeat is consumed from power-on (monitoring starts with its first
    // beat, so a bus without a master is not an error).
    let master_ms = u16_sat(config.master_timeout.as_secs_f64() * 1000.0);
    set_default(
        &mut od,
        ObjectAddr::new(comm::CONSUMER_HEARTBEAT, 1),
        Value::U32((u32::from(config.master_node.get()) << 16) | u32::from(master_ms)),
    );
    // Power-on PDOs: the bus contract's mapping (the one the master writes at bring-up),
    // valid, with its COB-IDs (TPDOs with bit 30, "no RTR": the drives answer no remote
    // request) and transmission type.
    for setup in typical_pdos() {
        let comm = |sub| ObjectAddr::new(setup.pdo.comm_index(), sub);
        let map = |sub| ObjectAddr::new(setup.pdo.mapping_index(), sub);
        if let Some(cob) = setup.cob_id.or_else(|| setup.pdo.default_cob_id(node)) {
            let entry = PdoCobId::for_pdo(setup.pdo, cob, true);
            set_default(&mut od, comm(1), Value::U32(entry.to_u32()));
        }
        set_default(&mut od, comm(2), Value::U8(setup.transmission.code()));
        for (s, e) in (1u8..).zip(&setup.mapping) {
            set_default(&mut od, map(s), Value::U32(e.to_u32()));
        }
        set_default(&mut od, map(0), Value::U8(setup.mapping.len() as u8));
    }

    // The CiA 402 objects are the canopen crate's set; these are this drive's power-on values
    // (from the joint's config, in drive units).
    let speed = s.speed_limit_to_drive(joint.velocity_max);
    let (period, index) = interpolation(config.interpolation_period);
    for (addr, value) in [
        (
            obj::FOLLOWING_ERROR_WINDOW,
            Value::U32(u32_sat(
                joint.following_error_window * s.increments_per_rad(),
            )),
        ),
        (
            obj::FOLLOWING_ERROR_TIMEOUT,
            Value::U16(u16_sat(
                joint.following_error_timeout.as_secs_f64() * 1000.0,
            )),
        ),
        (
            obj::MAX_TORQUE,
            Value::U16(u16_sat(joint.torque_max / s.rated_torque() * 1000.0)),
        ),
        (
            obj::TARGET_POSITION,
            Value::I32(s.position_to_drive(config.start_of(joint))),
        ),
        (
            obj::SOFTWARE_LIMIT_MIN,
            Value::I32(s.position_to_drive(joint.position_min)),
        ),
        (
            obj::SOFTWARE_LIMIT_MAX,
            Value::I32(s.position_to_drive(joint.position_max)),
        ),
        (obj::MAX_PROFILE_VELOCITY, Value::U32(speed)),
        (obj::MAX_MOTOR_SPEED, Value::U32(speed)),
        (
            obj::QUICK_STOP_DECELERATION,
            Value::U32(s.acceleration_to_drive(joint.quick_stop_deceleration)),
        ),
        (obj::INTERPOLATION_PERIOD, Value::U8(period)),
        (obj::INTERPOLATION_INDEX, Value::I8(index)),
    ] {
        set_default(&mut od, addr, value);
    }
    // This drive's narrower ranges and access: fault reactions 0..=2 only (no current or
    // voltage limit stop), a non-zero quick stop deceleration, interpolation periods of 1 µs
    // to 255 ms; the rated torque is the joint's (read-only); 0x6065 is mappable, 0x607F not.
    let range =
        |low: i128, high: i128| move |e: &mut Entry| (e.low, e.high) = (Some(low), Some(high));
    edit(&mut od, obj::FAULT_REACTION_OPTION, range(0, 2));
    edit(&mut od, obj::FOLLOWING_ERROR_WINDOW, |e| {
        e.pdo_mappable = true
    });
    edit(&mut od, obj::RATED_TORQUE, |e| e.access = Access::Ro);
    edit(&mut od, obj::MAX_PROFILE_VELOCITY, |e| {
        e.pdo_mappable = false
    });
    edit(
        &mut od,
        obj::QUICK_STOP_DECELERATION,
        range(1, i128::from(u32::MAX)),
    );
    edit(&mut od, obj::INTERPOLATION_INDEX, range(-6, 0));
    edit(&mut od, obj::SUPPORTED_MODES, |e| e.access = Access::Ro);
    // The objects only this drive has.
    let var = |od: &mut ObjectDictionary, addr: ObjectAddr, e: Entry| {
        od.insert(addr.index.0, Object::var(e));
    };
    var(
        &mut od,
        obj::ABORT_CONNECTION,
        Entry::new("Abort connection option code", Value::I16(1)).limits(0, 3),
    );
    // Homing (mode 6): method, speeds, acceleration and home offset, in drive units; the
    // power-on method is 37 (the current position is home) until the master writes its own.
    var(
        &mut od,
        obj::HOME_OFFSET,
        Entry::new("Home offset", Value::I32(0)),
    );
    var(
        &mut od,
        obj::HOMING_METHOD,
        Entry::new("Homing method", Value::I8(37)),
    );
    od.insert(
        obj::HOMING_SPEED_SWITCH.index.0,
        Object::record(
            "Homing speeds",
            canopen::od::ObjectKind::Array,
            vec![
                Entry::new("Speed during search for switch", Value::U32(speed / 10)),
                Entry::new("Speed during search for zero", Value::U32(speed / 100)),
            ],
        ),
    );
    var(
        &mut od,
        obj::HOMING_ACCELERATION,
        Entry::new("Homing acceleration", Value::U32(speed)),
    );
    var(
        &mut od,
        obj::POSITION_DEMAND,
        Entry::new("Position demand value", Value::I32(0))
            .ro()
            .mappable(),
    );
    var(
        &mut od,
        obj::FOLLOWING_ERROR_ACTUAL,
        Entry::new("Following error actual value", Value::I32(0))
            .ro()
            .mappable(),
    );
    od
}

/// A period as 0x60C2 (value, power of ten): whole milliseconds when they fit, else
/// hundreds of microseconds... down to microseconds.
fn interpolation(period: std::time::Duration) -> (u8, i8) {
    let us = period.as_micros();
    for (index, unit) in [(-3i8, 1000u128), (-4, 100), (-5, 10), (-6, 1)] {
        if us.is_multiple_of(unit) && us / unit <= 255 && us / unit > 0 {
            return ((us / unit) as u8, index);
        }
    }
    (0, -3)
}

impl SimConfig {
    /// The start position of `joint`.
    fn start_of(&self, joint: &JointSim) -> f64 {
        self.joints
            .iter()
            .position(|j| j.node_id == joint.node_id)
            .map_or(0.0, |i| self.start[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_period_encodes() {
        use std::time::Duration;
        assert_eq!(interpolation(Duration::from_millis(4)), (4, -3));
        assert_eq!(interpolation(Duration::from_micros(2500)), (25, -4));
        assert_eq!(interpolation(Duration::from_micros(1)), (1, -6));
    }
}
