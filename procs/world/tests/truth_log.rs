//! The 250 Hz truth log: the exact header, a bit-exact round trip, and a torn last line.

use nalgebra::Vector3;
use shared_types::messages::BallPhase;
use world::truth_log::{
    HEADER, MocapRow, TruthLogReadError, read_truth_log, write_header, write_row,
};

fn rows() -> Vec<MocapRow> {
    (0..50)
        .map(|k| {
            let t = k as f64 * 0.004;
            MocapRow {
                throw_index: 3,
                time_s: t,
                phase: if k < 30 {
                    BallPhase::Flying
                } else {
                    BallPhase::Rolling
                },
                // Values with long expansions, so a lossy format would show.
                position_in_world_m: Vector3::new(6.0 - 5.9 * t, (0.1 * t).sin(), 1.0 / 3.0 + t),
                velocity_in_world_mps: Vector3::new(-5.9, 0.1 * (0.1 * t).cos(), -9.81 * t),
                spin_in_world_radps: Vector3::new(1e-300, -15.000000000000002, f64::MIN_POSITIVE),
            }
        })
        .collect()
}

fn written(rows: &[MocapRow]) -> Vec<u8> {
    let mut out = Vec::new();
    write_header(&mut out).unwrap();
    for row in rows {
        write_row(&mut out, row).unwrap();
    }
    out
}

#[test]
fn the_header_is_exactly_the_documented_columns() {
    let text = String::from_utf8(written(&[])).unwrap();
    assert_eq!(
        text,
        "throw_index,time_s,phase,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps\n"
    );
    assert_eq!(text.trim_end(), HEADER);
}

#[test]
fn rows_round_trip_bit_for_bit() {
    let original = rows();
    let sut = read_truth_log(written(&original).as_slice()).unwrap();
    assert_eq!(sut.torn_last_line, None);
    assert_eq!(sut.rows.len(), original.len());
    for (a, b) in sut.rows.iter().zip(&original) {
        assert_eq!(a.time_s.to_bits(), b.time_s.to_bits());
        for (x, y) in a
            .position_in_world_m
            .iter()
            .chain(a.velocity_in_world_mps.iter())
            .chain(a.spin_in_world_radps.iter())
            .zip(
                b.position_in_world_m
                    .iter()
                    .chain(b.velocity_in_world_mps.iter())
                    .chain(b.spin_in_world_radps.iter()),
            )
        {
            assert_eq!(x.to_bits(), y.to_bits());
        }
        assert_eq!((a.throw_index, a.phase), (b.throw_index, b.phase));
    }
}

#[test]
fn a_log_cut_off_mid_line_keeps_its_complete_rows_and_reports_the_torn_one() {
    let original = rows();
    let mut bytes = written(&original);
    // Cut in the middle of the last row.
    let last_start = bytes[..bytes.len() - 1]
        .iter()
        .rposition(|&b| b == b'\n')
        .unwrap()
        + 1;
    bytes.truncate(last_start + 10);
    let sut = read_truth_log(bytes.as_slice()).unwrap();
    assert_eq!(sut.rows.len(), original.len() - 1);
    let torn = sut.torn_last_line.unwrap();
    // Header is line 1, the 50 rows lines 2–51.
    assert_eq!(torn.line_number, 51);
    assert_eq!(torn.text.len(), 10);
}

#[test]
fn a_wrong_header_or_a_bad_complete_line_is_an_error_naming_it() {
    let error = read_truth_log("time,x\n1,2\n".as_bytes()).unwrap_err();
    assert!(
        matches!(error, TruthLogReadError::WrongHeader { .. }),
        "{error}"
    );
    let mut bytes = written(&rows()[..2]);
    bytes.extend_from_slice(b"3,0.1,9,0,0,0,0,0,0,0,0,0\n");
    let error = read_truth_log(bytes.as_slice()).unwrap_err();
    let TruthLogReadError::BadLine {
        line_number,
        reason,
    } = error
    else {
        panic!("expected a bad line");
    };
    assert_eq!(line_number, 4);
    assert!(reason.contains("ball phase"), "{reason}");
    assert!(matches!(
        read_truth_log(&b""[..]),
        Err(TruthLogReadError::MissingHeader)
    ));
}
