//! Per-call cost of what the driver (g(q) every cycle), the simulator (forward dynamics at
//! 1 kHz and more) and the planner (FK, IK along a path) call.
//!
//! `cargo bench -p arm --bench model`

#![allow(
    clippy::panic,
    reason = "a benchmark without the shipped model has nothing to measure"
)]

mod common;

use std::hint::black_box;

use arm_model::{IkOptions, IkTarget, Joints};
use common::model;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let model = model();
    let d = model.dynamics();
    let q = Joints::from_row_slice(&[0.3, -1.2, 1.4, -1.7, -1.5, 0.2]);
    let qd = Joints::from_row_slice(&[0.5, -0.4, 0.3, 0.8, -0.6, 1.0]);
    let qdd = Joints::from_row_slice(&[1.0, 2.0, -1.0, 0.5, 3.0, -2.0]);
    let tau = Joints::from_row_slice(&[1.0, 60.0, 20.0, 2.0, 1.0, 0.1]);
    c.bench_function("gravity_torques", |b| {
        b.iter(|| d.gravity_torques(black_box(&q)))
    });
    c.bench_function("inverse_dynamics", |b| {
        b.iter(|| d.inverse_dynamics(black_box(&q), black_box(&qd), black_box(&qdd)))
    });
    c.bench_function("mass_matrix", |b| b.iter(|| d.mass_matrix(black_box(&q))));
    c.bench_function("forward_dynamics", |b| {
        b.iter(|| d.forward_dynamics(black_box(&q), black_box(&qd), black_box(&tau)))
    });
    c.bench_function("tool_pose/dynamics", |b| {
        b.iter(|| d.tool_pose(black_box(&q)))
    });
    c.bench_function("tool_pose/k", |b| b.iter(|| model.tool_pose(black_box(&q))));
    c.bench_function("jacobian/k", |b| b.iter(|| model.jacobian(black_box(&q))));
    let target = IkTarget::pose(model.tool_pose(&q));
    let seed = q.map(|x| x + 0.05);
    let options = IkOptions::default();
    c.bench_function("ik/pose, seed 0.05 rad off", |b| {
        b.iter(|| model.inverse_kinematics(black_box(&target), black_box(&seed), &options))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
