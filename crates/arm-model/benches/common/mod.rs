//! What the arm's benchmarks share: the shipped Manfred model.

use arm_model::ArmModel;

/// config/arm/manfred.urdf with its tool frame; a benchmark without it has nothing to measure.
pub fn model() -> ArmModel {
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/arm/manfred.urdf");
    match ArmModel::from_urdf_file(urdf, "tool0") {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    }
}
