//! Fault injection, for the driver's safety tests: a node that dies or stops its heartbeat,
//! frames from the drives delayed or lost, encoder noise, and a payload the arm model does
//! not know about. Random faults draw from a seeded generator, so a test sees the same
//! losses and the same noise on every run.

use std::time::Duration;

use arm_model::Payload;
use canopen::NodeId;

/// One fault to switch on (see [`crate::Simulator::inject`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    /// The node loses power: it stops answering and sending anything, its joint's brake
    /// engages. Clearing the fault powers it up again (it boots, as after a power cycle).
    NodeDead(NodeId),
    /// The node works but sends no heartbeats.
    HeartbeatSilent(NodeId),
    /// Frames the node (`None`: every node) sends reach the bus `delay` later.
    DelayFrames {
        /// Which node, or all.
        node: Option<NodeId>,
        /// Extra latency.
        delay: Duration,
    },
    /// Frames the node (`None`: every node) sends are lost with `probability` in [0, 1].
    LoseFrames {
        /// Which node, or all.
        node: Option<NodeId>,
        /// Chance each frame is dropped.
        probability: f64,
    },
    /// White noise of standard deviation `sigma` rad on the node's encoder reading (its
    /// position loop and 0x6064 both see it).
    EncoderNoise {
        /// Which node, or all.
        node: Option<NodeId>,
        /// rad
        sigma: f64,
    },
    /// The tool carries this load (the driver's model does not): teach mode drifts.
    Payload(Payload),
}

/// The faults in force on one node.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NodeFaults {
    /// Powered off.
    pub dead: bool,
    /// Heartbeats suppressed.
    pub heartbeat_silent: bool,
    /// Extra latency of its frames.
    pub delay: Duration,
    /// Loss probability of its frames.
    pub loss: f64,
    /// Encoder noise, rad.
    pub encoder_sigma: f64,
}

/// splitmix64 with a Box-Muller normal: tiny, deterministic, good enough for faults.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng {
            state: seed,
            spare: None,
        }
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = 1.0 - self.unit(); // (0, 1]
        let u2 = self.unit();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}
