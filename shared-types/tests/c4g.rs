//! The C4G Open packets against byte buffers built by hand from the published layout, round
//! trips over random packets, malformed inputs, and the unit conversions against the formulas of
//! the public drivers.

use proptest::prelude::*;
use shared_types::c4g::{
    AxisFromC4g, AxisMode, AxisToC4g, CellTransmission, CyclicDecodeError, CyclicHeader,
    EncodeError, INIT_PACKET_LEN, InitDecodeError, InitPacket, NOT_OPEN, PacketFromC4g,
    PacketToC4g, SEQUENCE_MAX, SYNC_REPLY_LEN, SoftwareVersion, TransmissionError,
    cyclic_packet_len, reply_sequence,
};
use std::f64::consts::PI;

/// Little-endian writers for the hand-built buffers.
fn put_i32(buf: &mut [u8], at: usize, value: i32) {
    buf[at..at + 4].copy_from_slice(&value.to_le_bytes());
}

fn put_f32(buf: &mut [u8], at: usize, value: f32) {
    buf[at..at + 4].copy_from_slice(&value.to_le_bytes());
}

/// Distinct, exactly representable test values.
fn value(seed: usize) -> f32 {
    seed as f32 * 0.25 - 17.0
}

// ---------------------------------------------------------------------------------------------
// Cyclic packets: byte-exact layout
// ---------------------------------------------------------------------------------------------

/// Header at 0/4/8, then per axis k at 12 + 36·k: mode, then eight f32 at +4 … +32.
fn hand_built_cyclic(modes: &[i32]) -> Vec<u8> {
    let mut buf = vec![0_u8; 12 + 36 * modes.len()];
    put_i32(&mut buf, 0, 4242);
    put_i32(&mut buf, 4, 5);
    put_i32(&mut buf, 8, 0x0302);
    for (k, mode) in modes.iter().enumerate() {
        let base = 12 + 36 * k;
        put_i32(&mut buf, base, *mode);
        for field in 0..8 {
            put_f32(&mut buf, base + 4 + 4 * field, value(100 * k + field));
        }
    }
    buf
}

#[test]
fn packet_from_c4g_reads_every_field_at_its_published_offset() {
    let bytes = hand_built_cyclic(&[4, 501, 0]);
    let sut = PacketFromC4g::decode(&bytes).unwrap();
    assert_eq!(
        sut.header,
        CyclicHeader {
            seq: 4242,
            status: 5,
            functionality: 0x0302
        }
    );
    assert_eq!(sut.open_axes(), 3);
    let modes: Vec<_> = sut.axes().iter().map(|a| a.mode).collect();
    assert_eq!(
        modes,
        [
            AxisMode::AbsolutePosition,
            AxisMode::DrivingOn,
            AxisMode::C4gTrajectory
        ]
    );
    for (k, axis) in sut.axes().iter().enumerate() {
        assert_eq!(axis.target_position_rev, value(100 * k));
        assert_eq!(axis.target_velocity_rev_per_cycle, value(100 * k + 1));
        assert_eq!(axis.actual_position_rev, value(100 * k + 2));
        assert_eq!(axis.actual_velocity_rev_per_cycle, value(100 * k + 3));
        assert_eq!(axis.target_current_a, value(100 * k + 4));
        assert_eq!(
            axis.extra,
            [value(100 * k + 5), value(100 * k + 6), value(100 * k + 7)]
        );
    }
    let mut out = [0_u8; 1500];
    let written = sut.encode_into(&mut out).unwrap();
    assert_eq!(&out[..written], bytes.as_slice());
}

#[test]
fn packet_to_c4g_writes_every_field_at_its_published_offset() {
    let axes: Vec<AxisToC4g> = (0..2)
        .map(|k| AxisToC4g {
            mode: AxisMode::AbsolutePosition,
            target_position_rev: value(100 * k),
            target_velocity_rev_per_cycle: value(100 * k + 1),
            measure: value(100 * k + 2),
            ffw_velocity_rev_per_cycle: value(100 * k + 3),
            ffw_current_a: value(100 * k + 4),
            extra: [value(100 * k + 5), value(100 * k + 6), value(100 * k + 7)],
        })
        .collect();
    let header = CyclicHeader {
        seq: 4242,
        status: 5,
        functionality: 0x0302,
    };
    let sut = PacketToC4g::new(header, &axes).unwrap();
    let mut out = [0_u8; 100];
    assert_eq!(sut.encode_into(&mut out), Ok(84));
    assert_eq!(&out[..84], hand_built_cyclic(&[4, 4]).as_slice());
}

#[test]
fn seven_axes_take_264_bytes_and_a_sync_reply_732() {
    assert_eq!(cyclic_packet_len(7), 264);
    assert_eq!(SYNC_REPLY_LEN, 12 + 20 * 36);
}

#[test]
fn header_status_holds_one_byte_per_arm_arm_one_lowest() {
    let mut sut = CyclicHeader {
        seq: 1,
        status: 5,
        functionality: 0,
    };
    assert_eq!(sut.arm_status(1), Some(5));
    assert_eq!(sut.arm_status(2), Some(0));
    assert_eq!(sut.arm_status(5), None);
    assert!(sut.set_arm_status(2, 1));
    assert_eq!(sut.status, 0x0105);
    assert!(!sut.set_arm_status(0, 1));
}

#[test]
fn reply_sequence_increments_and_wraps_to_one_after_0x7fff() {
    assert_eq!(reply_sequence(10), 11);
    assert_eq!(reply_sequence(0x7FFE), 0x7FFF);
    assert_eq!(reply_sequence(SEQUENCE_MAX), 1);
    assert_eq!(reply_sequence(i32::MAX), 1);
}

#[test]
fn every_mode_code_maps_back_to_its_mode_and_others_are_unknown() {
    let codes = [
        0, 10, 1, 11, 2, 12, 4, 14, 5, 15, 7, 17, 8, 9, 500, 501, 502, 504, 505, 506, 508,
    ];
    for code in codes {
        assert_eq!(AxisMode::from_code(code).map(AxisMode::code), Some(code));
    }
    for code in [-1, 3, 6, 13, 42, 503, 507, 509] {
        assert_eq!(AxisMode::from_code(code), None, "code {code}");
    }
}

// ---------------------------------------------------------------------------------------------
// Cyclic packets: malformed input
// ---------------------------------------------------------------------------------------------

#[test]
fn a_short_or_ragged_or_overlong_packet_is_a_bad_length() {
    for len in [0, 11, 64, 12 + 36 * 21] {
        let err = PacketFromC4g::decode(&vec![0; len]).unwrap_err();
        assert_eq!(err, CyclicDecodeError::BadLength { got: len });
    }
    let message = PacketFromC4g::decode(&[0; 64]).unwrap_err().to_string();
    assert_eq!(
        message,
        "C4G cyclic packet: expected 12 + 36·n bytes with n ≤ 20, got 64"
    );
}

#[test]
fn a_packet_with_another_axis_count_than_announced_is_refused() {
    let bytes = hand_built_cyclic(&[4; 6]);
    let err = PacketFromC4g::decode_expecting(&bytes, 7).unwrap_err();
    assert_eq!(
        err.to_string(),
        "C4G cyclic packet: expected 12 + 36·7 = 264 bytes, got 228"
    );
    assert_eq!(
        PacketToC4g::decode_expecting(&bytes, 21),
        Err(CyclicDecodeError::TooManyAxes { open_axes: 21 })
    );
    assert!(PacketToC4g::decode_expecting(&bytes, 6).is_ok());
}

#[test]
fn an_unknown_mode_names_its_axis() {
    let bytes = hand_built_cyclic(&[4, 4, 42, 4]);
    let err = PacketFromC4g::decode(&bytes).unwrap_err();
    assert_eq!(err, CyclicDecodeError::UnknownMode { axis: 3, mode: 42 });
    assert_eq!(
        err.to_string(),
        "C4G cyclic packet, axis 3: unknown mode 42"
    );
}

#[test]
fn encoding_into_a_short_buffer_fails_and_more_than_twenty_axes_are_refused() {
    let sut = PacketFromC4g::new(CyclicHeader::default(), &[AXIS_FROM; 7]).unwrap();
    assert_eq!(
        sut.encode_into(&mut [0; 263]),
        Err(EncodeError::BufferTooSmall {
            packet: "cyclic packet",
            needed: 264,
            got: 263
        })
    );
    let too_many = PacketFromC4g::new(CyclicHeader::default(), &[AXIS_FROM; 21]);
    assert_eq!(too_many.unwrap_err().got, 21);
}

const AXIS_FROM: AxisFromC4g = AxisFromC4g {
    mode: AxisMode::AbsolutePosition,
    target_position_rev: 1.0,
    target_velocity_rev_per_cycle: 0.0,
    actual_position_rev: 1.0,
    actual_velocity_rev_per_cycle: 0.0,
    target_current_a: 0.5,
    extra: [0.0; 3],
};

// ---------------------------------------------------------------------------------------------
// Cyclic packets: round trips
// ---------------------------------------------------------------------------------------------

fn any_mode() -> impl Strategy<Value = AxisMode> {
    proptest::sample::select(AxisMode::ALL.to_vec())
}

/// Any f32 bit pattern, NaNs included: the wire must carry them unchanged.
fn any_f32() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn any_header() -> impl Strategy<Value = CyclicHeader> {
    (any::<i32>(), any::<i32>(), any::<i32>()).prop_map(|(seq, status, functionality)| {
        CyclicHeader {
            seq,
            status,
            functionality,
        }
    })
}

fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

proptest! {
    #[test]
    fn packet_from_c4g_round_trips_bit_for_bit(
        header in any_header(),
        records in proptest::collection::vec((any_mode(), proptest::array::uniform8(any_f32())), 0..=20),
    ) {
        let axes: Vec<AxisFromC4g> = records
            .iter()
            .map(|(mode, v)| AxisFromC4g {
                mode: *mode,
                target_position_rev: v[0],
                target_velocity_rev_per_cycle: v[1],
                actual_position_rev: v[2],
                actual_velocity_rev_per_cycle: v[3],
                target_current_a: v[4],
                extra: [v[5], v[6], v[7]],
            })
            .collect();
        let sut = PacketFromC4g::new(header, &axes).unwrap();
        let mut buf = [0_u8; 800];
        let len = sut.encode_into(&mut buf).unwrap();
        prop_assert_eq!(len, 12 + 36 * axes.len());
        let decoded = PacketFromC4g::decode_expecting(&buf[..len], axes.len()).unwrap();
        prop_assert_eq!(decoded.header, header);
        for (got, want) in decoded.axes().iter().zip(&axes) {
            prop_assert_eq!(got.mode, want.mode);
            let got_values = [got.target_position_rev, got.target_velocity_rev_per_cycle,
                got.actual_position_rev, got.actual_velocity_rev_per_cycle, got.target_current_a,
                got.extra[0], got.extra[1], got.extra[2]];
            let want_values = [want.target_position_rev, want.target_velocity_rev_per_cycle,
                want.actual_position_rev, want.actual_velocity_rev_per_cycle, want.target_current_a,
                want.extra[0], want.extra[1], want.extra[2]];
            prop_assert_eq!(bits(&got_values), bits(&want_values));
        }
    }

    #[test]
    fn packet_to_c4g_round_trips_bit_for_bit(
        header in any_header(),
        records in proptest::collection::vec((any_mode(), proptest::array::uniform8(any_f32())), 0..=20),
    ) {
        let axes: Vec<AxisToC4g> = records
            .iter()
            .map(|(mode, v)| AxisToC4g {
                mode: *mode,
                target_position_rev: v[0],
                target_velocity_rev_per_cycle: v[1],
                measure: v[2],
                ffw_velocity_rev_per_cycle: v[3],
                ffw_current_a: v[4],
                extra: [v[5], v[6], v[7]],
            })
            .collect();
        let sut = PacketToC4g::new(header, &axes).unwrap();
        let mut buf = [0_u8; 800];
        let len = sut.encode_into(&mut buf).unwrap();
        let decoded = PacketToC4g::decode(&buf[..len]).unwrap();
        prop_assert_eq!(decoded.open_axes(), axes.len());
        let mut again = [0_u8; 800];
        let len_again = decoded.encode_into(&mut again).unwrap();
        prop_assert_eq!(&again[..len_again], &buf[..len]);
        for (got, want) in decoded.axes().iter().zip(&axes) {
            prop_assert_eq!(got.mode, want.mode);
            prop_assert_eq!(got.measure.to_bits(), want.measure.to_bits());
            prop_assert_eq!(got.ffw_current_a.to_bits(), want.ffw_current_a.to_bits());
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Init packet
// ---------------------------------------------------------------------------------------------

/// Builds an init packet by walking the published field order, each field 4 bytes.
struct InitWriter {
    buf: Vec<u8>,
    at: usize,
}

impl InitWriter {
    fn new() -> Self {
        Self {
            buf: vec![0; 1200],
            at: 0,
        }
    }
    fn int(&mut self, v: i32) {
        put_i32(&mut self.buf, self.at, v);
        self.at += 4;
    }
    fn float(&mut self, v: f32) {
        put_f32(&mut self.buf, self.at, v);
        self.at += 4;
    }
}

/// Maps of the cell: arm 1 axes 1–7 at open indices 0–6, the rest not open.
fn cell_map(arm: usize, axis: usize) -> i32 {
    if arm == 0 && axis < 7 {
        axis as i32
    } else {
        0xFF
    }
}

fn hand_built_init() -> Vec<u8> {
    let mut w = InitWriter::new();
    w.int(10); // seq
    w.int(3); // fields per header
    w.int(9); // fields per axis
    w.int(7); // open axes
    for arm in 0..4 {
        for axis in 0..10 {
            w.int(if cell_map(arm, axis) == 0xFF { -1 } else { 4 });
        }
    }
    for k in 0..3 {
        w.int(20 + k);
    }
    for k in 0..9 {
        w.int(30 + k);
    }
    w.int(2); // sample time, ms
    for arm in 0..4 {
        for axis in 0..10 {
            w.int(cell_map(arm, axis));
        }
    }
    let per_arm_floats = |w: &mut InitWriter, table: usize| {
        for arm in 0..4 {
            for axis in 0..10 {
                w.float(value(1000 * table + 10 * arm + axis));
            }
        }
    };
    per_arm_floats(&mut w, 1); // calibration constants
    per_arm_floats(&mut w, 2); // current limits
    w.int(5);
    w.int(21);
    w.int(1234);
    per_arm_floats(&mut w, 3); // kinematic influence
    per_arm_floats(&mut w, 4); // transmission ratios
    per_arm_floats(&mut w, 5); // following-error thresholds
    assert_eq!(w.at, 1200);
    w.buf
}

#[test]
fn init_packet_reads_every_field_in_the_published_order() {
    let bytes = hand_built_init();
    let sut = InitPacket::decode(&bytes).unwrap();
    assert_eq!(sut.seq, 10);
    assert_eq!(sut.open_axes, 7);
    assert_eq!(sut.axis_modes[0][..7], [4; 7]);
    assert_eq!(sut.axis_modes[0][7], -1);
    assert_eq!(sut.axis_modes[3][9], -1);
    assert_eq!(sut.header_field_types, [20, 21, 22]);
    assert_eq!(sut.axis_field_types, [30, 31, 32, 33, 34, 35, 36, 37, 38]);
    assert_eq!(sut.sample_time_ms, 2);
    assert_eq!(sut.open_axis_maps[0][6], 6);
    assert_eq!(sut.open_axis_maps[0][7], 0xFF);
    assert_eq!(
        sut.software_version,
        SoftwareVersion {
            major: 5,
            minor: 21,
            build: 1234
        }
    );
    let tables = [
        sut.calibration_constants_rev,
        sut.current_limits_a,
        sut.kinematic_influence,
        sut.transmission_ratios,
        sut.following_error_thresholds_rev,
    ];
    for (t, table) in tables.iter().enumerate() {
        for (arm, row) in table.iter().enumerate() {
            for (axis, got) in row.iter().enumerate() {
                assert_eq!(*got, value(1000 * (t + 1) + 10 * arm + axis));
            }
        }
    }
    assert_eq!(sut.open_index(1, 7), Some(6));
    assert_eq!(sut.open_index(1, 8), None);
    assert_eq!(sut.open_index(2, 1), None);
    let mut out = [0_u8; INIT_PACKET_LEN];
    assert_eq!(sut.encode_into(&mut out), Ok(1200));
    assert_eq!(out.as_slice(), bytes.as_slice());
}

#[test]
fn malformed_init_packets_say_what_is_wrong() {
    assert_eq!(
        InitPacket::decode(&[0; 1199]).unwrap_err().to_string(),
        "C4G init packet: expected 1200 bytes, got 1199"
    );
    let with = |at: usize, v: i32| {
        let mut bytes = hand_built_init();
        put_i32(&mut bytes, at, v);
        InitPacket::decode(&bytes)
    };
    assert_eq!(with(4, 4), Err(InitDecodeError::FieldsPerHeader { got: 4 }));
    assert_eq!(with(8, 8), Err(InitDecodeError::FieldsPerAxis { got: 8 }));
    assert_eq!(with(12, 21), Err(InitDecodeError::OpenAxes { got: 21 }));
    assert_eq!(with(12, -1), Err(InitDecodeError::OpenAxes { got: -1 }));
    // The maps start after 4 + 40 + 3 + 9 + 1 = 57 fields; arm 1 axis 3 is the third entry.
    let arm1_axis3 = 4 * 57 + 4 * 2;
    assert_eq!(
        with(arm1_axis3, 7),
        Err(InitDecodeError::MapOutOfRange {
            arm: 1,
            axis: 3,
            index: 7,
            open_axes: 7
        })
    );
    let arm2_axis1 = 4 * 57 + 4 * 10;
    let duplicate = with(arm2_axis1, 2).unwrap_err();
    assert_eq!(
        duplicate,
        InitDecodeError::MapDuplicate {
            arm: 2,
            axis: 1,
            index: 2
        }
    );
    assert_eq!(
        duplicate.to_string(),
        "C4G init packet: open index 2 is mapped twice (again by arm 2 axis 1)"
    );
    assert!(matches!(
        InitPacket::empty().encode_into(&mut [0; 1000]),
        Err(EncodeError::BufferTooSmall { needed: 1200, .. })
    ));
}

proptest! {
    #[test]
    fn init_packet_round_trips_bit_for_bit(
        seq in any::<i32>(),
        open_axes in 0..=20_usize,
        ints in proptest::collection::vec(any::<i32>(), 53),
        floats in proptest::collection::vec(any_f32(), 200),
        open_mask in any::<u64>(),
    ) {
        let mut sut = InitPacket::empty();
        sut.seq = seq;
        sut.open_axes = open_axes;
        // A valid map: the first open axes of a random selection of (arm, axis) slots.
        let mut next_index = 0;
        for slot in 0..40 {
            let (arm, axis) = (slot / 10, slot % 10);
            let open = open_mask & (1 << slot) != 0 && next_index < open_axes;
            sut.open_axis_maps[arm][axis] = if open { next_index += 1; next_index as i32 - 1 } else { NOT_OPEN };
        }
        for (k, v) in ints.iter().take(40).enumerate() {
            sut.axis_modes[k / 10][k % 10] = *v;
        }
        sut.header_field_types = [ints[40], ints[41], ints[42]];
        sut.axis_field_types = std::array::from_fn(|k| ints[43 + k]);
        sut.sample_time_ms = ints[52];
        let tables = [
            &mut sut.calibration_constants_rev,
            &mut sut.current_limits_a,
            &mut sut.kinematic_influence,
            &mut sut.transmission_ratios,
            &mut sut.following_error_thresholds_rev,
        ];
        for (t, table) in tables.into_iter().enumerate() {
            for k in 0..40 {
                table[k / 10][k % 10] = floats[40 * t + k];
            }
        }
        let mut bytes = [0_u8; 1200];
        sut.encode_into(&mut bytes).unwrap();
        let decoded = InitPacket::decode(&bytes).unwrap();
        let mut again = [0_u8; 1200];
        decoded.encode_into(&mut again).unwrap();
        prop_assert_eq!(again.as_slice(), bytes.as_slice());
        prop_assert_eq!(decoded.seq, seq);
        prop_assert_eq!(decoded.open_axes, open_axes);
        prop_assert_eq!(decoded.axis_modes, sut.axis_modes);
        prop_assert_eq!(decoded.open_axis_maps, sut.open_axis_maps);
        prop_assert_eq!(
            bits(decoded.following_error_thresholds_rev.as_flattened()),
            bits(sut.following_error_thresholds_rev.as_flattened())
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Unit conversions
// ---------------------------------------------------------------------------------------------

fn cell_transmission() -> CellTransmission {
    CellTransmission {
        transmission_ratio: [147.0, -153.0, 141.0, -81.0, 80.0, -50.0, 3000.0],
        calibration_rev: [12.5, -3.25, 100.0, 7.0, -42.0, 0.5, 250.0],
        k54: 0.0125,
        k64: -0.008,
        k65: 0.0196,
    }
}

/// Joint → motor as the public ROS driver for the C4G writes it, for the arm axes.
fn driver_motor_from_joints(t: &CellTransmission, q: &[f64; 7]) -> [f64; 6] {
    let kr = &t.transmission_ratio;
    let c = &t.calibration_rev;
    let mut m = [0.0; 6];
    for i in 0..4 {
        m[i] = kr[i] * q[i] / (2.0 * PI) + c[i];
    }
    m[4] = kr[4] * (q[4] - t.k54 * q[3]) / (2.0 * PI) + c[4];
    m[5] = kr[5] * (q[5] - t.k65 * q[4] + (t.k65 * t.k54 - t.k64) * q[3]) / (2.0 * PI) + c[5];
    m
}

proptest! {
    #[test]
    fn joint_to_motor_matches_the_public_driver_and_round_trips(
        q in proptest::array::uniform7(-3.0..3.0_f64)
    ) {
        let sut = cell_transmission();
        let m = sut.motor_from_joints(&q);
        let expected = driver_motor_from_joints(&sut, &q);
        for i in 0..6 {
            prop_assert!((m[i] - expected[i]).abs() < 1e-9, "axis {}: {} vs {}", i + 1, m[i], expected[i]);
        }
        prop_assert!((m[6] - (3000.0 * q[6] + 250.0)).abs() < 1e-9);
        let back = sut.joints_from_motor(&m);
        for i in 0..7 {
            prop_assert!((back[i] - q[i]).abs() < 1e-12, "axis {}", i + 1);
        }
    }

    #[test]
    fn motor_rates_are_the_derivative_of_motor_positions(
        q in proptest::array::uniform7(-3.0..3.0_f64),
        q_dot in proptest::array::uniform7(-5.0..5.0_f64),
    ) {
        let sut = cell_transmission();
        let h = 1e-3;
        let plus = sut.motor_from_joints(&std::array::from_fn(|i| q[i] + h * q_dot[i]));
        let minus = sut.motor_from_joints(&std::array::from_fn(|i| q[i] - h * q_dot[i]));
        let rates = sut.motor_rates_from_joint_rates(&q_dot);
        for i in 0..7 {
            prop_assert!((rates[i] - (plus[i] - minus[i]) / (2.0 * h)).abs() < 1e-7);
        }
        let back = sut.joint_rates_from_motor_rates(&rates);
        for i in 0..7 {
            prop_assert!((back[i] - q_dot[i]).abs() < 1e-12);
        }
    }
}

#[test]
fn five_degrees_on_axis_one_is_the_ratio_times_five_over_360_gear_rotations() {
    // The library's mode-4 example program: amplitude in gear rotations = kᵣ · degrees / 360.
    let sut = cell_transmission();
    let mut q = [0.0; 7];
    let zero = sut.motor_from_joints(&q);
    q[0] = 5.0_f64.to_radians();
    let moved = sut.motor_from_joints(&q);
    approx::assert_relative_eq!(moved[0] - zero[0], 147.0 * 5.0 / 360.0, epsilon = 1e-12);
}

#[test]
fn transmission_survives_the_init_packet_and_missing_axes_are_named() {
    let sut = cell_transmission();
    let mut init = InitPacket::empty();
    sut.store_in(&mut init);
    assert_eq!(init.open_axes, 7);
    let mut bytes = [0_u8; 1200];
    init.encode_into(&mut bytes).unwrap();
    let read = CellTransmission::from_init_packet(&InitPacket::decode(&bytes).unwrap()).unwrap();
    for i in 0..7 {
        assert_eq!(
            read.transmission_ratio[i],
            f64::from(sut.transmission_ratio[i] as f32)
        );
        assert_eq!(
            read.calibration_rev[i],
            f64::from(sut.calibration_rev[i] as f32)
        );
    }
    assert_eq!(read.k65, f64::from(sut.k65 as f32));

    let mut no_track = init;
    no_track.open_axis_maps[0][6] = NOT_OPEN;
    assert_eq!(
        CellTransmission::from_init_packet(&no_track),
        Err(TransmissionError::AxisNotOpen { axis: 7 })
    );
    let mut zero_ratio = init;
    zero_ratio.transmission_ratios[0][2] = 0.0;
    assert_eq!(
        CellTransmission::from_init_packet(&zero_ratio),
        Err(TransmissionError::BadRatio {
            axis: 3,
            value: 0.0
        })
    );
    assert!(matches!(
        CellTransmission::from_init_packet(&InitPacket::empty()),
        Err(TransmissionError::AxisNotOpen { axis: 1 })
    ));
}
