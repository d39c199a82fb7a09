//! The recording format against values built here: every message type round-trips, a torn last
//! record is detected and cut at any offset, ring mode stays within its size, seeking finds
//! times and throws, and no damaged recording makes the reader panic.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use recorder::format::{SEGMENT_HEADER_BYTES, SegmentHeader, segment_file_name};
use recorder::payload::{decode_frame, decode_message, frame_header_bytes, message_bytes};
use recorder::{OpenError, Recording, ServiceId, Writer, WriterOptions};
use shared_types::bus::Message;
use shared_types::messages::{
    BallEstimate, BallMeasurement, CellEvent, CellTruth, Detection, FrameHeader, GripperCommand,
    Heartbeat, PixelFormat, RobotState, Stage, ThrowOutcome, Trace,
};

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("recorder-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn trace(seed: u64) -> Trace {
    let mut trace = Trace {
        exposure_end_nanos: seed * 11,
        ..Default::default()
    };
    trace.mark_emitted(Stage::Detector, seed * 13);
    trace
}

fn frame(sequence: u64, width: u32, height: u32) -> (FrameHeader, Vec<u8>) {
    let header = FrameHeader {
        sequence,
        exposure_start_nanos: 1_000 + sequence,
        exposure_end_nanos: 2_000 + sequence,
        width,
        height,
        stride_bytes: width + 3,
        pixel_format: PixelFormat::Mono8 as u32,
        trace: trace(sequence),
        ..Default::default()
    };
    let pixels = (0..header.pixel_bytes())
        .map(|i| ((i as u64 * 7 + sequence * 3) % 251) as u8)
        .collect();
    (header, pixels)
}

fn append<T: Message>(writer: &mut Writer, service: ServiceId, stamp: u64, message: &T) {
    writer
        .append(service, stamp, &[message_bytes(message)])
        .unwrap();
}

#[test]
fn every_message_type_and_a_frame_round_trip_with_service_and_stamp() {
    let dir = scratch("round-trip");
    let mut detection = Detection {
        frame_sequence: 3,
        circle_count: 1,
        trace: trace(1),
        ..Default::default()
    };
    detection.circles[0].centre_x_px = 100.25;
    let mut estimate = BallEstimate {
        sequence: 4,
        p0_in_world_m: [6.0, 0.1, 1.5],
        trace: trace(2),
        ..Default::default()
    };
    estimate.p0_v0_covariance[5][4] = 0.5;
    let measurement = BallMeasurement {
        frame_sequence: 12,
        centre_x_px: 250.5,
        radius_px: 11.2,
        trace: trace(3),
        ..Default::default()
    };
    let heartbeat = Heartbeat::named("estimator", 42);
    let state = RobotState {
        cycle: 9,
        joint_positions: [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7],
        trace: trace(4),
        ..Default::default()
    };
    let command = GripperCommand {
        stamp_nanos: 77,
        action: 1,
        trace: trace(5),
        ..Default::default()
    };
    let truth = CellTruth {
        step: 3,
        ball_position_in_world_m: [6.0, 0.1, 1.7],
        illumination: 0.9,
        ..Default::default()
    };
    let event = CellEvent {
        throw_index: 4,
        outcome: ThrowOutcome::Caught as u32,
        relative_speed_mps: 0.25,
        ..Default::default()
    };
    let (frame_header, pixels) = frame(5, 13, 7);

    let mut writer = Writer::create(&dir, WriterOptions::default()).unwrap();
    writer
        .append(
            ServiceId::Frames,
            100,
            &[frame_header_bytes(&frame_header), &pixels],
        )
        .unwrap();
    append(&mut writer, ServiceId::Detections, 101, &detection);
    append(&mut writer, ServiceId::Estimates, 102, &estimate);
    append(&mut writer, ServiceId::Measurements, 103, &measurement);
    append(&mut writer, ServiceId::Heartbeats, 104, &heartbeat);
    append(&mut writer, ServiceId::RobotState, 105, &state);
    append(&mut writer, ServiceId::Gripper, 106, &command);
    append(&mut writer, ServiceId::Truth, 107, &truth);
    append(&mut writer, ServiceId::CellEvents, 108, &event);
    let summary = writer.finish().unwrap();
    assert_eq!(summary.records, 9);

    let sut = Recording::open(&dir).unwrap();
    assert!(sut.tears().is_empty());
    assert_eq!(sut.len(), 9);
    for (index, service) in ServiceId::ALL.into_iter().enumerate() {
        let record = sut.record(index).unwrap();
        assert_eq!(record.service, service);
        assert_eq!(record.stamp_nanos, 100 + index as u64);
    }
    let (header, found_pixels) = decode_frame(sut.record(0).unwrap().payload).unwrap();
    assert_eq!((header, found_pixels), (frame_header, &pixels[..]));
    let payload = |i: usize| sut.record(i).unwrap().payload;
    assert_eq!(decode_message::<Detection>(payload(1)), Ok(detection));
    assert_eq!(decode_message::<BallEstimate>(payload(2)), Ok(estimate));
    assert_eq!(
        decode_message::<BallMeasurement>(payload(3)),
        Ok(measurement)
    );
    assert_eq!(decode_message::<Heartbeat>(payload(4)), Ok(heartbeat));
    assert_eq!(decode_message::<RobotState>(payload(5)), Ok(state));
    assert_eq!(decode_message::<GripperCommand>(payload(6)), Ok(command));
    assert_eq!(decode_message::<CellTruth>(payload(7)), Ok(truth));
    assert_eq!(decode_message::<CellEvent>(payload(8)), Ok(event));
    // A payload of the wrong type is refused by its size, not misread.
    assert!(decode_message::<CellEvent>(payload(1)).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Writes `count` detections (stamps 1000·i, frame_sequence i) and a final frame; returns the
/// segment file and the byte range of the last record in it.
fn recording_ending_in_a_frame(dir: &Path, count: u64) -> (PathBuf, u64, u64) {
    let mut writer = Writer::create(dir, WriterOptions::default()).unwrap();
    for i in 0..count {
        let detection = Detection {
            frame_sequence: i,
            ..Default::default()
        };
        append(&mut writer, ServiceId::Detections, 1000 * i, &detection);
    }
    // 16-byte rows: the payload needs no padding, so every offset cut loses payload bytes.
    let (header, pixels) = frame(count, 13, 4);
    writer
        .append(
            ServiceId::Frames,
            1000 * count,
            &[frame_header_bytes(&header), &pixels],
        )
        .unwrap();
    writer.finish().unwrap();
    let segment = dir.join(segment_file_name(0));
    let end = std::fs::metadata(&segment).unwrap().len();
    // 32-byte record headers; detections and the frame payload padded to 8 bytes.
    let detection_record = 32 + size_of::<Detection>().div_ceil(8) * 8;
    let start = (SEGMENT_HEADER_BYTES + count as usize * detection_record) as u64;
    (segment, start, end)
}

fn check_intact_detections(recording: &Recording, count: u64) {
    assert_eq!(recording.len() as u64, count);
    for i in 0..count as usize {
        let record = recording.record(i).unwrap();
        assert_eq!(record.service, ServiceId::Detections);
        assert_eq!(record.stamp_nanos, 1000 * i as u64);
        let detection: Detection = decode_message(record.payload).unwrap();
        assert_eq!(detection.frame_sequence, i as u64);
    }
}

#[test]
fn a_last_record_cut_at_any_offset_is_reported_with_its_service_and_cut_and_the_rest_is_intact() {
    let dir = scratch("torn");
    let count = 5;
    let (segment, start, end) = recording_ending_in_a_frame(&dir, count);
    let original = std::fs::read(&segment).unwrap();
    for cut_at in start..end {
        // A file that ends inside the record (a copy cut short) …
        std::fs::write(&segment, &original[..cut_at as usize]).unwrap();
        let sut = Recording::open(&dir).unwrap();
        check_intact_detections(&sut, count);
        if cut_at == start {
            assert!(
                sut.tears().is_empty(),
                "a cut at a record boundary is no tear"
            );
        } else {
            assert_eq!(sut.tears().len(), 1, "cut at {cut_at}");
            let tear = &sut.tears()[0];
            assert_eq!(tear.offset, start);
            assert_eq!(tear.bytes_cut, cut_at - start);
            if cut_at >= start + 2 {
                assert_eq!(tear.service, Some(ServiceId::Frames as u16));
                assert!(tear.to_string().contains("frames"), "{tear}");
            }
        }
        // … and a segment sized in advance whose writer was killed: zeros after the cut.
        let mut killed = original[..cut_at as usize].to_vec();
        killed.resize(original.len() + 4096, 0);
        std::fs::write(&segment, &killed).unwrap();
        let (sut, tears) = Recording::repair(&dir).unwrap();
        check_intact_detections(&sut, count);
        assert_eq!(tears.len(), usize::from(cut_at > start), "cut at {cut_at}");
        assert!(sut.tears().is_empty(), "repair removed the tear");
        assert_eq!(std::fs::metadata(&segment).unwrap().len(), start);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_last_segment_created_but_never_begun_is_reported_and_removed_by_repair() {
    let dir = scratch("unbegun");
    let count = 3;
    recording_ending_in_a_frame(&dir, count);
    let unbegun = dir.join(segment_file_name(1));
    std::fs::write(&unbegun, vec![0u8; 8192]).unwrap();
    let sut = Recording::open(&dir).unwrap();
    assert_eq!(sut.len() as u64, count + 1);
    assert_eq!(sut.tears().len(), 1);
    assert_eq!(sut.tears()[0].bytes_cut, 8192);
    let (sut, tears) = Recording::repair(&dir).unwrap();
    assert_eq!((sut.len() as u64, tears.len()), (count + 1, 1));
    assert!(!unbegun.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ring_mode_never_exceeds_its_size_and_keeps_the_newest_records_contiguous() {
    let dir = scratch("ring");
    let options = WriterOptions {
        segment_bytes: 64 << 10,
        ring_bytes: Some(256 << 10),
    };
    let mut writer = Writer::create(&dir, options).unwrap();
    let total = 3000u64;
    for i in 0..total {
        // Records of varying size so segment ends fall anywhere.
        let payload = vec![(i % 251) as u8; 100 + (i as usize * 37) % 900];
        let stamp = i.to_le_bytes();
        writer
            .append(ServiceId::Heartbeats, i, &[&stamp, &payload])
            .unwrap();
        assert!(writer.bytes_on_disk() <= 256 << 10);
        let on_disk: u64 = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().metadata().unwrap().len())
            .sum();
        assert!(on_disk <= 256 << 10, "{on_disk} bytes after record {i}");
    }
    let summary = writer.finish().unwrap();
    assert!(summary.dropped_segments > 0);
    let sut = Recording::open(&dir).unwrap();
    assert!(sut.len() > 100 && (sut.len() as u64) < total);
    let first = total - sut.len() as u64;
    for (position, i) in (first..total).enumerate() {
        let record = sut.record(position).unwrap();
        assert_eq!(record.stamp_nanos, i);
        assert_eq!(record.payload[..8], i.to_le_bytes());
        assert_eq!(record.payload.len(), 8 + 100 + (i as usize * 37) % 900);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_resumed_recording_keeps_the_killed_writers_records_and_continues_after_them() {
    let dir = scratch("resume");
    let options = WriterOptions {
        segment_bytes: 64 << 10,
        ring_bytes: Some(256 << 10),
    };
    let detection = |i: u64| Detection {
        frame_sequence: i,
        ..Default::default()
    };
    // The first writer is dropped without `finish`, as a kill leaves it: its last segment
    // keeps the full size it was made with, zeros after its records.
    let mut writer = Writer::create(&dir, options).unwrap();
    for i in 0..100 {
        append(&mut writer, ServiceId::Detections, 1000 * i, &detection(i));
    }
    drop(writer);
    assert_eq!(
        std::fs::metadata(dir.join(segment_file_name(0)))
            .unwrap()
            .len(),
        64 << 10
    );
    let refused = Writer::create(&dir, options).unwrap_err();
    assert!(
        refused.to_string().contains("already holds a recording"),
        "{refused}"
    );

    let (mut writer, tears) = Writer::resume(&dir, options).unwrap();
    assert!(
        tears.is_empty(),
        "a kill between records tears nothing: {tears:?}"
    );
    let first_segment = std::fs::metadata(dir.join(segment_file_name(0)))
        .unwrap()
        .len();
    assert!(first_segment < 64 << 10, "the unused tail was cut");
    for i in 100..150 {
        append(&mut writer, ServiceId::Detections, 1000 * i, &detection(i));
    }
    writer.finish().unwrap();
    let sut = Recording::open(&dir).unwrap();
    check_intact_detections(&sut, 150);
    // The earlier segment is never written again: the continuation starts one of its own.
    assert!(dir.join(segment_file_name(1)).exists());
    assert_eq!(
        std::fs::metadata(dir.join(segment_file_name(0)))
            .unwrap()
            .len(),
        first_segment
    );

    // The ring counts the earlier segments: resumed and filled, it still stays within its size
    // and keeps the newest records contiguous.
    let (mut writer, _) = Writer::resume(&dir, options).unwrap();
    for i in 150..3000 {
        append(&mut writer, ServiceId::Detections, 1000 * i, &detection(i));
        assert!(writer.bytes_on_disk() <= 256 << 10, "record {i}");
    }
    assert!(writer.finish().unwrap().dropped_segments > 0);
    let sut = Recording::open(&dir).unwrap();
    let first = 3000 - sut.len() as u64;
    for (position, i) in (first..3000).enumerate() {
        let record = sut.record(position).unwrap();
        let found: Detection = decode_message(record.payload).unwrap();
        assert_eq!((record.stamp_nanos, found.frame_sequence), (1000 * i, i));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn resuming_a_directory_without_a_recording_starts_one_and_a_damaged_one_is_refused_by_name() {
    let dir = scratch("resume-new");
    let (mut writer, tears) = Writer::resume(&dir, WriterOptions::default()).unwrap();
    assert!(tears.is_empty());
    append(&mut writer, ServiceId::Detections, 0, &Detection::default());
    writer.finish().unwrap();
    assert_eq!(Recording::open(&dir).unwrap().len(), 1);

    // A segment whose header is not a recording's.
    std::fs::write(dir.join(segment_file_name(1)), vec![0xAB; 4096]).unwrap();
    let refused = Writer::resume(&dir, WriterOptions::default()).unwrap_err();
    let message = refused.to_string();
    assert!(
        message.contains("cannot continue the recording") && message.contains("00000001"),
        "{message}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn seeking_finds_the_first_record_at_a_time_and_each_throw_start() {
    let dir = scratch("seek");
    let mut writer = Writer::create(&dir, WriterOptions::default()).unwrap();
    // Detections with and without a ball; cell events announcing releases and outcomes.
    let balls = [0, 0, 1, 1, 0, 1, 2, 0, 0, 1];
    let mut stamps = Vec::new();
    let mut expected_throws = Vec::new();
    let mut position = 0;
    for (i, circles) in balls.into_iter().enumerate() {
        let stamp = 5_000 + 7_000 * i as u64;
        if i == 1 || i == 8 {
            let event = CellEvent {
                outcome: ThrowOutcome::Released as u32,
                ..Default::default()
            };
            append(&mut writer, ServiceId::CellEvents, stamp - 1, &event);
            stamps.push(stamp - 1);
            expected_throws.push((position, ServiceId::CellEvents));
            position += 1;
        }
        if i == 4 {
            let event = CellEvent {
                outcome: ThrowOutcome::Caught as u32,
                ..Default::default()
            };
            append(&mut writer, ServiceId::CellEvents, stamp - 1, &event);
            stamps.push(stamp - 1);
            position += 1;
        }
        let detection = Detection {
            circle_count: circles,
            ..Default::default()
        };
        append(&mut writer, ServiceId::Detections, stamp, &detection);
        stamps.push(stamp);
        // A ball after frames without one: indices 2, 5 and 9 of `balls`.
        if [2, 5, 9].contains(&i) {
            expected_throws.push((position, ServiceId::Detections));
        }
        position += 1;
    }
    writer.finish().unwrap();
    let sut = Recording::open(&dir).unwrap();
    assert_eq!(sut.len(), stamps.len());
    for t in [0, 4_999, 5_000, 5_001, 25_999, 26_000, 70_000, 1_000_000] {
        let expected = stamps.iter().position(|s| *s >= t).unwrap_or(stamps.len());
        assert_eq!(sut.seek_time(t), expected, "t = {t}");
    }
    let all: Vec<usize> = expected_throws.iter().map(|(p, _)| *p).collect();
    assert_eq!(sut.throw_starts(None), all);
    for service in [ServiceId::CellEvents, ServiceId::Detections] {
        let only: Vec<usize> = expected_throws
            .iter()
            .filter(|(_, s)| *s == service)
            .map(|(p, _)| *p)
            .collect();
        assert_eq!(sut.throw_starts(Some(service)), only);
    }
    assert_eq!(sut.throws(), sut.throw_starts(Some(ServiceId::CellEvents)));
    for position in sut.throw_starts(None) {
        assert!(sut.record(position).unwrap().throw_start);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_newer_version_or_a_corrupted_header_or_an_empty_directory_is_refused_by_name() {
    let dir = scratch("refused");
    let (segment, _, _) = recording_ending_in_a_frame(&dir, 2);
    let original = std::fs::read(&segment).unwrap();

    let mut newer = original.clone();
    newer[..SEGMENT_HEADER_BYTES].copy_from_slice(
        &SegmentHeader {
            version: recorder::FORMAT_VERSION + 1,
            number: 0,
            started_nanos: 0,
        }
        .encode(),
    );
    std::fs::write(&segment, &newer).unwrap();
    let error = Recording::open(&dir).unwrap_err();
    assert!(error.to_string().contains("newer"), "{error}");

    let mut corrupted = original.clone();
    corrupted[20] ^= 0x10;
    std::fs::write(&segment, &corrupted).unwrap();
    let error = Recording::open(&dir).unwrap_err();
    assert!(
        error.to_string().contains("corrupted segment header"),
        "{error}"
    );

    std::fs::write(&segment, [b'x'; 100]).unwrap();
    let error = Recording::open(&dir).unwrap_err();
    assert!(
        error.to_string().contains("not a monocatch recording"),
        "{error}"
    );

    std::fs::remove_file(&segment).unwrap();
    assert!(matches!(Recording::open(&dir), Err(OpenError::Empty(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_payload_damaged_mid_recording_is_reported_when_read_and_its_neighbours_still_read() {
    let dir = scratch("damaged");
    let (segment, start, _) = recording_ending_in_a_frame(&dir, 4);
    let mut bytes = std::fs::read(&segment).unwrap();
    // Inside the payload of record 1 (second detection).
    let detection_record = (start as usize - SEGMENT_HEADER_BYTES) / 4;
    bytes[SEGMENT_HEADER_BYTES + detection_record + 40] ^= 0x01;
    std::fs::write(&segment, &bytes).unwrap();
    let sut = Recording::open(&dir).unwrap();
    assert_eq!(sut.len(), 5);
    assert!(sut.record(0).is_ok());
    let error = sut.record(1).unwrap_err();
    assert!(error.to_string().contains("corrupted"), "{error}");
    assert!(sut.record(2).is_ok() && sut.record(4).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Random truncations and bit flips: opening and reading every record never panics, and a
    /// truncation alone keeps every record that ends before it.
    #[test]
    fn no_truncation_or_bit_flip_makes_the_reader_panic(
        sizes in proptest::collection::vec(0usize..300, 1..12),
        cut_fraction in 0.0f64..1.0,
        flips in proptest::collection::vec((0.0f64..1.0, 0u8..8), 0..4),
        case in 0u64..u64::MAX,
    ) {
        let dir = scratch(&format!("fuzz-{case}"));
        let mut writer = Writer::create(&dir, WriterOptions::default()).unwrap();
        let mut ends = Vec::new();
        let mut end = SEGMENT_HEADER_BYTES;
        for (i, size) in sizes.iter().enumerate() {
            let payload = vec![i as u8 ^ 0x5a; *size];
            writer.append(ServiceId::ALL[i % 9], i as u64, &[&payload]).unwrap();
            end += 32 + size.div_ceil(8) * 8;
            ends.push(end);
        }
        writer.finish().unwrap();
        let segment = dir.join(segment_file_name(0));
        let mut bytes = std::fs::read(&segment).unwrap();
        let cut = (cut_fraction * bytes.len() as f64) as usize;
        bytes.truncate(cut);
        for (at, bit) in &flips {
            if !bytes.is_empty() {
                let at = ((*at * bytes.len() as f64) as usize).min(bytes.len() - 1);
                bytes[at] ^= 1 << bit;
            }
        }
        std::fs::write(&segment, &bytes).unwrap();
        if let Ok(recording) = Recording::open(&dir) {
            for i in 0..recording.len() + 1 {
                let _ = recording.record(i);
            }
            let _ = recording.seek_time(3);
            let _ = recording.throw_starts(None);
            if flips.is_empty() {
                let kept = ends.iter().filter(|e| **e <= cut).count();
                prop_assert_eq!(recording.len(), kept);
                for (i, size) in sizes.iter().enumerate().take(kept) {
                    let record = recording.record(i).unwrap();
                    prop_assert_eq!(record.payload, &vec![i as u8 ^ 0x5a; *size][..]);
                }
            }
        } else {
            prop_assert!(!flips.is_empty() || cut < SEGMENT_HEADER_BYTES);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
