//! The arm description, its URDF and the pendant's default task, compiled into the binary so
//! that `marcha pendant` and `marcha replay` run from any folder (after `cargo install`, say)
//! with no `config/` beside them; `--arm` and `--task` still read files instead.

use std::path::Path;

use anyhow::Context;
use arm_model::ArmConfig;

/// `config/arm/manfred.toml` as built.
const ARM: &str = include_str!("../../../../config/arm/manfred.toml");
/// `config/arm/manfred.urdf` as built.
const URDF: &str = include_str!("../../../../config/arm/manfred.urdf");
/// `config/tasks/default.toml` as built.
pub(crate) const TASK: &str = include_str!("../../../../config/tasks/default.toml");

/// What messages call the built-in arm description (its URDF: `built-in/config/arm/manfred.urdf`).
pub(crate) const ARM_NAME: &str = "built-in/config/arm/manfred.toml";
/// What messages call the built-in default task.
pub(crate) const TASK_NAME: &str = "built-in/config/tasks/default.toml";

/// The arm description of `--arm`, or the built-in one without it.
pub(crate) fn arm(path: Option<&Path>) -> anyhow::Result<ArmConfig> {
    match path {
        // The arm's errors name its file (and line): the context does not repeat it.
        Some(path) => ArmConfig::load(path).context("cannot load the arm description"),
        None => ArmConfig::from_texts(ARM, Path::new(ARM_NAME), URDF)
            .context("cannot load the built-in arm description"),
    }
}
