use super::*;
use crate::wire::{self, Frame, WireStats};
use mavlink::dialects::ardupilotmega::*;
use std::path::Path;

fn key(b: u8) -> Key {
    Key::new([b; KEY_LEN])
}

fn hb() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 4,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

const H: MavHeader = MavHeader {
    system_id: 7,
    component_id: 1,
    sequence: 9,
};

/// 2026-12-16 in signing time.
const NOW: Stamp = Stamp(37_000_000_000_000);

fn parsed(bytes: &[u8]) -> Vec<(MavMessage, Vec<u8>)> {
    let mut st = WireStats::default();
    let mut out = vec![];
    wire::parse_frames(bytes, &mut st, |f| {
        if let Frame::Message(_, m, raw) = f {
            out.push((m, raw.to_vec()))
        }
    });
    out
}

#[test]
fn a_signed_frame_parses_and_verifies_once() {
    let mut s = Signer::new(key(3), 2);
    let f = s.frame(NOW, H, &hb());
    assert_eq!(f.len(), 12 + 9 + 13, "heartbeat payload, CRC and signature");
    let got = parsed(&f);
    assert_eq!(got.len(), 1, "the CRC covers the signed flag");
    assert_eq!(got[0].0, hb());
    let mut v = Verifier::new(key(3));
    assert_eq!(v.check(NOW, &got[0].1), Verdict::Accepted);
    assert_eq!(v.check(NOW, &got[0].1), Verdict::Replayed, "a replay");
    let later = s.frame(NOW, H, &hb());
    assert_eq!(v.check(NOW, &later), Verdict::Accepted, "the next one");
    assert_eq!(
        v.stats,
        SigningStats {
            accepted: 2,
            replayed: 1,
            ..Default::default()
        }
    );
}

#[test]
fn timestamps_of_a_stream_never_repeat_nor_go_back() {
    let mut s = Signer::new(key(3), 0);
    let stamp = |f: &[u8]| {
        let mut b = [0u8; 8];
        b[..6].copy_from_slice(&f[f.len() - 12..f.len() - 6]);
        u64::from_le_bytes(b)
    };
    let a = stamp(&s.frame(NOW, H, &hb()));
    let b = stamp(&s.frame(NOW, H, &hb()));
    let c = stamp(&s.frame(Stamp(NOW.0 - 1000), H, &hb()));
    assert_eq!(a, NOW.0);
    assert_eq!(b, a + 1);
    assert_eq!(c, b + 1);
}

#[test]
fn wrong_keys_flipped_signatures_unsigned_and_stale_streams_are_refused() {
    let f = Signer::new(key(3), 0).frame(NOW, H, &hb());
    assert_eq!(Verifier::new(key(4)).check(NOW, &f), Verdict::BadSignature);
    let mut flipped = f.clone();
    *flipped.last_mut().unwrap() ^= 1;
    assert_eq!(
        Verifier::new(key(3)).check(NOW, &flipped),
        Verdict::BadSignature
    );
    // A changed timestamp breaks the signature too (it is signed).
    let mut restamped = f.clone();
    let n = restamped.len();
    restamped[n - 12] ^= 0x40;
    assert_eq!(
        Verifier::new(key(3)).check(NOW, &restamped),
        Verdict::BadSignature
    );
    assert_eq!(
        Verifier::new(key(3)).check(NOW, &wire::frame(H, &hb())),
        Verdict::Unsigned
    );
    assert_eq!(Verifier::new(key(3)).check(NOW, &[]), Verdict::Unsigned);
    // A stream first heard two minutes behind what we know is a recording.
    let old = Signer::new(key(3), 0).frame(Stamp(NOW.0 - 120 * 100_000), H, &hb());
    assert_eq!(Verifier::new(key(3)).check(NOW, &old), Verdict::Stale);
    let recent = Signer::new(key(3), 0).frame(Stamp(NOW.0 - 30 * 100_000), H, &hb());
    assert_eq!(Verifier::new(key(3)).check(NOW, &recent), Verdict::Accepted);
}

#[test]
fn streams_are_told_apart_by_link_system_and_component() {
    let mut v = Verifier::new(key(3));
    let a = Signer::new(key(3), 0).frame(NOW, H, &hb());
    let b = Signer::new(key(3), 1).frame(NOW, H, &hb());
    let c = Signer::new(key(3), 0).frame(NOW, MavHeader { system_id: 8, ..H }, &hb());
    for f in [&a, &b, &c] {
        assert_eq!(v.check(NOW, f), Verdict::Accepted);
    }
    assert_eq!(v.check(NOW, &a), Verdict::Replayed);
}

#[test]
fn a_hand_built_frame_signs_as_a_generated_one() {
    let unsigned = wire::frame(H, &hb());
    let by_hand = Signer::new(key(5), 1).sign_frame(NOW, &unsigned).unwrap();
    let generated = Signer::new(key(5), 1).frame(NOW, H, &hb());
    assert_eq!(by_hand, generated);
    assert!(
        Signer::new(key(5), 1).sign_frame(NOW, &by_hand).is_none(),
        "signed already"
    );
    assert!(
        Signer::new(key(5), 1)
            .sign_frame(NOW, &unsigned[..5])
            .is_none()
    );
}

#[test]
fn the_crate_and_we_agree_on_signatures() {
    use mavlink::{SigningConfig, SigningData};
    let now = Stamp::of_unix_us(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_micros() as u64,
    );
    let ours = Signer::new(key(9), 0).frame(now, H, &hb());
    let theirs = SigningData::from_config(SigningConfig::new([9; 32], 0, false, false));
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..ours.len()].copy_from_slice(&ours);
    assert!(theirs.verify_signature(&raw), "the crate accepts ours");

    let signer = SigningData::from_config(SigningConfig::new([9; 32], 0, true, false));
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_for_signing(H, &hb());
    signer.sign_message(&mut raw);
    let mut v = Verifier::new(key(9));
    assert_eq!(
        v.check(now, raw.raw_bytes()),
        Verdict::Accepted,
        "we accept the crate's"
    );
}

#[test]
fn key_files_are_hex_or_raw_and_never_zero() {
    let p = Path::new("fleet.key");
    let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";
    let k = Key::parse(hex.as_bytes(), p).unwrap();
    assert_eq!(k.0[1], 0x11);
    assert_eq!(k.0[31], 0xFF);
    assert_eq!(Key::parse(&[7u8; 32], p).unwrap(), key(7));
    let e = Key::parse(b"abcdef", p).unwrap_err().to_string();
    assert_eq!(
        e,
        "fleet.key: a signing key file holds 64 hexadecimal digits or 32 raw bytes; found 6 hexadecimal digits"
    );
    let e = Key::parse(&[1u8; 31], p).unwrap_err().to_string();
    assert!(e.ends_with("found 31 bytes"), "{e}");
    let e = Key::parse(&[0u8; 32], p).unwrap_err().to_string();
    assert!(e.contains("all-zero key is refused"), "{e}");
    let e = Key::load(Path::new("/nonexistent/fleet.key"))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("/nonexistent/fleet.key: cannot read the signing key"),
        "{e}"
    );
    assert_eq!(format!("{:?}", key(7)), "Key(..)", "no secret in logs");
}

#[test]
fn signing_time_starts_in_2015() {
    assert_eq!(Stamp::of_unix_us(1_420_070_400_000_000), Stamp(0));
    assert_eq!(Stamp::of_unix_us(1_420_070_401_000_000), Stamp(100_000));
    assert_eq!(Stamp::of_unix_us(0), Stamp(0));
    assert_eq!(Stamp(5).after(Duration::from_millis(1)), Stamp(105));
}
