//! MAVLink frames in and out of UDP datagrams.
//!
//! The crate's connection types hide parse and CRC errors, so both the companion and the
//! simulator frame datagrams themselves and use the crate only for the payload codec. The
//! checksum is [`crc`]'s table-driven CRC-16/MCRF4XX, sixteen bytes per step (the crate's goes
//! a byte at a time: 5-8 % of a lock-step flight). Every way a datagram can be wrong is counted
//! in [`WireStats`], never panics.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// Largest MAVLink 2 frame: 10 header bytes, 255 payload, 2 CRC, 13 signature.
pub const MAX_FRAME: usize = 280;

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;

/// MAVLink's X.25 checksum.
static CRC: crc::Crc<u16, crc::Table<16>> =
    crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_MCRF4XX);

/// The MAVLink checksum of `data` (a frame from its length byte to the end of its payload)
/// seeded with the message's `extra` CRC byte.
#[inline]
pub fn crc(data: &[u8], extra: u8) -> u16 {
    let mut d = CRC.digest();
    d.update(data);
    d.update(&[extra]);
    d.finalize()
}

/// What went wrong with input, by kind. Counters only ever grow.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct WireStats {
    /// Frames parsed into a message.
    pub frames: u64,
    /// Bytes skipped while looking for a start marker.
    pub garbage_bytes: u64,
    /// Frames whose checksum did not match.
    pub bad_crc: u64,
    /// Frames cut short by the end of the datagram.
    pub truncated: u64,
    /// MAVLink 1 frames (dropped, as the real autopilots drop them once on MAVLink 2).
    pub mavlink1: u64,
    /// Message ids the dialect does not know.
    pub unknown_id: u64,
    /// Known ids whose payload failed to decode (for example an unknown enum value).
    pub undecodable: u64,
}

impl WireStats {
    /// Everything that was not a good frame.
    pub fn rejected(&self) -> u64 {
        self.bad_crc + self.truncated + self.mavlink1 + self.unknown_id + self.undecodable
    }

    pub fn add(&mut self, o: &WireStats) {
        self.frames += o.frames;
        self.garbage_bytes += o.garbage_bytes;
        self.bad_crc += o.bad_crc;
        self.truncated += o.truncated;
        self.mavlink1 += o.mavlink1;
        self.unknown_id += o.unknown_id;
        self.undecodable += o.undecodable;
    }
}

/// One well-framed MAVLink 2 frame found in a datagram. Handed to a callback and dropped at
/// once, so the message is not boxed.
#[allow(clippy::large_enum_variant)]
pub enum Frame<'a> {
    /// CRC-checked and decoded.
    Message(MavHeader, MavMessage, &'a [u8]),
    /// A message id the dialect does not know: its CRC cannot be checked (no CRC_EXTRA), so
    /// it is skipped whole by its length byte. The header still counts for sequence numbers.
    Unknown(MavHeader, u32, &'a [u8]),
}

/// Parses every MAVLink 2 frame in `buf` (a datagram may carry several), calling `f` for each
/// good one and counting the rest in `stats`.
pub fn parse_datagram(buf: &[u8], stats: &mut WireStats, mut f: impl FnMut(MavHeader, MavMessage)) {
    parse_frames(buf, stats, |fr| {
        if let Frame::Message(h, m, _) = fr {
            f(h, m)
        }
    });
}

fn header_of(frame: &[u8]) -> MavHeader {
    MavHeader {
        system_id: u32::from(frame[5]),
        component_id: frame[6],
        sequence: frame[4],
    }
}

/// A MAVLink 2 frame's whole length (header, payload, checksum and any signature) and its
/// message id, read from a header of at least 10 bytes starting with `STX_V2`; nothing is
/// checked.
#[inline]
pub fn v2_shape(head: &[u8]) -> (usize, u32) {
    let sig = if head[2] & IFLAG_SIGNED != 0 { 13 } else { 0 };
    let msgid = u32::from(head[7]) | u32::from(head[8]) << 8 | u32::from(head[9]) << 16;
    (10 + head[1] as usize + 2 + sig, msgid)
}

/// Like [`parse_datagram`], handing over every well-framed frame with its raw bytes (for
/// .tlog files), frames of unknown message ids included.
pub fn parse_frames(buf: &[u8], stats: &mut WireStats, mut f: impl FnMut(Frame<'_>)) {
    let mut i = 0;
    while i < buf.len() {
        match buf[i] {
            STX_V2 => {
                if buf.len() - i < 12 {
                    stats.truncated += 1;
                    tracing::debug!(at = i, "truncated MAVLink 2 header");
                    return;
                }
                let len = buf[i + 1] as usize;
                let (total, msgid) = v2_shape(&buf[i..]);
                if buf.len() - i < total {
                    stats.truncated += 1;
                    tracing::debug!(at = i, len, "truncated MAVLink 2 frame");
                    return;
                }
                let frame = &buf[i..i + total];
                let payload = &frame[10..10 + len];
                let sent = u16::from_le_bytes([frame[10 + len], frame[11 + len]]);
                if sent != crc(&frame[1..10 + len], MavMessage::extra_crc(msgid)) {
                    if MavMessage::default_message_from_id(msgid).is_none() {
                        stats.unknown_id += 1;
                        tracing::trace!(msgid, "unknown message id");
                        f(Frame::Unknown(header_of(frame), msgid, frame));
                        i += total;
                        continue;
                    }
                    stats.bad_crc += 1;
                    tracing::debug!(msgid, "bad CRC");
                    // Resynchronise one byte on: a bad frame's length byte cannot be trusted.
                    i += 1;
                    continue;
                }
                match MavMessage::parse(MavlinkVersion::V2, msgid, payload) {
                    Ok(msg) => {
                        stats.frames += 1;
                        f(Frame::Message(header_of(frame), msg, frame));
                    }
                    Err(mavlink::error::ParserError::UnknownMessage { .. }) => {
                        stats.unknown_id += 1;
                        f(Frame::Unknown(header_of(frame), msgid, frame));
                    }
                    Err(e) => {
                        stats.undecodable += 1;
                        tracing::debug!(msgid, error = %e, "undecodable payload");
                    }
                }
                i += total;
            }
            STX_V1 => {
                if buf.len() - i < 8 {
                    stats.truncated += 1;
                    return;
                }
                let total = 6 + buf[i + 1] as usize + 2;
                if buf.len() - i < total {
                    stats.truncated += 1;
                    return;
                }
                let frame = &buf[i..i + total];
                let msgid = u32::from(frame[5]);
                let sent = u16::from_le_bytes([frame[total - 2], frame[total - 1]]);
                if sent == crc(&frame[1..total - 2], MavMessage::extra_crc(msgid)) {
                    stats.mavlink1 += 1;
                    tracing::debug!(msgid, "MAVLink 1 frame dropped");
                    i += total;
                } else {
                    stats.bad_crc += 1;
                    i += 1;
                }
            }
            _ => {
                stats.garbage_bytes += 1;
                i += 1;
            }
        }
    }
}

/// Appends one unsigned MAVLink 2 frame carrying `msg` to `out`: the same bytes as the
/// crate's `MAVLinkV2MessageRaw::serialize_message` (a test checks every message id), with
/// [`crc`] for the checksum. System ids are 8-bit here.
pub fn serialize(out: &mut Vec<u8>, header: MavHeader, msg: &MavMessage) {
    debug_assert!(header.system_id <= u32::from(u8::MAX));
    let start = out.len();
    let msgid = msg.message_id();
    let id = msgid.to_le_bytes();
    out.extend_from_slice(&[
        STX_V2,
        0,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
        id[0],
        id[1],
        id[2],
    ]);
    out.resize(start + 10 + 255, 0);
    // For MAVLink 2 the codec drops the payload's trailing zeros.
    let len = msg.ser(MavlinkVersion::V2, &mut out[start + 10..]);
    out.truncate(start + 10 + len);
    out[start + 1] = len as u8;
    let sum = crc(&out[start + 1..], MavMessage::extra_crc(msgid));
    out.extend_from_slice(&sum.to_le_bytes());
}

/// One MAVLink 2 frame as its own buffer, with room for the largest frame: [`serialize`]
/// writes the payload into 255 bytes before cutting it, and a signature may follow, so a
/// smaller buffer would be grown once or twice for every frame.
pub fn frame(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut v = Vec::with_capacity(MAX_FRAME);
    serialize(&mut v, header, msg);
    v
}

/// Largest datagram [`Packer`] builds: frames beyond it start a new one. Below the Ethernet
/// MTU, so no datagram is ever fragmented.
pub const MAX_PACKED: usize = 1400;

/// Frames for one destination, packed into as few datagrams as fit [`MAX_PACKED`]: MAVLink
/// over UDP allows several frames per datagram (the autopilots parse a byte stream), and a
/// datagram costs the kernel far more than its bytes. 250 vehicles behind one port then
/// take about a dozen datagrams per control step instead of 250.
#[derive(Debug, Default)]
pub struct Packer {
    buf: Vec<u8>,
    frames: usize,
}

impl Packer {
    /// Whether `frame` can join what is packed (anything joins an empty packer).
    pub fn fits(&self, frame: &[u8]) -> bool {
        self.buf.is_empty() || self.buf.len() + frame.len() <= MAX_PACKED
    }

    pub fn push(&mut self, frame: &[u8]) {
        self.buf.extend_from_slice(frame);
        self.frames += 1;
    }

    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Frames packed so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The datagram, leaving the packer empty.
    pub fn take(&mut self) -> Vec<u8> {
        self.frames = 0;
        std::mem::take(&mut self.buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 7,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn hdr() -> MavHeader {
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 9,
        }
    }

    #[test]
    fn round_trip_two_frames_in_one_datagram() {
        let mut buf = frame(hdr(), &hb());
        serialize(&mut buf, hdr(), &hb());
        let mut st = WireStats::default();
        let mut got = vec![];
        parse_datagram(&buf, &mut st, |h, m| got.push((h, m)));
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0, hdr());
        assert_eq!(st.frames, 2);
        assert_eq!(st.rejected(), 0);
    }

    #[test]
    fn bad_crc_truncated_and_garbage_are_counted() {
        let good = frame(hdr(), &hb());
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xff;
        let mut st = WireStats::default();
        parse_datagram(&bad, &mut st, |_, _| panic!("bad frame delivered"));
        assert_eq!(st.bad_crc, 1);
        let mut st = WireStats::default();
        parse_datagram(&good[..good.len() - 3], &mut st, |_, _| panic!());
        assert_eq!(st.truncated, 1);
        let mut st = WireStats::default();
        let mut garbage = vec![1u8, 2, 3];
        garbage.extend_from_slice(&good);
        let mut count = 0;
        parse_datagram(&garbage, &mut st, |_, _| count += 1);
        assert_eq!((count, st.garbage_bytes), (1, 3));
    }

    #[test]
    fn unknown_id_and_v1_are_counted() {
        let mut f = frame(hdr(), &hb());
        // Message id 0x00ABCD is not in the dialect.
        f[7] = 0xCD;
        f[8] = 0xAB;
        let mut st = WireStats::default();
        parse_datagram(&f, &mut st, |_, _| panic!());
        assert_eq!(st.unknown_id, 1);
        // Skipped whole, with its header kept: a good frame after it is still read, and no
        // byte of it counts as garbage.
        let mut two = f.clone();
        serialize(&mut two, hdr(), &hb());
        let mut st = WireStats::default();
        let mut seen = vec![];
        parse_frames(&two, &mut st, |fr| match fr {
            Frame::Unknown(h, id, raw) => seen.push((h.sequence, id, raw.len())),
            Frame::Message(h, _, _) => seen.push((h.sequence, 0, 0)),
        });
        assert_eq!(seen, vec![(9, 0xABCD, f.len()), (9, 0, 0)]);
        assert_eq!((st.unknown_id, st.garbage_bytes, st.frames), (1, 0, 1));

        let mut v1 = Vec::new();
        let mut raw = mavlink::MAVLinkV1MessageRaw::new();
        raw.serialize_message(hdr(), &hb());
        v1.extend_from_slice(raw.raw_bytes());
        let mut st = WireStats::default();
        parse_datagram(&v1, &mut st, |_, _| panic!());
        assert_eq!(st.mavlink1, 1);
    }

    #[test]
    fn random_bytes_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut st = WireStats::default();
        for _ in 0..2000 {
            let n = rng.random_range(0..300);
            let mut b: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            if n > 2 && rng.random_bool(0.3) {
                b[0] = STX_V2;
            }
            parse_datagram(&b, &mut st, |_, _| {});
        }
    }

    /// Our framing and checksum give the crate's bytes: every message id of the dialect, each
    /// with its default payload and with payloads decoded from random bytes (trailing zeros,
    /// full lengths, every sequence and id byte), and the checksum of random data.
    #[test]
    fn framing_and_checksum_match_the_crate() {
        use mavlink::MAVLinkV2MessageRaw;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let theirs = |h: MavHeader, m: &MavMessage| {
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.serialize_message(h, m);
            raw.raw_bytes().to_vec()
        };
        let mut ids = 0;
        for id in 0..=u32::from(u16::MAX) {
            let Some(m) = MavMessage::default_message_from_id(id) else {
                continue;
            };
            ids += 1;
            let mut msgs = vec![m];
            for _ in 0..8 {
                let n = rng.random_range(1..=255);
                let payload: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                if let Ok(m) = MavMessage::parse(MavlinkVersion::V2, id, &payload) {
                    msgs.push(m);
                }
            }
            for m in &msgs {
                let h = MavHeader {
                    system_id: rng.random_range(0..=255),
                    component_id: rng.random(),
                    sequence: rng.random(),
                };
                assert_eq!(frame(h, m), theirs(h, m), "message id {id}");
            }
        }
        assert!(ids > 200, "{ids} message ids");
        for _ in 0..500 {
            let n = rng.random_range(0..300);
            let data: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            let extra = rng.random();
            assert_eq!(crc(&data, extra), mavlink::calculate_crc(&data, extra));
        }
    }
}
