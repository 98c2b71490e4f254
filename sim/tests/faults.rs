//! Fault injection as the driver's safety tests will use it: dead nodes, silent heartbeats,
//! delayed and lost frames, encoder noise, and a payload the model does not know about.

#![allow(clippy::unwrap_used, clippy::panic)] // test helpers outside #[test] fns

mod common;

use std::time::Duration;

use arm_model::Payload;
use canopen::{ObjectAddr, SdoError};
use common::{CYCLE, Rig, frames_of};
use nalgebra::Vector3;
use sim::Fault;

#[test]
fn dead_node_is_silent_and_boots_again_when_revived() {
    let mut rig = Rig::new();
    let n = rig.nodes[2];
    rig.sim.inject(Fault::NodeDead(n)).unwrap();
    let t0 = rig.now();
    rig.run_for(Duration::from_millis(200));
    let hb = |rig: &Rig, id: u16| {
        frames_of(&rig.trace, id)
            .into_iter()
            .filter(|(t, _)| *t >= t0)
            .count()
    };
    assert_eq!(hb(&rig, 0x703), 0, "no heartbeat from the dead node");
    assert!(hb(&rig, 0x701) >= 9, "the others beat every 20 ms");
    match rig.upload(n, ObjectAddr::new(0x1000, 0)) {
        Err(SdoError::Timeout { .. }) => {}
        other => panic!("dead node answered: {other:?}"),
    }
    rig.sim.clear_faults().unwrap();
    rig.run_for(Duration::from_millis(2));
    let boot = frames_of(&rig.trace, 0x703);
    assert_eq!(
        boot.last().unwrap().1.data(),
        &[0x00],
        "boot-up after power returns"
    );
    assert_eq!(rig.read_u32(n, ObjectAddr::new(0x1000, 0)), 0x0002_0192);
}

#[test]
fn silent_heartbeat_keeps_pdos_going() {
    let mut rig = Rig::new();
    let n = rig.nodes[3];
    rig.sim.inject(Fault::HeartbeatSilent(n)).unwrap();
    rig.start_all();
    let t0 = rig.now();
    rig.run_cycles(Duration::from_millis(200), |_, fb, m| {
        common::hold(fb, m, 0, 0)
    });
    let after = |id: u16| {
        frames_of(&rig.trace, id)
            .into_iter()
            .filter(|(t, _)| *t >= t0)
            .count()
    };
    assert_eq!(after(0x704), 0);
    assert!(after(0x184) >= 49, "TPDO1 on every SYNC: {}", after(0x184));
    assert!(after(0x705) >= 9);
}

fn heartbeats_with_loss(seed: u64, p: f64) -> usize {
    let mut rig = Rig::with(|c| c.seed = seed);
    rig.sim
        .inject(Fault::LoseFrames {
            node: None,
            probability: p,
        })
        .unwrap();
    let t0 = rig.now();
    rig.run_for(Duration::from_secs(1));
    rig.trace
        .iter()
        .filter(|(t, f)| *t >= t0 && (0x701..=0x706).contains(&f.id().raw()))
        .count()
}

#[test]
fn lost_frames_are_seeded() {
    let sent = 6 * 50; // six nodes, 20 ms for 1 s
    let a = heartbeats_with_loss(1, 0.5);
    assert_eq!(a, heartbeats_with_loss(1, 0.5), "same seed, same losses");
    assert_ne!(a, heartbeats_with_loss(2, 0.5));
    let frac = a as f64 / sent as f64;
    assert!((0.4..0.6).contains(&frac), "{a} of {sent} got through");
    assert_eq!(heartbeats_with_loss(1, 0.0), sent);
}

#[test]
fn delayed_frames_arrive_late() {
    let mut rig = Rig::new();
    let n = rig.nodes[0];
    rig.sim
        .inject(Fault::DelayFrames {
            node: Some(n),
            delay: Duration::from_millis(10),
        })
        .unwrap();
    rig.start_all();
    let t_sync = rig.now();
    rig.cycle(&common::hold(&rig.feedback.clone(), &rig.model, 0, 0));
    rig.run_for(Duration::from_millis(20));
    let first = |id: u16| {
        frames_of(&rig.trace, id)
            .into_iter()
            .find(|(t, _)| *t >= t_sync)
            .map(|(t, _)| t - t_sync)
            .unwrap()
    };
    assert_eq!(
        first(0x182),
        Duration::ZERO,
        "node 2 answers the SYNC at once"
    );
    assert_eq!(
        first(0x181),
        Duration::from_millis(10),
        "node 1 is 10 ms late"
    );
}

#[test]
fn encoder_noise_has_its_standard_deviation() {
    let sigma = 2e-4;
    let mut rig = Rig::new();
    let n = rig.nodes[0];
    rig.sim
        .inject(Fault::EncoderNoise {
            node: Some(n),
            sigma,
        })
        .unwrap();
    rig.start_all();
    let q_true = rig.sim.plant().q()[0]; // braked: the joint does not move
    let mut samples = Vec::new();
    for _ in 0..400 {
        rig.run_cycles(CYCLE, |_, fb, m| common::hold(fb, m, 0, 0));
        samples.push(rig.feedback[0].position - q_true);
    }
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    let sd =
        (samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / samples.len() as f64).sqrt();
    assert!(mean.abs() < 3.0 * sigma / 20.0, "mean {mean}");
    assert!((sd / sigma - 1.0).abs() < 0.15, "sd {sd} for sigma {sigma}");
    let clean = rig.feedback[1].position - rig.sim.plant().q()[1];
    assert!(clean.abs() < 1e-5, "other joints are clean");
}

#[test]
fn heavier_payload_makes_teach_mode_drift() {
    let drift = |payload: Option<f64>| {
        let mut rig = Rig::new();
        if let Some(kg) = payload {
            rig.sim
                .inject(Fault::Payload(Payload::point(
                    kg,
                    Vector3::new(0.0, 0.0, 0.05),
                )))
                .unwrap();
        }
        rig.enable_all(10);
        let p0 = rig.sim.tool_position();
        // Teach mode as the driver runs it: g(q) of the nominal model, plus damping.
        let damping = [2.0, 2.0, 1.5, 0.3, 0.3, 0.2];
        rig.run_cycles(Duration::from_secs(1), |_, fb, m| {
            let mut c = common::hold(fb, m, 0x0F, 10);
            for (i, c) in c.iter_mut().enumerate() {
                c.torque -= damping[i] * fb[i].velocity;
            }
            c
        });
        (rig.sim.tool_position() - p0).norm()
    };
    let nominal = drift(None);
    let heavy = drift(Some(2.0));
    println!(
        "teach drift in 1 s: {:.3} mm nominal, {:.1} mm with 2 kg unmodelled",
        nominal * 1e3,
        heavy * 1e3
    );
    assert!(nominal < 1e-3);
    assert!(heavy > 0.01, "2 kg more only moved the tool {heavy} m");
}

#[test]
fn co_simulation_is_deterministic() {
    let run = || {
        let mut rig = Rig::new();
        rig.sim
            .inject(Fault::EncoderNoise {
                node: None,
                sigma: 1e-4,
            })
            .unwrap();
        rig.enable_all(10);
        rig.sim.jog(Vector3::new(0.02, 0.0, 0.0));
        rig.run_cycles(Duration::from_millis(300), |_, fb, m| {
            common::hold(fb, m, 0x0F, 10)
        });
        (rig.trace, rig.sim.snapshot())
    };
    let (a, sa) = run();
    let (b, sb) = run();
    assert!(a.len() > 1000);
    assert_eq!(a, b, "same frames at the same times");
    assert_eq!(sa, sb);
}
