//! Scripted drives for the controller's tests: six CiA 402 nodes reduced to what the master
//! sees (boot-up, SDO acknowledgements with a record of every write, NMT, heartbeat, PDOs on
//! SYNC, the power state machine of the canopen crate) over an ideal joint (CSP: the position
//! is the target; CST: the joint moves at a scripted speed). Faults are switched on by the
//! test: silence, death, EMCY, the following-error bit, a drive fault, SDO aborts, a missing
//! TPDO2, raw frames of any shape.

#![allow(dead_code, clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::time::Duration;

use canopen::cia402::State;
use canopen::cia402::device::PowerStateMachine;
use canopen::emcy::Emergency;
use canopen::id::{CobId, NodeId, ObjectAddr};
use canopen::nmt::{NmtCommand, NmtFrame, NmtTarget};
use canopen::sdo::{AbortCode, InitPayload, SdoRequest, SdoResponse};
use canopen::{CanBus, CanFrame};
use driver::drive_words::{Rpdo1, Rpdo2, Tpdo1, Tpdo2, mode};

/// The same scale as config/arm/manfred.toml.
pub const INCREMENTS_PER_RAD: f64 = 1_638_400.0 / std::f64::consts::TAU;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nmt {
    Off,
    PreOperational,
    Operational,
}

#[derive(Debug)]
pub struct ScriptedDrive {
    pub node: NodeId,
    pub nmt: Nmt,
    pub power: PowerStateMachine,
    /// Every SDO download, in order.
    pub writes: Vec<(ObjectAddr, Vec<u8>)>,
    /// Objects written last, by address.
    pub objects: BTreeMap<(u16, u8), Vec<u8>>,
    /// Every controlword applied at a SYNC, in order (consecutive repeats collapsed).
    pub controlwords: Vec<u16>,
    latched1: Option<Rpdo1>,
    latched2: Option<Rpdo2>,
    pub applied1: Rpdo1,
    pub applied2: Rpdo2,
    /// rad
    pub position: f64,
    /// rad/s, while in CST
    pub hand_velocity: f64,
    velocity: f64,
    pub next_heartbeat: Duration,
    pending_boot: bool,
    // Faults.
    pub dead: bool,
    pub silent: bool,
    pub following_error_bit: bool,
    /// The joint does not move (a blocked axis).
    pub stuck: bool,
    /// Sends TPDO1 but no TPDO2 (a drive whose second TPDO was never enabled).
    pub tpdo2_off: bool,
    pub abort_on: Option<(ObjectAddr, AbortCode)>,
    /// Answers a download of this object with a frame no SDO server may send.
    pub garble_on: Option<ObjectAddr>,
    pub device_type: u32,
    pub syncs: u64,
}

impl ScriptedDrive {
    fn new(node: u8, position: f64) -> ScriptedDrive {
        ScriptedDrive {
            node: NodeId::new(node).unwrap(),
            nmt: Nmt::Off,
            power: PowerStateMachine::new(),
            writes: Vec::new(),
            objects: BTreeMap::new(),
            controlwords: Vec::new(),
            latched1: None,
            latched2: None,
            applied1: Rpdo1::default(),
            applied2: Rpdo2::default(),
            position,
            hand_velocity: 0.0,
            velocity: 0.0,
            next_heartbeat: Duration::ZERO,
            pending_boot: true,
            dead: false,
            silent: false,
            following_error_bit: false,
            stuck: false,
            tpdo2_off: false,
            abort_on: None,
            garble_on: None,
            device_type: 0x0002_0192,
            syncs: 0,
        }
    }

    pub fn state(&self) -> State {
        self.power.state()
    }

    pub fn written(&self, index: u16, sub: u8) -> Option<&[u8]> {
        self.objects.get(&(index, sub)).map(Vec::as_slice)
    }

    fn statusword(&self) -> u16 {
        let mut sw = self.power.statusword();
        if self.following_error_bit {
            sw |= 1 << 13;
        }
        sw
    }

    fn handle(&mut self, frame: &CanFrame, dt: f64, out: &mut Vec<CanFrame>) {
        let raw = frame.id().raw();
        let me = u16::from(self.node.get());
        if raw == 0x000 {
            let Ok(nmt) = NmtFrame::decode(frame) else {
                return;
            };
            let for_me = match nmt.target {
                NmtTarget::All => true,
                NmtTarget::Node(n) => n == self.node,
            };
            if !for_me {
                return;
            }
            match nmt.command {
                NmtCommand::ResetCommunication | NmtCommand::ResetNode => {
                    self.nmt = Nmt::PreOperational;
                    out.push(CanFrame::from_raw(u32::from(0x700 + me), &[0]).unwrap());
                }
                NmtCommand::Start => self.nmt = Nmt::Operational,
                NmtCommand::EnterPreOperational => self.nmt = Nmt::PreOperational,
                NmtCommand::Stop => self.nmt = Nmt::Off,
            }
        } else if raw == 0x600 + me {
            self.sdo(frame, out);
        } else if raw == 0x080 && self.nmt == Nmt::Operational {
            self.sync(dt, out);
        } else if raw == 0x200 + me && self.nmt == Nmt::Operational {
            self.latched1 = Rpdo1::decode(frame.data());
        } else if raw == 0x300 + me && self.nmt == Nmt::Operational {
            self.latched2 = Rpdo2::decode(frame.data());
        }
    }

    fn sdo(&mut self, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        let Ok(req) = SdoRequest::decode(frame.data()) else {
            return;
        };
        let resp = match req {
            SdoRequest::InitiateDownload { addr, .. } if self.garble_on == Some(addr) => {
                let cob = 0x580 + u32::from(self.node.get());
                out.push(CanFrame::from_raw(cob, &[0xE0, 0, 0, 0, 0, 0, 0, 0]).unwrap());
                return;
            }
            SdoRequest::InitiateDownload { addr, payload } => {
                if let Some((a, code)) = self.abort_on
                    && a == addr
                {
                    SdoResponse::Abort { addr, code }
                } else {
                    let data = match payload {
                        InitPayload::Expedited { data, len } => {
                            data[..usize::from(len.unwrap_or(4))].to_vec()
                        }
                        _ => Vec::new(),
                    };
                    self.writes.push((addr, data.clone()));
                    self.objects.insert((addr.index.0, addr.sub.0), data);
                    SdoResponse::InitiateDownloadAck { addr }
                }
            }
            SdoRequest::InitiateUpload { addr } if addr == ObjectAddr::new(0x1000, 0) => {
                SdoResponse::InitiateUpload {
                    addr,
                    payload: InitPayload::expedited(&self.device_type.to_le_bytes()).unwrap(),
                }
            }
            SdoRequest::InitiateUpload { addr } => SdoResponse::Abort {
                addr,
                code: AbortCode::NoObject,
            },
            _ => return,
        };
        out.push(resp.to_frame(self.node));
    }

    fn sync(&mut self, dt: f64, out: &mut Vec<CanFrame>) {
        self.syncs += 1;
        if let Some(r1) = self.latched1.take() {
            self.applied1 = r1;
            if self.controlwords.last() != Some(&r1.controlword) {
                self.controlwords.push(r1.controlword);
            }
            self.power.controlword(r1.controlword);
            if self.power.state() == State::NotReadyToSwitchOn {
                self.power.init_complete();
            }
        }
        if let Some(r2) = self.latched2.take() {
            self.applied2 = r2;
        }
        let before = self.position;
        if self.power.state() == State::OperationEnabled && !self.stuck {
            if self.applied1.mode == mode::CSP {
                self.position = f64::from(self.applied1.target_position) / INCREMENTS_PER_RAD;
            } else if self.applied1.mode == mode::CST {
                self.position += self.hand_velocity * dt;
            }
        }
        self.velocity = (self.position - before) / dt;
        let tpdo1 = Tpdo1 {
            statusword: self.statusword(),
            mode: self.applied1.mode,
            position: (self.position * INCREMENTS_PER_RAD).round() as i32,
        };
        let tpdo2 = Tpdo2 {
            velocity: (self.velocity * INCREMENTS_PER_RAD).round() as i32,
            torque: self
                .applied2
                .target_torque
                .saturating_add(self.applied2.torque_offset),
            error_code: self.power.error_code(),
        };
        out.push(tpdo1.to_frame(self.node));
        if !self.tpdo2_off {
            out.push(tpdo2.to_frame(self.node));
        }
    }
}

/// Six scripted drives on one bus endpoint.
#[derive(Debug)]
pub struct ScriptedArm {
    pub drives: Vec<ScriptedDrive>,
    pub heartbeat: Duration,
    pub period: Duration,
    out: Vec<CanFrame>,
}

impl ScriptedArm {
    pub fn new(start: [f64; 6], period: Duration) -> ScriptedArm {
        ScriptedArm {
            drives: (0..6)
                .map(|j| ScriptedDrive::new(j as u8 + 1, start[j]))
                .collect(),
            heartbeat: Duration::from_millis(20),
            period,
            out: Vec::new(),
        }
    }

    /// Handles every frame due, then time-driven work (boot-up at power-on, heartbeats).
    pub fn step(&mut self, bus: &mut dyn CanBus, now: Duration) {
        let dt = self.period.as_secs_f64();
        while let Ok(Some(frame)) = bus.recv(Duration::ZERO) {
            for d in &mut self.drives {
                if !d.dead {
                    d.handle(&frame, dt, &mut self.out);
                }
            }
        }
        for d in &mut self.drives {
            if d.dead {
                continue;
            }
            if d.pending_boot {
                d.pending_boot = false;
                d.nmt = Nmt::PreOperational;
                d.power.init_complete();
                let id = 0x700 + u32::from(d.node.get());
                self.out.push(CanFrame::from_raw(id, &[0]).unwrap());
                d.next_heartbeat = now + self.heartbeat;
            }
            if !d.silent && now >= d.next_heartbeat {
                d.next_heartbeat = now + self.heartbeat;
                let state = match d.nmt {
                    Nmt::Operational => 0x05,
                    Nmt::PreOperational => 0x7F,
                    Nmt::Off => 0x04,
                };
                let id = 0x700 + u32::from(d.node.get());
                self.out.push(CanFrame::from_raw(id, &[state]).unwrap());
            }
        }
        for f in self.out.drain(..) {
            let _ = bus.send(&f);
        }
    }

    /// Sends an EMCY from drive `joint` at the next step.
    pub fn emergency(&mut self, joint: usize, code: u16) {
        let node = self.drives[joint].node;
        self.out.push(Emergency::new(code, 0x01).to_frame(node));
    }

    /// Puts drive `joint` into Fault with `code`.
    pub fn fault(&mut self, joint: usize, code: u16) {
        self.drives[joint].power.fault(code);
        self.drives[joint].power.fault_reaction_complete();
    }

    pub fn positions(&self) -> [f64; 6] {
        std::array::from_fn(|j| self.drives[j].position)
    }
}

impl ScriptedArm {
    /// Puts a raw frame on the bus at the next step, as if drive or stranger sent it.
    pub fn inject(&mut self, raw_id: u32, data: &[u8]) {
        self.out.push(CanFrame::from_raw(raw_id, data).unwrap());
    }
}

/// The SYNC COB-ID, for tests that count cycles on the wire.
pub const SYNC: CobId = CobId::SYNC;
