//! Carrying a ball state back to `t₀` recovers the launch it was integrated from (eq. 12
//! forwards, with the bounce of eq. 13), before and after a bounce.

use estimator::rewind::{RewindError, rewind};
use nalgebra::{Point3, Vector3};
use shared_types::flight::{BallState, BallisticModel, FlightConfig};

fn model() -> BallisticModel {
    BallisticModel::new(&FlightConfig {
        bounce_offset_mps: [0.03, -0.02, 0.05],
        ..FlightConfig::default()
    })
    .unwrap()
}

#[test]
fn a_state_in_flight_rewinds_to_its_launch() {
    let model = model();
    let (p0, v0) = (Point3::new(6.4, 0.2, 1.7), Vector3::new(-6.1, -0.2, 2.4));
    let later = model.state_at(&BallState::launch(p0, v0), 0.73).unwrap();
    assert_eq!(later.bounces, 0);
    let (p, v) = rewind(&model, &later, 0.0, 0.15).unwrap();
    assert!((p - p0).norm() < 1e-8, "p0 off by {}", (p - p0).norm());
    assert!((v - v0).norm() < 1e-8, "v0 off by {}", (v - v0).norm());
}

#[test]
fn a_state_after_a_bounce_rewinds_through_the_bounce_to_its_launch() {
    let model = model();
    let (p0, v0) = (Point3::new(6.2, -0.3, 1.4), Vector3::new(-7.0, 0.3, -1.0));
    let later = model.state_at(&BallState::launch(p0, v0), 0.9).unwrap();
    assert_eq!(later.bounces, 1, "the throw bounces once before 0.9 s");
    let (p, v) = rewind(&model, &later, 0.0, 0.15).unwrap();
    assert!((p - p0).norm() < 1e-7, "p0 off by {}", (p - p0).norm());
    assert!((v - v0).norm() < 1e-7, "v0 off by {}", (v - v0).norm());
}

#[test]
fn rewinding_forwards_in_time_is_refused() {
    let state = BallState::launch(Point3::new(6.0, 0.0, 1.5), Vector3::new(-6.0, 0.0, 2.0));
    assert!(matches!(
        rewind(&model(), &state, 0.5, 0.15),
        Err(RewindError::BadInterval { .. })
    ));
}
