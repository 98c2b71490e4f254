//! Classifying any received frame by the predefined connection set (CiA 301 7.3.5).

use crate::emcy::Emergency;
use crate::frame::CanFrame;
use crate::id::{CobId, FunctionCode, NodeId};
use crate::nmt::{Heartbeat, NmtFrame};
use crate::sdo::{SdoRequest, SdoResponse};
use crate::sync::Sync;

// Its old home: `canopen::message::DecodeError` keeps working.
pub use crate::decode::DecodeError;

/// Direction of a PDO seen from the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PdoDirection {
    /// Receive PDO: master -> device (setpoints).
    Rx,
    /// Transmit PDO: device -> master (actual values).
    Tx,
}

/// A received frame, by what its identifier means in the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// NMT module control.
    Nmt(NmtFrame),
    /// SYNC.
    Sync(Sync),
    /// TIME stamp (not interpreted).
    Time(CanFrame),
    /// Emergency from `node`.
    Emcy {
        /// The node that sent it (from the identifier, 0x080 + node).
        node: NodeId,
        /// Error code, error register and manufacturer bytes.
        emcy: Emergency,
    },
    /// A PDO with a default identifier.
    Pdo {
        /// Rx or Tx (device view).
        direction: PdoDirection,
        /// PDO number 1..=4 (only the four default PDOs of each node have a predefined
        /// identifier).
        number: u8,
        /// The node in the identifier: the receiver of an RPDO, the sender of a TPDO.
        node: NodeId,
        /// The frame (its payload depends on the mapping).
        frame: CanFrame,
    },
    /// SDO request to `node`.
    SdoRequest {
        /// The server addressed (identifier 0x600 + node).
        node: NodeId,
        /// The decoded client request.
        request: SdoRequest,
    },
    /// SDO response from `node`.
    SdoResponse {
        /// The server answering (identifier 0x580 + node).
        node: NodeId,
        /// The decoded server response.
        response: SdoResponse,
    },
    /// Heartbeat or boot-up.
    Heartbeat(Heartbeat),
    /// An identifier outside the predefined connection set (e.g. LSS, 0x7E5).
    Other(CanFrame),
}

impl Message {
    /// Classifies and decodes `frame`. Never panics; malformed frames are errors.
    pub fn decode(frame: &CanFrame) -> Result<Message, DecodeError> {
        let id = frame.id();
        let node = id.node_id();
        let sdo = |source| DecodeError::Sdo {
            frame: *frame,
            source,
        };
        Ok(match (id.function_code(), node) {
            (Some(FunctionCode::Nmt), None) => Message::Nmt(NmtFrame::decode(frame)?),
            (Some(FunctionCode::SyncEmcy), None) if id == CobId::SYNC => {
                Message::Sync(Sync::decode(frame)?)
            }
            (Some(FunctionCode::SyncEmcy), Some(_)) => {
                let (node, emcy) = Emergency::decode(frame)?;
                Message::Emcy { node, emcy }
            }
            (Some(FunctionCode::Time), None) => Message::Time(*frame),
            (Some(FunctionCode::Tpdo(number)), Some(node)) => Message::Pdo {
                direction: PdoDirection::Tx,
                number,
                node,
                frame: *frame,
            },
            (Some(FunctionCode::Rpdo(number)), Some(node)) => Message::Pdo {
                direction: PdoDirection::Rx,
                number,
                node,
                frame: *frame,
            },
            (Some(FunctionCode::SdoRx), Some(node)) => Message::SdoRequest {
                node,
                request: SdoRequest::decode(frame.data()).map_err(sdo)?,
            },
            (Some(FunctionCode::SdoTx), Some(node)) => Message::SdoResponse {
                node,
                response: SdoResponse::decode(frame.data()).map_err(sdo)?,
            },
            (Some(FunctionCode::Heartbeat), Some(_)) => {
                Message::Heartbeat(Heartbeat::decode(frame)?)
            }
            _ => Message::Other(*frame),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::id::ObjectAddr;
    use crate::nmt::{NmtCommand, NmtState, NmtTarget};
    use proptest::prelude::*;

    fn f(id: u16, d: &[u8]) -> CanFrame {
        CanFrame::from_raw(u32::from(id), d).unwrap()
    }

    #[test]
    fn frames_are_classified_by_identifier() {
        let n5 = NodeId::new(5).unwrap();
        assert_eq!(
            Message::decode(&f(0x000, &[0x01, 0x05])),
            Ok(Message::Nmt(NmtFrame {
                command: NmtCommand::Start,
                target: NmtTarget::Node(n5)
            }))
        );
        assert_eq!(
            Message::decode(&f(0x080, &[])),
            Ok(Message::Sync(Sync { counter: None }))
        );
        assert!(matches!(
            Message::decode(&f(0x085, &[0x10, 0x81, 0x11, 0, 0, 0, 0, 0])),
            Ok(Message::Emcy { node, emcy }) if node == n5 && emcy.error_code == 0x8110
        ));
        assert!(matches!(
            Message::decode(&f(0x285, &[1, 2])),
            Ok(Message::Pdo { direction: PdoDirection::Tx, number: 2, node, .. }) if node == n5
        ));
        assert!(matches!(
            Message::decode(&f(0x505, &[])),
            Ok(Message::Pdo {
                direction: PdoDirection::Rx,
                number: 4,
                ..
            })
        ));
        assert_eq!(
            Message::decode(&f(0x605, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0])),
            Ok(Message::SdoRequest {
                node: n5,
                request: SdoRequest::InitiateUpload {
                    addr: ObjectAddr::new(0x6041, 0)
                }
            })
        );
        assert!(matches!(
            Message::decode(&f(0x585, &[0x60, 0x40, 0x60, 0, 0, 0, 0, 0])),
            Ok(Message::SdoResponse { .. })
        ));
        assert_eq!(
            Message::decode(&f(0x705, &[0x7F])),
            Ok(Message::Heartbeat(Heartbeat {
                node: n5,
                state: NmtState::PreOperational
            }))
        );
        assert_eq!(
            Message::decode(&f(0x7E5, &[1])),
            Ok(Message::Other(f(0x7E5, &[1])))
        );
        let e = Message::decode(&f(0x605, &[0x40])).unwrap_err();
        assert_eq!(
            e.to_string(),
            "frame 605#40: SDO frame has 1 bytes, expected 8"
        );
    }

    proptest! {
        /// Arbitrary identifiers and payloads into every decoder: errors, never panics.
        #[test]
        fn any_frame_decodes_or_errors(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let fr = f(id, &data);
            let _ = Message::decode(&fr);
            let _ = NmtFrame::decode(&fr);
            let _ = Heartbeat::decode(&fr);
            let _ = Emergency::decode(&fr);
            let _ = Sync::decode(&fr);
            let _ = SdoRequest::decode(fr.data());
            let _ = SdoResponse::decode(fr.data());
        }

        #[test]
        fn nmt_round_trips(cmd in prop::sample::select(vec![0x01u8, 0x02, 0x80, 0x81, 0x82]), node in 0u8..=127) {
            let command = NmtCommand::from_code(cmd).unwrap();
            let target = NodeId::new(node).map_or(NmtTarget::All, NmtTarget::Node);
            let nf = NmtFrame { command, target };
            prop_assert_eq!(Message::decode(&nf.to_frame()), Ok(Message::Nmt(nf)));
        }

        #[test]
        fn heartbeat_round_trips(node in 1u8..=127, st in prop::sample::select(vec![0u8, 4, 5, 0x7F])) {
            let h = Heartbeat { node: NodeId::new(node).unwrap(), state: NmtState::from_code(st).unwrap() };
            prop_assert_eq!(Message::decode(&h.to_frame()), Ok(Message::Heartbeat(h)));
        }

        #[test]
        fn emcy_round_trips(node in 1u8..=127, code in any::<u16>(), reg in any::<u8>(), vendor in any::<[u8; 5]>()) {
            let n = NodeId::new(node).unwrap();
            let e = Emergency { error_code: code, error_register: reg, vendor };
            prop_assert_eq!(Message::decode(&e.to_frame(n)), Ok(Message::Emcy { node: n, emcy: e }));
        }

        #[test]
        fn sync_round_trips(counter in proptest::option::of(1u8..=240)) {
            let s = Sync { counter };
            prop_assert_eq!(Message::decode(&s.to_frame(CobId::SYNC)), Ok(Message::Sync(s)));
        }

        #[test]
        fn sdo_frames_round_trip_through_classification(node in 1u8..=127, index in any::<u16>(), sub in any::<u8>()) {
            let n = NodeId::new(node).unwrap();
            let request = SdoRequest::InitiateUpload { addr: ObjectAddr::new(index, sub) };
            prop_assert_eq!(Message::decode(&request.to_frame(n)), Ok(Message::SdoRequest { node: n, request }));
        }
    }
}
