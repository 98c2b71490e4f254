//! The simulated drives' CiA 306 EDS files, one per node, so standard CANopen tools (and the
//! canopen crate's reader) can load the dictionaries the simulator serves.

use std::path::{Path, PathBuf};

use canopen::od::eds::{self, EdsInfo};

use crate::config::SimConfig;
use crate::drive::dictionary;
use crate::error::SimError;

/// The EDS text of the drive of `config.joints[joint]`, `None` for a joint it lacks.
pub fn eds_text(config: &SimConfig, joint: usize) -> Option<String> {
    let j = config.joints.get(joint)?;
    let od = dictionary::build(config, j, joint as u32 + 1);
    let info = EdsInfo {
        file_name: file_name(joint, &j.name),
        description: format!(
            "Simulated CiA 402 servo drive of joint {} ({}), node {}",
            joint + 1,
            j.name,
            j.node_id.get()
        ),
        created_by: "marcha sim".into(),
        vendor_name: "Marcha".into(),
        product_name: dictionary::DEVICE_NAME.into(),
        order_code: format!("SIM-{}", j.name),
        ..EdsInfo::default()
    };
    Some(eds::write(&od, &info))
}

fn file_name(joint: usize, name: &str) -> String {
    format!("joint{}_{name}.eds", joint + 1)
}

/// Writes one EDS per drive into `dir` (created if missing): `joint<N>_<name>.eds`. The
/// files appear together or not at all, never over one of `inputs` (the arm description
/// and URDF the config came from) nor over anything but a regular file.
pub fn write_eds(
    dir: &Path,
    config: &SimConfig,
    inputs: &[fileio::FileId],
) -> Result<Vec<PathBuf>, SimError> {
    fileio::output::prepare_folder(dir)?;
    let mut texts = Vec::with_capacity(config.joints.len());
    for (i, j) in config.joints.iter().enumerate() {
        let text = eds_text(config, i).ok_or_else(|| SimError::NoSuchDrive {
            what: format!("joint {i}"),
        })?;
        texts.push((dir.join(file_name(i, &j.name)), text));
    }
    let mut set = fileio::OutputSet::new(inputs.iter().copied());
    for (path, _) in &texts {
        set.check(path)?;
    }
    for (path, text) in &texts {
        set.write(path, |w| std::io::Write::write_all(w, text.as_bytes()))?;
    }
    Ok(set.commit()?)
}
