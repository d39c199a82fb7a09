//! One catch point selection (V-E): the predicted path sampled every 10 ms through the arm's
//! workspace, CLIK warm-started along it, the quality index and the time scaling. The first
//! selection of a throw starts CLIK from the ready pose; the ones after it, on every estimate,
//! from the arm's joints on its way, near the previous catch.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use estimator::select::{CameraMotion, CatchSelector, SelectionConfig};
use nalgebra::{Point3, Vector3};
use shared_types::flight::BallState;
use shared_types::kinematics::{JointVector, SmartSixOnTrack};

fn select(c: &mut Criterion) {
    let robot = SmartSixOnTrack::default();
    let model = common::model();
    // A throw from 6.5 m through the front of the workspace at chest height, 0.4 s in.
    let p0 = Point3::new(6.5, -0.05, 1.8);
    let v0 = common::aim(&model, p0, Point3::new(1.3, 0.0, 1.35), 1.0);
    let launch = BallState::launch(p0, v0);
    let ready = JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]);
    let at_rest = JointVector::zeros();
    let camera = CameraMotion {
        position_in_world: Point3::from(robot.world_from_camera(&ready).translation.vector),
        velocity_in_world: Vector3::zeros(),
    };
    let mut sut = CatchSelector::new(robot.clone(), SelectionConfig::default());
    let first = sut
        .select(&model, &launch, 0.4, 2.0, &ready, &at_rest, &camera)
        .expect("a catch point on the bench's throw");
    c.bench_function("select/first_from_the_ready_pose", |b| {
        b.iter(|| black_box(sut.select(&model, &launch, 0.4, 2.0, &ready, &at_rest, &camera)))
    });
    // Half-way there: the joints between the ready pose and the catch's.
    let on_the_way = (ready + first.q) * 0.5;
    let moving = CameraMotion {
        position_in_world: Point3::from(robot.world_from_camera(&on_the_way).translation.vector),
        velocity_in_world: Vector3::zeros(),
    };
    c.bench_function("select/on_the_way", |b| {
        b.iter(|| black_box(sut.select(&model, &launch, 0.6, 2.0, &on_the_way, &at_rest, &moving)))
    });
}

criterion_group!(benches, select);
criterion_main!(benches);
