//! The load the simulated tool really carries (`SimConfig::payload`): the arm description's
//! unless set, in the plant's gravity, and what a cleared fault returns to.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use arm_model::{ArmConfig, ArmModel, Payload, PayloadConfig};
use common::Rig;
use nalgebra::Vector3;
use sim::{Fault, SimConfig};

fn tool() -> Payload {
    Payload::point(1.5, Vector3::new(0.0, 0.0, 0.06))
}

#[test]
fn the_simulated_tool_carries_the_described_payload_unless_told_otherwise() {
    // The description's [payload] (0 kg as shipped): the plant is the model.
    let (config, model) = common::config();
    assert_eq!(config.payload.map(|p| p.mass), Some(0.0));
    let rig = Rig::new();
    let q = *rig.sim.plant().q();
    let g = |r: &Rig| r.sim.plant().dynamics().gravity_torques(&q);
    assert!((g(&rig) - model.dynamics().gravity_torques(&q)).amax() < 1e-9);
    drop(config);

    // A description with a tool: SimConfig::from_arm carries it.
    let mut arm = ArmConfig::load(common::CONFIG).unwrap();
    arm.payload = Some(PayloadConfig {
        mass: 1.5,
        com: [0.0, 0.0, 0.06],
    });
    let with_tool = ArmModel::from_config(&arm).unwrap();
    let sim_config = SimConfig::from_arm(&arm, &with_tool).unwrap();
    assert_eq!(sim_config.payload, Some(tool()));

    // A payload of its own, different from the model's: the plant's gravity is that one.
    let rig = Rig::with(|c| c.payload = Some(tool()));
    let mut expected = model.clone();
    expected.dynamics_mut().set_payload(Some(tool())).unwrap();
    let extra = g(&rig) - model.dynamics().gravity_torques(&q);
    assert!((g(&rig) - expected.dynamics().gravity_torques(&q)).amax() < 1e-9);
    assert!(extra.amax() > 1.0, "1.5 kg added only {extra}");

    // An injected payload replaces it; clearing the faults returns to the configured one,
    // not to a bare flange.
    let mut rig = Rig::with(|c| c.payload = Some(tool()));
    rig.sim
        .inject(Fault::Payload(Payload::point(4.0, Vector3::zeros())))
        .unwrap();
    assert!((g(&rig) - expected.dynamics().gravity_torques(&q)).amax() > 1.0);
    rig.sim.clear_faults().unwrap();
    assert!((g(&rig) - expected.dynamics().gravity_torques(&q)).amax() < 1e-9);

    // A payload the dynamics refuse is an error at construction, not a panic.
    let (mut bad, model) = common::config();
    bad.payload = Some(Payload::point(-1.0, Vector3::zeros()));
    let err = sim::Simulator::new(bad, &model).unwrap_err();
    assert!(err.to_string().contains("payload mass"), "{err}");
}
