//! A minimal PC side of C4G Open for the tests, written with the shared-types codecs only.

use shared_types::c4g::{
    AxisMode, AxisRecord, AxisToC4g, CellTransmission, CyclicHeader, INIT_PACKET_LEN, InitPacket,
    PacketFromC4g, PacketToC4g, SYNC_REPLY_LEN, reply_sequence,
};
use shared_types::kinematics::{AXES, JointVector};
use world::arm::JointTarget;

/// The C4G cycle (s).
pub const CYCLE_S: f64 = 0.002;

/// The PC side, as small as the protocol allows.
#[derive(Default)]
pub struct Peer {
    transmission: Option<CellTransmission>,
    syncs_after_init: u32,
    /// Joints the latest cyclic packet reported.
    pub measured: Option<JointVector>,
    /// Modes of the latest cyclic packet.
    pub modes: Vec<AxisMode>,
}

impl Peer {
    /// The reply to `packet`; cyclic packets get `command` on mode-4 axes (None: hold where
    /// measured).
    pub fn answer(&mut self, packet: &[u8], command: Option<&JointTarget>) -> Vec<u8> {
        let seq = i32::from_le_bytes(packet[..4].try_into().unwrap());
        if packet.len() == INIT_PACKET_LEN {
            let mut init = InitPacket::decode(packet).unwrap();
            self.transmission = Some(CellTransmission::from_init_packet(&init).unwrap());
            self.syncs_after_init = 0;
            init.seq = reply_sequence(seq);
            let mut out = vec![0; INIT_PACKET_LEN];
            init.encode_into(&mut out).unwrap();
            return out;
        }
        let Some(t) = self.transmission.filter(|_| self.syncs_after_init >= 2) else {
            self.syncs_after_init += u32::from(self.transmission.is_some());
            let mut out = vec![0; SYNC_REPLY_LEN];
            out[..4].copy_from_slice(&reply_sequence(seq).to_le_bytes());
            return out;
        };
        let from = PacketFromC4g::decode_expecting(packet, AXES).unwrap();
        let actual: [f64; AXES] =
            std::array::from_fn(|i| f64::from(from.axes()[i].actual_position_rev));
        self.measured = Some(JointVector::from(t.joints_from_motor(&actual)));
        self.modes = from.axes().iter().map(|a| a.mode).collect();
        let motion = command.map(|c| {
            let rate = t.motor_rates_from_joint_rates(&c.velocities.into());
            (
                t.motor_from_joints(&c.positions.into()),
                rate.map(|r| r * CYCLE_S),
            )
        });
        let records: Vec<AxisToC4g> = from
            .axes()
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let mut r = AxisToC4g::UNUSED;
                r.mode = a.mode;
                r.target_position_rev = a.actual_position_rev;
                if let (AxisMode::AbsolutePosition, Some((p, v))) = (a.mode, motion) {
                    r.target_position_rev = p[i] as f32;
                    r.target_velocity_rev_per_cycle = v[i] as f32;
                }
                r
            })
            .collect();
        let header = CyclicHeader {
            seq: reply_sequence(seq),
            status: 0,
            functionality: 0,
        };
        let reply = PacketToC4g::new(header, &records).unwrap();
        let mut out = vec![0; reply.encoded_len()];
        reply.encode_into(&mut out).unwrap();
        out
    }
}
