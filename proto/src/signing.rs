//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>), as state
//! machines fed the time.
//!
//! The crate's own `SigningData` reads the system clock under a mutex; here the signing
//! timestamp comes from the caller, so signed flights run in virtual time, sped up and in
//! lock-step like any other. The crate still lays out the frame and computes every signature
//! (`MAVLinkV2MessageRaw::calculate_signature`); this module keeps the timestamps: strictly
//! increasing per stream when sending, and when receiving, a stream's frames must be newer
//! than the last one accepted (replay protection) and a new stream may not start more than a
//! minute behind the newest time known.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, Message};
use rustc_hash::FxHashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Length of a signing key (bytes).
pub const KEY_LEN: usize = 32;
const IFLAG_SIGNED: u8 = 0x01;
/// Link id, timestamp and signature that follow the CRC of a signed frame.
const SIGNATURE_LEN: usize = 13;
/// Unix time (s) of the signing epoch, 1 January 2015 00:00 UTC.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// Timestamps count 10 us ticks.
const TICKS_PER_S: u64 = 100_000;
/// The spec's window for a new stream: one minute behind the newest timestamp known.
const NEW_STREAM_WINDOW: u64 = 60 * TICKS_PER_S;
/// Timestamps are 48 bits on the wire.
const STAMP_MASK: u64 = (1 << 48) - 1;

/// A shared secret. Its bytes never appear in `Debug` output or logs.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)")
    }
}

/// Why a key file was refused.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("{path}: cannot read the signing key: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path}: a signing key file holds 64 hexadecimal digits or 32 raw bytes; found {found}"
    )]
    Format { path: PathBuf, found: String },
    #[error("{path}: the all-zero key is refused (autopilots read it as signing disabled)")]
    Zero { path: PathBuf },
}

impl Key {
    pub fn new(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// Reads a key file: 64 hex digits (surrounding white space allowed, as written by
    /// `openssl rand -hex 32`), or exactly 32 raw bytes.
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let bytes = std::fs::read(path).map_err(|source| KeyError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&bytes, path)
    }

    /// The key in `bytes` (the contents of the file `path`, named in errors).
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Self, KeyError> {
        let text = std::str::from_utf8(bytes).ok().map(str::trim);
        let key = match text {
            Some(t) if t.len() == 2 * KEY_LEN && t.bytes().all(|b| b.is_ascii_hexdigit()) => {
                let mut k = [0u8; KEY_LEN];
                for (i, byte) in k.iter_mut().enumerate() {
                    *byte =
                        u8::from_str_radix(&t[2 * i..2 * i + 2], 16).expect("checked hex digits");
                }
                k
            }
            _ if bytes.len() == KEY_LEN => bytes.try_into().expect("checked length"),
            _ => {
                let found = match text {
                    Some(t) if !t.is_empty() && t.bytes().all(|b| b.is_ascii_hexdigit()) => {
                        format!("{} hexadecimal digits", t.len())
                    }
                    _ => format!("{} bytes", bytes.len()),
                };
                return Err(KeyError::Format {
                    path: path.to_owned(),
                    found,
                });
            }
        };
        if key == [0; KEY_LEN] {
            return Err(KeyError::Zero {
                path: path.to_owned(),
            });
        }
        Ok(Self(key))
    }
}

/// A point on the signing clock: 10 us ticks since 1 January 2015.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct Stamp(pub u64);

impl Stamp {
    /// The signing time of Unix time `unix_us` (us).
    pub fn of_unix_us(unix_us: u64) -> Self {
        Self((unix_us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10) & STAMP_MASK)
    }

    /// `t` later.
    pub fn after(self, t: Duration) -> Self {
        let ticks = u64::try_from(t.as_micros() / 10).unwrap_or(u64::MAX);
        Self(self.0.saturating_add(ticks) & STAMP_MASK)
    }
}

/// Signs what one sender sends.
#[derive(Debug)]
pub struct Signer {
    key: Key,
    link_id: u8,
    last: u64,
}

impl Signer {
    pub fn new(key: Key, link_id: u8) -> Self {
        Self {
            key,
            link_id,
            last: 0,
        }
    }

    /// A signed frame carrying `msg`, stamped `now` or just after the last one sent,
    /// whichever is later (timestamps of a stream never repeat).
    pub fn frame(&mut self, now: Stamp, header: MavHeader, msg: &MavMessage) -> Vec<u8> {
        self.sign_unsigned(now, &crate::wire::frame(header, msg), msg.message_id())
    }

    /// Signs an unsigned MAVLink 2 frame built by hand (its CRC is recomputed over the
    /// signed flag). `None` when `frame` is no whole unsigned MAVLink 2 frame of a known id.
    pub fn sign_frame(&mut self, now: Stamp, frame: &[u8]) -> Option<Vec<u8>> {
        let len = *frame.get(1)? as usize;
        if frame[0] != 0xFD || frame.len() != 12 + len || frame[2] & IFLAG_SIGNED != 0 {
            return None;
        }
        let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        MavMessage::default_message_from_id(msgid)?;
        Some(self.sign_unsigned(now, frame, msgid))
    }

    /// Signs a whole unsigned MAVLink 2 frame of message `msgid`.
    fn sign_unsigned(&mut self, now: Stamp, frame: &[u8], msgid: u32) -> Vec<u8> {
        let len = frame.len() - 12;
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
        *raw.incompatibility_flags_mut() |= IFLAG_SIGNED;
        // The flag byte is part of the checksum: recompute it with the flag set.
        let crc = crate::wire::crc(&raw.as_slice()[1..10 + len], MavMessage::extra_crc(msgid));
        raw.as_mut_slice()[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
        self.seal(now, &mut raw);
        raw.raw_bytes().to_vec()
    }

    fn seal(&mut self, now: Stamp, raw: &mut MAVLinkV2MessageRaw) {
        let stamp = now.0.max(self.last + 1) & STAMP_MASK;
        self.last = stamp;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&stamp.to_le_bytes()[..6]);
        *raw.signature_link_id_mut() = self.link_id;
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }
}

/// What a receiver made of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Accepted,
    Unsigned,
    BadSignature,
    /// Not newer than the last accepted frame of its stream.
    Replayed,
    /// A stream heard for the first time more than a minute behind the newest time known.
    Stale,
}

/// Frames refused or accepted by signature, by reason. Counters only ever grow.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SigningStats {
    pub accepted: u64,
    pub unsigned: u64,
    pub bad_signature: u64,
    pub replayed: u64,
    pub stale: u64,
}

impl SigningStats {
    pub fn rejected(&self) -> u64 {
        self.unsigned + self.bad_signature + self.replayed + self.stale
    }

    pub fn add(&mut self, o: &SigningStats) {
        self.accepted += o.accepted;
        self.unsigned += o.unsigned;
        self.bad_signature += o.bad_signature;
        self.replayed += o.replayed;
        self.stale += o.stale;
    }
}

/// Checks what one receiver hears. Streams are added only for correctly signed frames,
/// so a forger cannot grow the table.
#[derive(Debug)]
pub struct Verifier {
    key: Key,
    /// Last accepted timestamp per (link id, system id, component id).
    streams: FxHashMap<(u8, u8, u8), u64>,
    newest: u64,
    pub stats: SigningStats,
}

impl Verifier {
    pub fn new(key: Key) -> Self {
        Self {
            key,
            streams: FxHashMap::default(),
            newest: 0,
            stats: SigningStats::default(),
        }
    }

    /// Judges one whole MAVLink 2 frame (as `wire::parse_frames` hands it over) heard at
    /// `now`, and counts the verdict.
    pub fn check(&mut self, now: Stamp, frame: &[u8]) -> Verdict {
        let v = self.judge(now, frame);
        let s = &mut self.stats;
        match v {
            Verdict::Accepted => s.accepted += 1,
            Verdict::Unsigned => s.unsigned += 1,
            Verdict::BadSignature => s.bad_signature += 1,
            Verdict::Replayed => s.replayed += 1,
            Verdict::Stale => s.stale += 1,
        }
        if v != Verdict::Accepted {
            tracing::debug!(verdict = ?v, "frame refused by its signature");
        }
        v
    }

    fn judge(&mut self, now: Stamp, frame: &[u8]) -> Verdict {
        self.newest = self.newest.max(now.0);
        if frame.len() < 12 + SIGNATURE_LEN || frame[0] != 0xFD || frame[2] & IFLAG_SIGNED == 0 {
            return Verdict::Unsigned;
        }
        let len = frame[1] as usize;
        if frame.len() != 12 + len + SIGNATURE_LEN {
            return Verdict::BadSignature;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
        // The signature first, as the reference C library does: a frame is called a replay
        // only when it is genuine.
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        if sig != raw.signature_value() {
            return Verdict::BadSignature;
        }
        let stamp = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), frame[5], frame[6]);
        match self.streams.get(&stream) {
            Some(&last) if stamp <= last => return Verdict::Replayed,
            None if stamp.saturating_add(NEW_STREAM_WINDOW) < self.newest => {
                return Verdict::Stale;
            }
            _ => {}
        }
        self.streams.insert(stream, stamp);
        self.newest = self.newest.max(stamp);
        Verdict::Accepted
    }
}

/// Signed MAVLink 2 from a sender's side and a receiver's: what a link with a key needs.
#[derive(Debug)]
pub struct Signing {
    pub signer: Signer,
    pub verifier: Verifier,
    /// The signing time of local time zero.
    pub epoch: Stamp,
}

impl Signing {
    /// `epoch` is the signing time at which the owner's clock reads zero: the wall clock at
    /// the start in a real-time run; any fixed value makes a virtual-time run repeatable.
    pub fn new(key: Key, link_id: u8, epoch: Stamp) -> Self {
        Self {
            signer: Signer::new(key.clone(), link_id),
            verifier: Verifier::new(key),
            epoch,
        }
    }

    pub fn frame(&mut self, now: Duration, header: MavHeader, msg: &MavMessage) -> Vec<u8> {
        self.signer.frame(self.epoch.after(now), header, msg)
    }

    pub fn check(&mut self, now: Duration, frame: &[u8]) -> Verdict {
        self.verifier.check(self.epoch.after(now), frame)
    }
}

#[cfg(test)]
mod tests;
