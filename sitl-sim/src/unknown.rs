//! COMMAND_LONG frames whose command id the dialect does not know: the decoder drops them,
//! yet the real autopilots answer UNSUPPORTED, so they are found and answered by hand.

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

pub const COMMAND_LONG_ID: u32 = 76;
pub const COMMAND_ACK_ID: u32 = 77;

/// (target system, target component, command id, the frame's place in `buf`) of every
/// CRC-valid MAVLink 2 COMMAND_LONG in `buf` whose command the dialect cannot decode.
pub fn unknown_commands(buf: &[u8]) -> Vec<(u8, u8, u16, std::ops::Range<usize>)> {
    let mut out = vec![];
    let mut i = 0;
    while i + 12 <= buf.len() {
        if buf[i] != 0xFD {
            i += 1;
            continue;
        }
        let len = buf[i + 1] as usize;
        let sig = if buf[i + 2] & 1 != 0 { 13 } else { 0 };
        let total = 12 + len + sig;
        if i + total > buf.len() {
            break;
        }
        let f = &buf[i..i + total];
        let msgid = u32::from(f[7]) | u32::from(f[8]) << 8 | u32::from(f[9]) << 16;
        let crc = u16::from_le_bytes([f[10 + len], f[11 + len]]);
        if msgid != COMMAND_LONG_ID
            || crc != proto::wire::crc(&f[1..10 + len], MavMessage::extra_crc(msgid))
        {
            i += 1;
            continue;
        }
        let payload = &f[10..10 + len];
        if MavMessage::parse(mavlink::MavlinkVersion::V2, msgid, payload).is_err() {
            // MAVLink 2 trims trailing zeros: extend to the full 33-byte payload.
            let mut p = [0u8; 33];
            let n = payload.len().min(33);
            p[..n].copy_from_slice(&payload[..n]);
            out.push((
                p[30],
                p[31],
                u16::from_le_bytes([p[28], p[29]]),
                i..i + total,
            ));
        }
        i += total;
    }
    out
}
