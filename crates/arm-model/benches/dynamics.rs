//! Per-call cost of the dynamics the simulator calls every physics substep (M(q) and the bias
//! torques) and the driver every control cycle (g(q)), on Manfred.
//!
//! `cargo bench -p arm --bench dynamics` runs criterion. For instruction counts (what matters
//! in the CI guest, where floating point is emulated), `ARM_DYN_LOOP=<function>:<calls>` runs
//! just that many calls and exits, e.g. under `valgrind --tool=callgrind`; the difference
//! between two call counts divided by the difference in calls is the cost of one call.

#![allow(
    clippy::panic,
    reason = "a benchmark without the shipped model has nothing to measure"
)]

mod common;

use std::hint::black_box;

use arm_model::{ArmModel, Joints};
use common::model;
use criterion::Criterion;

/// One call of the function named `name`, its result kept alive.
fn call(model: &ArmModel, name: &str, q: &Joints, qd: &Joints) {
    let d = model.dynamics();
    match name {
        "mass_matrix" => {
            black_box(d.mass_matrix(black_box(q)));
        }
        "bias_torques" => {
            black_box(d.bias_torques(black_box(q), black_box(qd)));
        }
        "mass_matrix_and_bias_torques" => {
            black_box(d.mass_matrix_and_bias_torques(black_box(q), black_box(qd)));
        }
        "gravity_torques" => {
            black_box(d.gravity_torques(black_box(q)));
        }
        "tool_jacobian" => {
            black_box(d.tool_jacobian(black_box(q)));
        }
        "kinetic_energy" => {
            black_box(d.kinetic_energy(black_box(q), black_box(qd)));
        }
        other => panic!("no function {other} to time"),
    }
}

const FUNCTIONS: [&str; 6] = [
    "mass_matrix",
    "bias_torques",
    "mass_matrix_and_bias_torques",
    "gravity_torques",
    "tool_jacobian",
    "kinetic_energy",
];

fn main() {
    let model = model();
    let q = Joints::from_row_slice(&[0.3, -1.2, 1.4, -1.7, -1.5, 0.2]);
    let qd = Joints::from_row_slice(&[0.5, -0.4, 0.3, 0.8, -0.6, 1.0]);
    if let Ok(spec) = std::env::var("ARM_DYN_LOOP") {
        let Some((name, calls)) = spec.split_once(':') else {
            panic!("ARM_DYN_LOOP={spec}: want <function>:<calls>");
        };
        let calls: u64 = calls
            .parse()
            .unwrap_or_else(|e| panic!("ARM_DYN_LOOP={spec}: {e}"));
        for _ in 0..calls {
            call(&model, name, &q, &qd);
        }
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    for name in FUNCTIONS {
        c.bench_function(name, |b| b.iter(|| call(&model, name, &q, &qd)));
    }
    c.final_summary();
}
