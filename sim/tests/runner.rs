//! The wall-clock runner on an in-process bus (the pendant's embedded mode): it answers SDO
//! and produces heartbeats in real time, takes hand and fault commands through its handle,
//! and stops cleanly. Uses the wall clock for about half a second.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::time::{Duration, Instant};

use canopen::{CanBus, InProcessBus, ObjectAddr, SdoClient, SystemClock};
use sim::{Fault, Simulator};

#[test]
fn runner_serves_the_bus_in_real_time_and_stops() {
    let (config, model) = common::config();
    let clock = SystemClock::new();
    let bus = InProcessBus::new(clock);
    let mut master = bus.endpoint().with_name("master");
    let sim = Simulator::new(config, &model).unwrap();
    let nodes: Vec<_> = sim.config().joints.iter().map(|j| j.node_id).collect();
    let handle = sim::spawn(bus.endpoint().with_name("sim"), clock, sim).unwrap();

    let mut c = SdoClient::new(nodes[0]);
    let dt: u32 = c
        .read(&mut master, &clock, ObjectAddr::new(0x1000, 0))
        .unwrap();
    assert_eq!(dt, 0x0002_0192);

    // Heartbeats every 20 ms from each node.
    let t0 = Instant::now();
    let mut beats = [0u32; 6];
    while t0.elapsed() < Duration::from_millis(200) {
        if let Some(f) = master.recv(Duration::from_millis(5)).unwrap() {
            let id = f.id().raw();
            if (0x701..=0x706).contains(&id) {
                beats[usize::from(id - 0x701)] += 1;
            }
        }
    }
    for (i, b) in beats.iter().enumerate() {
        assert!(
            (7..=12).contains(b),
            "node {} beat {b} times in 200 ms",
            i + 1
        );
    }

    handle.inject(Fault::NodeDead(nodes[5])).unwrap();
    // Frames sent before the fault took effect are already queued: drop them.
    while master.recv(Duration::ZERO).unwrap().is_some() {}
    let t1 = Instant::now();
    let mut from_dead = 0;
    while t1.elapsed() < Duration::from_millis(100) {
        if let Some(f) = master.recv(Duration::from_millis(5)).unwrap()
            && f.id().raw() == 0x706
        {
            from_dead += 1;
        }
    }
    assert_eq!(from_dead, 0);
    let snap = handle.snapshot();
    assert!(snap.drives[5].dead);
    assert!(
        snap.time > Duration::from_millis(250),
        "simulated time follows the clock: {:?}",
        snap.time
    );
    handle.jog(nalgebra::Vector3::new(0.0, 0.0, 0.01)).unwrap();
    let summary = handle.join().unwrap();
    // One physics period per millisecond of wall time since the thread booted the nodes
    // (a loaded machine may make it skip some: `skipped` counts them).
    let ms = summary.time.as_secs_f64() * 1e3;
    let covered = summary.stats.substeps as f64 + summary.stats.skipped.as_secs_f64() * 1e3;
    assert!(covered > 0.8 * ms && covered <= ms + 1.0, "{summary:?}");
    assert!(summary.stats.frames_out > 50);
}
