//! tlog reader: round trip through the recorder's TlogWriter (MAVLink 1, 2 and signed 2),
//! damage handling, and the shared dronekit log (pymavlink reads 76,791 records from it).

use mavid::data::tlog::{BadFrameKind, TlogItem, TlogReader, TlogWriter};
use mavlink::dialects::ardupilotmega::{MavMessage, ATTITUDE_DATA};
use mavlink::{MavHeader, MavlinkVersion};
use std::path::PathBuf;

#[path = "common/skip.rs"]
mod skip;

/// The shared log `name`, or None after recording that `test` is skipped without it.
fn shared(test: &str, name: &str) -> Option<PathBuf> {
    let base = std::env::var("MAVID_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let p = base.join("flight-logs").join(name);
    if p.exists() {
        Some(p)
    } else {
        skip::skip(
            test,
            &format!(
                "{} not found (no shared data; set MAVID_SHARED_DATA)",
                p.display()
            ),
        );
        None
    }
}

fn attitude(k: u32) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: 1000 + 20 * k,
        roll: 0.01 * k as f32,
        pitch: -0.02 * k as f32,
        yaw: 3.0,
        rollspeed: 0.5,
        pitchspeed: 0.25,
        yawspeed: -0.125,
    })
}

fn frame(version: MavlinkVersion, seq: u8, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    };
    mavlink::write_versioned_msg(&mut buf, version, header, msg).unwrap();
    buf
}

/// Turn a MAVLink 2 frame into a signed one: set the flag, recompute the CRC, append 13 bytes.
fn signed(mut f: Vec<u8>) -> Vec<u8> {
    f[2] |= 0x01;
    let len = f[1] as usize;
    let crc = mavlink::calculate_crc(&f[1..10 + len], 39); // ATTITUDE CRC_EXTRA
    f[10 + len] = (crc & 0xff) as u8;
    f[11 + len] = (crc >> 8) as u8;
    f.extend_from_slice(&[7u8; 13]);
    f
}

fn temp_dir(tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir = std::env::temp_dir().join(format!("mavid-{tag}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Records: 10 × MAVLink 1, 10 × MAVLink 2, 10 × signed MAVLink 2.
fn sample_tlog() -> (Vec<u8>, Vec<(u64, MavMessage)>) {
    let dir = temp_dir("tlog");
    let path = dir.join("run.tlog");
    let mut w = TlogWriter::create(&path).unwrap();
    let mut expect = Vec::new();
    for k in 0..30u32 {
        let msg = attitude(k);
        let f = match k / 10 {
            0 => frame(MavlinkVersion::V1, k as u8, &msg),
            1 => frame(MavlinkVersion::V2, k as u8, &msg),
            _ => signed(frame(MavlinkVersion::V2, k as u8, &msg)),
        };
        let t = 1_700_000_000_000_000 + 20_000 * u64::from(k);
        w.write_record(t, &f).unwrap();
        expect.push((t, msg));
    }
    assert_eq!(w.records(), 30);
    w.sync().unwrap();
    drop(w);
    let data = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    (data, expect)
}

/// Bytes of one MAVLink 1 ATTITUDE record: 8-byte time + 6 header + 28 payload + 2 CRC.
const V1_RECORD: usize = 8 + 6 + 28 + 2;

#[test]
fn writer_output_reads_back_exactly_with_versions_and_signature() {
    let (data, expect) = sample_tlog();
    let mut r = TlogReader::new(&data);
    let items: Vec<_> = r.by_ref().collect();
    assert_eq!(items.len(), 30);
    for (k, (item, (t, msg))) in items.iter().zip(&expect).enumerate() {
        let TlogItem::Message(m) = item else {
            panic!("record {k} not decoded: {item:?}")
        };
        assert_eq!(m.unix_time_us, *t);
        assert_eq!(&m.message, msg);
        assert_eq!(m.header.sequence, k as u8);
        let v = if k < 10 {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        };
        assert_eq!(m.version, v);
        assert_eq!(m.signed, k >= 20, "record {k}");
    }
    let s = r.stats();
    assert_eq!(
        (s.messages, s.skipped_bytes, s.crc_failures, s.undecodable),
        (30, 0, 0, 0)
    );
    assert!(!s.truncated);
}

#[test]
fn bad_checksum_is_skipped_whole_and_counted() {
    let (mut data, _) = sample_tlog();
    data[3 * V1_RECORD + 8 + 6 + 4] ^= 0x55; // a payload byte of record 3
    let mut r = TlogReader::new(&data);
    let items: Vec<_> = r.by_ref().collect();
    assert_eq!(items.len(), 30);
    assert!(
        matches!(&items[3], TlogItem::Bad(b) if b.kind == BadFrameKind::Crc && b.message_id == 30)
    );
    assert_eq!(r.stats().messages, 29);
    assert_eq!(r.stats().crc_failures, 1);
    assert_eq!(r.stats().skipped_bytes, 0);
}

#[test]
fn garbage_between_records_is_skipped_and_counted() {
    let (data, _) = sample_tlog();
    let mut bad = data[..5 * V1_RECORD].to_vec();
    bad.extend_from_slice(&[0xFE, 0x01, 0x02, 0xFD, 0x00, 0x33, 0x44]);
    bad.extend_from_slice(&data[5 * V1_RECORD..]);
    let mut r = TlogReader::new(&bad);
    let n = r
        .by_ref()
        .filter(|i| matches!(i, TlogItem::Message(_)))
        .count();
    assert_eq!(n, 30);
    assert_eq!(r.stats().skipped_bytes, 7);
}

#[test]
fn file_cut_inside_a_record_keeps_every_complete_record() {
    let (data, _) = sample_tlog();
    let cut = &data[..7 * V1_RECORD + 20];
    let mut r = TlogReader::new(cut);
    let n = r.by_ref().count();
    assert_eq!(n, 7);
    assert!(r.stats().truncated);
    assert_eq!(r.stats().skipped_bytes, 20);
}

#[test]
fn dronekit_tlog_has_the_records_pymavlink_reads() {
    let Some(path) = shared(
        "data_tlog/dronekit_tlog_has_the_records_pymavlink_reads",
        "arducopter-dronekit-flight.tlog",
    ) else {
        return;
    };
    let data = std::fs::read(path).unwrap();
    let mut r = TlogReader::new(&data);
    let records = r.by_ref().count();
    let s = r.stats();
    // pymavlink: 76,791 = 75,477 messages + 1,314 BAD_DATA (bad CRC, all msgid 142)
    assert_eq!(records, 76_791);
    assert_eq!(s.messages, 75_477);
    assert_eq!(s.crc_failures, 1_314);
    assert_eq!(s.undecodable, 0);
}

#[test]
fn samples_with_boot_time_go_on_the_vehicle_clock() {
    // records written with up to 9 ms of jitter; time_boot_ms exact at 20 ms steps
    let mut data = Vec::new();
    for k in 0..50u32 {
        let jitter = u64::from((k * 7919) % 10) * 1000;
        let t = 1_700_000_000_000_000 + 20_000 * u64::from(k) + 5_000 + jitter;
        data.extend_from_slice(&t.to_be_bytes());
        data.extend(frame(MavlinkVersion::V2, k as u8, &attitude(k)));
    }
    let log = mavid::data::tlog::read_tlog(&data, &|_| true);
    let (times, _, _) = log.series("ATTITUDE.roll").unwrap();
    let steps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(steps.iter().all(|d| (d - 0.02).abs() < 1e-6), "{steps:?}");
    // the offset is the median latency: within the jitter of the record times
    let first_record = 1_700_000_000.0 + 0.005;
    assert!((times[0] - first_record).abs() < 0.010, "{}", times[0]);
}
