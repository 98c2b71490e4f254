//! How fast the simulator runs: simulated seconds per wall second with a master cycling at
//! 250 Hz in CST teach mode (g(q) each cycle) on the in-process bus, physics at 1 kHz.
//! `cargo run -p sim --example throughput [--release] [-- --per-frame]`.
//!
//! By default every frame is fed through [`Simulator::step`]. With `--per-frame` the sim is
//! driven as the wall-clock runner drives it: [`Simulator::handle`] for each frame as it
//! arrives, [`Simulator::step`] once per physics period, a raw snapshot (what the runner
//! publishes) every 5 ms. `--noise` adds
//! encoder noise and frame loss on every node (the paths that draw random numbers).
//! `--idle` sends nothing: the drives stay pre-operational with their brakes on, as the sim
//! process runs before a master connects. `--500hz` runs the physics at 500 Hz (as the
//! end-to-end tests' sim does) instead of 1 kHz.
//!
//! The digest printed hashes every frame the master receives (with its time) and the final
//! snapshot: two builds that print the same digest behaved identically on this run.

use std::hash::{DefaultHasher, Hash, Hasher};
use std::time::{Duration, Instant};

use canopen::{CanBus, CanFrame, Clock, CobId, InProcessBus, SimClock};
use sim::{Fault, SimConfig, Simulator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/arm/manfred.toml");
    let (mut config, model) = SimConfig::load(path)?;
    if std::env::args().any(|a| a == "--500hz") {
        config.physics_period = Duration::from_millis(2);
    }
    let scales: Vec<_> = config.joints.iter().map(|j| j.scale).collect();
    let nodes: Vec<u16> = config
        .joints
        .iter()
        .map(|j| u16::from(j.node_id.get()))
        .collect();
    let clock = SimClock::new();
    let bus = InProcessBus::new(clock.clone());
    let mut sim_ep = bus.endpoint();
    let mut master = bus.endpoint();
    let mut sim = Simulator::new(config, &model)?;
    let per_frame = std::env::args().any(|a| a == "--per-frame");
    let idle = std::env::args().any(|a| a == "--idle");
    if !idle {
        master.send(&CanFrame::with_data(CobId::NMT, [0x01, 0x00]))?;
    }
    if std::env::args().any(|a| a == "--noise") {
        sim.inject(Fault::EncoderNoise {
            node: None,
            sigma: 2e-4,
        })?;
        sim.inject(Fault::LoseFrames {
            node: None,
            probability: 0.01,
        })?;
    }
    let mut digest = DefaultHasher::new();
    let mut snapshots = 0u64;
    let mut q = *sim.plant().q();
    let simulated = Duration::from_secs(10);
    let wall = Instant::now();
    let mut ms = 0u64;
    while clock.now() < simulated {
        if ms.is_multiple_of(4) && !idle {
            master.send(&CanFrame::with_data(CobId::SYNC, []))?;
            let g = model.dynamics().gravity_torques(&q);
            let cw: u16 = match ms {
                0..=20 => 0x06,
                21..=40 => 0x07,
                _ => 0x0F,
            };
            for i in 0..6 {
                let mut r1 = [0u8; 7];
                r1[..2].copy_from_slice(&cw.to_le_bytes());
                r1[2] = 10;
                r1[3..].copy_from_slice(&scales[i].position_to_drive(q[i]).to_le_bytes());
                master.send(&CanFrame::with_data(
                    CobId::new(0x200 + nodes[i]).ok_or("id")?,
                    r1,
                ))?;
                let mut r2 = [0u8; 8];
                r2[..2].copy_from_slice(&scales[i].torque_to_drive(g[i]).to_le_bytes());
                master.send(&CanFrame::with_data(
                    CobId::new(0x300 + nodes[i]).ok_or("id")?,
                    r2,
                ))?;
            }
        }
        if per_frame {
            while let Some(f) = sim_ep.recv(Duration::ZERO)? {
                sim.handle(&mut sim_ep, &f, clock.now())?;
            }
            sim.step(&mut sim_ep, clock.now())?;
            if ms.is_multiple_of(5) {
                std::hint::black_box(sim.raw_snapshot());
                snapshots += 1;
            }
        } else {
            sim.step(&mut sim_ep, clock.now())?;
        }
        while let Some(f) = master.recv(Duration::ZERO)? {
            (ms, f.id().raw(), f.data()).hash(&mut digest);
            let id = f.id().raw();
            if (0x181..=0x186).contains(&id) {
                let i = usize::from(id - 0x181);
                let d = f.data();
                q[i] = scales[i].position_from_drive(i32::from_le_bytes([d[3], d[4], d[5], d[6]]));
            }
        }
        clock.advance(Duration::from_millis(1));
        ms += 1;
    }
    let secs = wall.elapsed().as_secs_f64();
    let s = sim.stats();
    format!("{:?}", sim.snapshot()).hash(&mut digest);
    println!(
        "{}: {:.0} s simulated in {secs:.3} s wall: {:.0} physics steps/s, {:.1}x real time; {} frames in, {} out; {snapshots} snapshots; digest {:016x}",
        if per_frame { "per-frame" } else { "step" },
        simulated.as_secs_f64(),
        s.substeps as f64 / secs,
        simulated.as_secs_f64() / secs,
        s.frames_in,
        s.frames_out,
        digest.finish()
    );
    Ok(())
}
