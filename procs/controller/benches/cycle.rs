//! One control cycle: `Controller::step` while tracking a throw, with the same estimate as the
//! cycle before (the common case) and with a new one (replanning and restarting the ball
//! prediction from t₀).

use controller::{Controller, ControllerConfig, MeasuredJoints, Phase};
use criterion::{Criterion, criterion_group, criterion_main};
use shared_types::camera::CameraIntrinsics;
use shared_types::kinematics::{JointVector, SmartSixOnTrack};
use shared_types::messages::{BallEstimate, Circle, Detection, ESTIMATE_HAS_CATCH_POINT};
use std::hint::black_box;

const CYCLE_NANOS: u64 = 2_000_000;

fn detection(sequence: u64, now: u64) -> Detection {
    let mut circles = [Circle::default(); 4];
    circles[0] = Circle {
        centre_x_px: 240.0,
        centre_y_px: 170.0,
        radius_px: 12.0,
        affinity: 1.0,
    };
    Detection {
        frame_sequence: sequence,
        exposure_start_nanos: now,
        exposure_end_nanos: now,
        circles,
        circle_count: 1,
        ..Detection::default()
    }
}

fn estimate(sequence: u64, t0: u64) -> BallEstimate {
    BallEstimate {
        sequence,
        t0_nanos: t0,
        p0_in_world_m: [6.5, 0.3, 1.6],
        v0_in_world_mps: [-6.3, 0.25, 3.6],
        catch_point_in_world_m: [1.52, 0.5, 1.25],
        catch_time_nanos: t0 + 850_000_000,
        ball_velocity_at_catch_mps: [-5.6, 0.2, -4.4],
        motion_class: 1,
        flags: ESTIMATE_HAS_CATCH_POINT,
        ..BallEstimate::default()
    }
}

/// A controller 0.34 s into a throw, tracking its first estimate.
fn tracking() -> (Controller, MeasuredJoints, u64) {
    let robot = SmartSixOnTrack::default();
    let mut sut = Controller::new(
        ControllerConfig::default(),
        robot,
        CameraIntrinsics::default(),
    )
    .unwrap();
    let measured = MeasuredJoints {
        positions: JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]),
        velocities: JointVector::zeros(),
    };
    let t0 = 1_000_000_000;
    let mut now = t0;
    for k in 0..170 {
        let estimate = (k >= 160).then(|| estimate(0, t0));
        sut.step(now, &measured, estimate.as_ref(), Some(&detection(k, now)));
        now += CYCLE_NANOS;
    }
    assert_eq!(
        sut.phase(),
        Phase::Tracking,
        "the set-up reaches the tracking phase"
    );
    (sut, measured, now)
}

fn bench_cycle(c: &mut Criterion) {
    let (template, measured, start) = tracking();
    let fixed_estimate = estimate(0, 1_000_000_000);
    c.bench_function("cycle/tracking_same_estimate", |b| {
        let mut sut = template.clone();
        let now = start;
        let mut sequence = 1_000_000;
        b.iter(|| {
            // A new detection every cycle, the clock held still so that no timeout ends the
            // tracking phase however many iterations criterion runs.
            sequence += 1;
            let detection = detection(sequence, now);
            black_box(sut.step(now, &measured, Some(&fixed_estimate), Some(&detection)))
        });
        assert_eq!(sut.phase(), Phase::Tracking, "measured a tracking cycle");
    });
    c.bench_function("cycle/tracking_new_estimate_replans", |b| {
        let mut sut = template.clone();
        let now = start + CYCLE_NANOS;
        let mut sequence = 1;
        let detection = detection(1_000_000, now);
        b.iter(|| {
            // A new estimate every cycle, the controller's clock held still so the throw never
            // ends: the worst case of replanning and restarting the prediction from t₀.
            sequence += 1;
            let new_estimate = estimate(sequence, 1_000_000_000);
            black_box(sut.step(now, &measured, Some(&new_estimate), Some(&detection)))
        });
        assert_eq!(sut.phase(), Phase::Tracking, "measured a tracking cycle");
    });
}

criterion_group!(benches, bench_cycle);
criterion_main!(benches);
