//! ULog and DataFlash readers on small files built here byte by byte (no shared data needed):
//! nested types, arrays, trailing padding, multi-instance topics, Euler angles from
//! quaternions, DataFlash scaling and degrees → radians, counted damage; CSV logs.

use mavid::data::dataflash::read_dataflash;
use mavid::data::log::Format;
use mavid::data::open::read_bytes;
use mavid::data::ulog::read_ulog;

fn ulog_msg(out: &mut Vec<u8>, ty: u8, body: &[u8]) {
    out.extend_from_slice(&(body.len() as u16).to_le_bytes());
    out.push(ty);
    out.extend_from_slice(body);
}

/// `vehicle_attitude` (nested `vec3`, float[4] q, trailing padding not written) with two
/// instances, 5 samples each.
fn sample_ulog() -> Vec<u8> {
    let mut f = b"ULog\x01\x12\x35\x01".to_vec();
    f.extend_from_slice(&1_000_000u64.to_le_bytes());
    ulog_msg(&mut f, b'F', b"vec3:float x;float y;float z;");
    ulog_msg(
        &mut f,
        b'F',
        b"vehicle_attitude:uint64_t timestamp;float[4] q;vec3 rate;int16_t k;uint8_t[6] _padding0;",
    );
    for (multi, id) in [(0u8, 3u16), (1, 4)] {
        let mut a = vec![multi];
        a.extend_from_slice(&id.to_le_bytes());
        a.extend_from_slice(b"vehicle_attitude");
        ulog_msg(&mut f, b'A', &a);
    }
    let half = 0.15f32; // rotation of 0.3 rad about x
    for k in 0..5u64 {
        for id in [3u16, 4] {
            let mut d = id.to_le_bytes().to_vec();
            d.extend_from_slice(&(2_000_000 + 10_000 * k).to_le_bytes());
            for q in [half.cos(), half.sin(), 0.0, 0.0] {
                d.extend_from_slice(&q.to_le_bytes());
            }
            for r in [0.5f32, -0.25, k as f32] {
                d.extend_from_slice(&r.to_le_bytes());
            }
            d.extend_from_slice(&(-(k as i16) - i16::from(id == 4) * 100).to_le_bytes());
            ulog_msg(&mut f, b'D', &d);
        }
    }
    f
}

#[test]
fn ulog_nested_fields_arrays_instances_and_euler() {
    let log = read_ulog(&sample_ulog(), &|_| true).unwrap();
    assert_eq!(log.format, Format::Ulog);
    assert_eq!(log.start_time(), 1.0);
    let t0 = log.topic("vehicle_attitude").unwrap();
    let t1 = log.topic("vehicle_attitude@1").unwrap();
    assert_eq!((t0.count, t1.count), (5, 5));
    let (times, rate_z, _) = log.series("vehicle_attitude.rate.z").unwrap();
    assert_eq!(times, &[2.0, 2.01, 2.02, 2.03, 2.04]);
    assert_eq!(rate_z, &[0.0, 1.0, 2.0, 3.0, 4.0]);
    let (_, k1, _) = log.series("vehicle_attitude@1.k").unwrap();
    assert_eq!(k1, &[-100.0, -101.0, -102.0, -103.0, -104.0]);
    let (_, roll, unit) = log.series("vehicle_attitude.roll").unwrap();
    assert_eq!(unit, "rad");
    assert!(roll.iter().all(|r| (r - 0.3).abs() < 1e-6), "{roll:?}");
    assert!(log.series("vehicle_attitude._padding0[0]").is_none());
    assert_eq!(log.stats.undecodable, 0);
    assert_eq!(log.stats.skipped_bytes, 0);
}

#[test]
fn ulog_cut_mid_message_keeps_the_complete_ones() {
    let f = sample_ulog();
    let log = read_ulog(&f[..f.len() - 10], &|_| true).unwrap();
    assert!(log.stats.truncated);
    assert_eq!(log.topic("vehicle_attitude@1").unwrap().count, 4);
    assert_eq!(log.topic("vehicle_attitude").unwrap().count, 5);
}

#[test]
fn ulog_without_magic_is_a_typed_error() {
    let mut f = sample_ulog();
    f[0] = b'X';
    assert!(matches!(
        read_ulog(&f, &|_| true),
        Err(mavid::data::DataError::BadHeader { .. })
    ));
}

fn fmt_msg(ty: u8, len: u8, name: &str, format: &str, labels: &str) -> Vec<u8> {
    let mut m = vec![0xA3, 0x95, 0x80, ty, len];
    let mut pad = |s: &str, n: usize| {
        let mut b = s.as_bytes().to_vec();
        b.resize(n, 0);
        m.extend_from_slice(&b);
    };
    pad(name, 4);
    pad(format, 16);
    pad(labels, 64);
    assert_eq!(m.len(), 89);
    m
}

/// ATT (`QccC`: TimeUS, DesRoll, Roll, DesYaw) × 4 with one garbage byte after the second.
fn sample_bin() -> Vec<u8> {
    let mut f = fmt_msg(128, 89, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
    f.extend(fmt_msg(1, 17, "ATT", "QccC", "TimeUS,DesRoll,Roll,DesYaw"));
    for k in 0..4u64 {
        f.extend_from_slice(&[0xA3, 0x95, 1]);
        f.extend_from_slice(&(5_000_000 + 100_000 * k).to_le_bytes());
        f.extend_from_slice(&1000i16.to_le_bytes()); // 10.00°
        f.extend_from_slice(&(-250i16).to_le_bytes()); // -2.50°
        f.extend_from_slice(&35_900u16.to_le_bytes()); // 359.00°
        if k == 1 {
            f.push(0x42);
        }
    }
    f
}

#[test]
fn dataflash_scaling_units_times_and_skipped_bytes() {
    let log = read_dataflash(&sample_bin(), &|_| true).unwrap();
    let deg = std::f64::consts::PI / 180.0;
    let (t, des, unit) = log.series("ATT.DesRoll").unwrap();
    assert_eq!(t, &[5.0, 5.1, 5.2, 5.3]);
    assert_eq!(unit, "rad");
    assert!(des.iter().all(|v| (v - 10.0 * deg).abs() < 1e-12));
    let (_, roll, _) = log.series("ATT.Roll").unwrap();
    assert!(roll.iter().all(|v| (v + 2.5 * deg).abs() < 1e-12));
    let (_, yaw, _) = log.series("ATT.DesYaw").unwrap();
    assert!(yaw.iter().all(|v| (v - 359.0 * deg).abs() < 1e-9));
    assert_eq!(log.stats.skipped_bytes, 1);
    assert_eq!(log.topic("ATT").unwrap().count, 4);
}

#[test]
fn dataflash_cut_mid_message_is_marked_truncated() {
    let f = sample_bin();
    let log = read_dataflash(&f[..f.len() - 5], &|_| true).unwrap();
    assert!(log.stats.truncated);
    assert_eq!(log.topic("ATT").unwrap().count, 3);
}

#[test]
fn csv_log_with_fixed_sample_time() {
    let csv = b"u,y\n1,2\n3,4\n5,6\n";
    let log = read_bytes(csv, Format::Csv, &|_| true, None, Some(0.5)).unwrap();
    let (t, y, _) = log.series("y").unwrap();
    assert_eq!(t, &[0.0, 0.5, 1.0]);
    assert_eq!(y, &[2.0, 4.0, 6.0]);
    assert!(read_bytes(csv, Format::Csv, &|_| true, None, None).is_err());
}
