//! Bounded fuzz of every reader: files cut at random offsets and with random bytes flipped are
//! read as far as they are readable, report what was skipped, and never panic.

use mavid::data::log::Format;
use mavid::data::open::read_bytes;
use mavid::data::tlog::{TlogItem, TlogReader};
use mavlink::dialects::ardupilotmega::{MavMessage, ATTITUDE_DATA};
use mavlink::{MavHeader, MavlinkVersion};
use proptest::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

#[path = "common/skip.rs"]
mod skip;

/// `n` ATTITUDE records, MAVLink 1 and 2 alternating (44 and 48 bytes).
fn synthetic_tlog(n: usize) -> Vec<u8> {
    let mut out = Vec::new();
    for k in 0..n {
        let msg = MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: k as u32 + 1,
            roll: k as f32 + 0.5,
            pitch: 0.25,
            yaw: -1.0,
            rollspeed: 0.125,
            pitchspeed: 0.5,
            yawspeed: 2.0,
        });
        let version = if k % 2 == 0 {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        };
        out.extend_from_slice(&(1_000_000u64 * k as u64).to_be_bytes());
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: k as u8,
        };
        mavlink::write_versioned_msg(&mut out, version, h, &msg).unwrap();
    }
    out
}

/// The first `max` bytes of a shared log, if present. When it is absent the case fuzzes a
/// synthetic tlog instead, and the first such case records the shared logs' part as skipped.
fn shared_prefix(name: &str, max: usize) -> Option<Vec<u8>> {
    static RECORDED: AtomicBool = AtomicBool::new(false);
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let path = base.join("flight-logs").join(name);
    let Ok(data) = std::fs::read(&path) else {
        if !RECORDED.load(Ordering::Relaxed) {
            skip::skip(
                "data_fuzz/damaged_shared_logs_never_panic",
                &format!(
                    "{} not found (no shared data; set MAVID_SHARED_DATA): fuzzed a synthetic \
                     tlog in its place",
                    path.display()
                ),
            );
            RECORDED.store(true, Ordering::Relaxed);
        }
        return None;
    };
    Some(data[..data.len().min(max)].to_vec())
}

fn damage(mut data: Vec<u8>, cut: f64, flips: &[(f64, u8)]) -> Vec<u8> {
    let len = ((data.len() as f64) * cut) as usize;
    data.truncate(len.max(1));
    let n = data.len();
    for &(at, x) in flips {
        let i = ((n as f64) * at) as usize % n;
        data[i] ^= x | 1;
    }
    data
}

#[test]
fn a_damaged_length_that_ends_on_a_look_alike_start_of_frame_loses_only_its_record() {
    // The MAVLink 1 record at byte 2852 gets its length byte 28 flipped to 209: the frame it
    // claims ends where a later record's timestamp (67 s = 0x03FE5CC0 µs) holds 0xFE, which
    // looks like the start of a frame. That is no evidence of an intact layout: the reader
    // resynchronises byte by byte and loses only the damaged record (it used to skip the whole
    // claimed frame and four good records with it).
    let data = damage(
        synthetic_tlog(200),
        0.3695135466161925,
        &[(0.8417908427571454, 204)],
    );
    assert_eq!(data[2852 + 9], 28 ^ 205);
    let good = TlogReader::new(&data)
        .filter(|i| matches!(i, TlogItem::Message(_)))
        .count();
    assert_eq!(good, 72);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, .. ProptestConfig::default() })]

    /// Each flipped byte can spoil the record it is in and at most one neighbour, so a damaged
    /// synthetic tlog still yields every complete record before the cut but 2 per flip.
    #[test]
    fn damaged_tlog_loses_at_most_two_records_per_flipped_byte(
        cut in 0.05f64..1.0,
        flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 0..6),
    ) {
        let clean = synthetic_tlog(200);
        let data = damage(clean, cut, &flips);
        // complete records before the cut: pairs of 44 + 48 bytes
        let pairs = data.len() / 92;
        let complete = 2 * pairs + usize::from(data.len() % 92 >= 44);
        let mut r = TlogReader::new(&data);
        let good = r.by_ref().filter(|i| matches!(i, TlogItem::Message(_))).count();
        let s = r.stats().clone();
        prop_assert_eq!(s.bytes, data.len() as u64);
        prop_assert!(good <= complete);
        prop_assert!(good + 2 * flips.len() >= complete,
            "good {} complete {} flips {}", good, complete, flips.len());
        prop_assert!(s.skipped_bytes <= data.len() as u64);
    }

    #[test]
    fn damaged_shared_logs_never_panic(
        which in 0usize..4,
        cut in 0.0f64..1.0,
        flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 0..16),
    ) {
        let (name, format) = [
            ("arducopter-dronekit-flight.tlog", Format::Tlog),
            ("sample_log_small.ulg", Format::Ulog),
            ("sample.ulg", Format::Ulog),
            ("arducopter-3.3-30-3-2015_73.BIN", Format::Dataflash),
        ][which];
        let (base, format) = match shared_prefix(name, 200_000) {
            Some(b) => (b, format),
            None => (synthetic_tlog(100), Format::Tlog),
        };
        let data = damage(base, cut, &flips);
        // any outcome but a panic is acceptable; a log that is read accounts for its bytes
        if let Ok(log) = read_bytes(&data, format, &|_| true, None, None) {
            prop_assert_eq!(log.stats.bytes, data.len() as u64);
            prop_assert!(log.stats.skipped_bytes <= data.len() as u64);
        }
    }

    #[test]
    fn random_bytes_never_panic_any_reader(
        data in proptest::collection::vec(any::<u8>(), 0..2048),
        f in 0usize..4,
    ) {
        let format = [Format::Tlog, Format::Ulog, Format::Dataflash, Format::Csv][f];
        let mut bytes = data;
        if f == 1 && bytes.len() >= 16 {
            bytes[..7].copy_from_slice(&[0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35]);
        }
        if f == 2 && bytes.len() >= 3 {
            bytes[0] = 0xA3;
            bytes[1] = 0x95;
        }
        let _ = read_bytes(&bytes, format, &|_| true, None, Some(0.01));
    }
}
