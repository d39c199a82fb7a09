//! The whole simulated cell on a virtual clock: the thrown ball, the arm behind its C4G, the
//! gripper, and the ground truth.
//!
//! A caller drives it with times (CLOCK_MONOTONIC nanoseconds, or any virtual clock):
//! - [`Cell::begin_throw`] schedules throw `index` of the scenario for release at a time; between
//!   throws the ball is absent;
//! - [`Cell::advance_to`] steps the physics on the grid `start + k·h` (h the scenario's step,
//!   ≤ 0.5 ms) up to a time: the arm's servos, the fingers, the ball, its contacts with the
//!   gripper and the arm, the judgement of a closure;
//! - every 2 ms the caller takes the C4G's packet ([`Cell::c4g_packet`]) and hands back the
//!   PC's reply ([`Cell::c4g_reply`]): in lockstep straight from the controller's session, in
//!   real time over UDP;
//! - gripper commands come in through [`Cell::command_gripper`];
//! - [`Cell::truth`] is the state at the latest step, with the camera pose from the forward
//!   kinematics of the *actual* joints; events (release, outcome) and the 250 Hz
//!   motion-capture rows are drained from queues.
//!
//! Determinism contract: the same scenario, configuration and sequence of calls (with the same
//! times and bytes) give the same truth bit for bit. Throw i is the scenario's throw i, its ball
//! simulated from its release state at its release time; after a contact it continues from the
//! reflected state.
//!
//! Rules of a throw: the first closure of the fingers while the ball is in play is judged
//! (see [`crate::gripper::judge_closure`]) and decides the outcome; a miss of a throw whose path
//! never enters the reachable workspace is reported as [`ThrowOutcome::OutOfReach`]. A throw
//! with no closure ends as [`ThrowOutcome::NeverClosed`] (or [`ThrowOutcome::KnockedAway`] if
//! it hit the robot, [`ThrowOutcome::OutOfReach`]) when the ball comes to rest, when the
//! scenario's `duration_s` has passed, or when the next throw begins. A caught ball is held,
//! moving with the gripper, until the gripper opens (it then falls) or the next throw begins.

use crate::arm::{ArmConfig, ArmModel};
use crate::ball::{BallState, Phase};
use crate::collision::{Capsule, Contact, arm_capsules, capsule_contact, reflect};
use crate::emulator::{C4gEmulator, EmulatorConfig, ReplyEffect, ReplyError};
use crate::gripper::{BallAtClosure, Gripper, GripperConfig, judge_closure};
use crate::scenario::Scenario;
use crate::simulator::BallSimulator;
use crate::throws::{Throw, ThrowClass, ThrowGenerator};
use crate::trajectory::MOCAP_PERIOD_S;
use crate::truth_log::MocapRow;
use nalgebra::{Isometry3, Vector3};
use shared_types::kinematics::ARM_JOINTS;
use shared_types::messages::{
    BallPhase, CellEvent, CellTruth, GripperAction, MotionClass, ThrowOutcome,
};
use std::collections::VecDeque;
use std::collections::vec_deque::Drain;

mod errors;

pub use errors::{BeginThrowError, C4gPacketError, CellAdvanceError, CellCreateError};

/// Everything of the cell but the scenario.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellConfig {
    /// The arm and its servos.
    pub arm: ArmConfig,
    /// The gripper.
    pub gripper: GripperConfig,
    /// The C4G emulator.
    pub emulator: EmulatorConfig,
    /// Time of the first state (ns).
    pub start_nanos: u64,
}

/// Where the ball of a throw is.
#[derive(Debug, Clone)]
enum Ball {
    /// Not released yet.
    Pending,
    /// Free (flying, on the floor), simulated from its latest release or contact.
    Free(Box<BallSimulator>),
    /// Between the fingers, at this place in the gripper frame.
    Held(Vector3<f64>),
    /// The throw is over.
    Gone,
}

#[derive(Debug, Clone)]
struct ActiveThrow {
    throw: Throw,
    release_nanos: u64,
    ball: Ball,
    state: BallState,
    outcome: Option<ThrowOutcome>,
    knocked: bool,
    was_inside: bool,
    next_mocap: u64,
}

/// Capsules of the robot at one step: the arm's links, the four finger rods, the housing.
type RobotCapsules = [Capsule; ARM_JOINTS + 1 + 4 + 1];
/// Index of the first finger rod in [`RobotCapsules`].
const FIRST_FINGER: usize = ARM_JOINTS + 1;
/// Index of the housing.
const HOUSING: usize = FIRST_FINGER + 4;

/// The simulated cell.
#[derive(Debug, Clone)]
pub struct Cell {
    generator: ThrowGenerator,
    emulator: C4gEmulator,
    gripper: Gripper,
    step_nanos: u64,
    step_s: f64,
    now_nanos: u64,
    step_index: u64,
    active: Option<ActiveThrow>,
    /// A gripper command and its time, applied within the next step.
    gripper_command: Option<(GripperAction, u64)>,
    capsules: RobotCapsules,
    events: VecDeque<CellEvent>,
    mocap: VecDeque<MocapRow>,
    truth: CellTruth,
}

impl Cell {
    /// A cell at `config.start_nanos` with no ball, the arm at its initial joints, the gripper
    /// open and the C4G at the start of its handshake.
    ///
    /// # Errors
    /// See [`CellCreateError`].
    pub fn new(scenario: Scenario, config: CellConfig) -> Result<Self, CellCreateError> {
        let step_nanos = (scenario.step_s * 1e9).round() as u64;
        if step_nanos == 0 {
            return Err(CellCreateError::Step {
                step_s: scenario.step_s,
            });
        }
        let generator = ThrowGenerator::new(scenario)?;
        let arm = ArmModel::new(config.arm)?;
        let emulator = C4gEmulator::new(config.emulator, arm)?;
        let gripper = Gripper::new(config.gripper)?;
        let mut cell = Self {
            generator,
            emulator,
            gripper,
            step_nanos,
            step_s: step_nanos as f64 * 1e-9,
            now_nanos: config.start_nanos,
            step_index: 0,
            active: None,
            gripper_command: None,
            capsules: [Capsule::new(Vector3::zeros(), Vector3::zeros(), 0.0); HOUSING + 1],
            events: VecDeque::new(),
            mocap: VecDeque::new(),
            truth: CellTruth::default(),
        };
        cell.capsules = cell.robot_capsules();
        cell.truth = cell.make_truth();
        Ok(cell)
    }

    /// The scenario.
    #[must_use]
    pub fn scenario(&self) -> &Scenario {
        self.generator.scenario()
    }

    /// Time of the latest step (ns).
    #[must_use]
    pub fn now_nanos(&self) -> u64 {
        self.now_nanos
    }

    /// The physics step (ns).
    #[must_use]
    pub fn step_nanos(&self) -> u64 {
        self.step_nanos
    }

    /// The C4G emulator (its phase, counters, drive-offs, and the arm).
    #[must_use]
    pub fn emulator(&self) -> &C4gEmulator {
        &self.emulator
    }

    /// The C4G emulator, e.g. to restart it after a drive-off or count a foreign packet.
    pub fn emulator_mut(&mut self) -> &mut C4gEmulator {
        &mut self.emulator
    }

    /// The gripper.
    #[must_use]
    pub fn gripper(&self) -> &Gripper {
        &self.gripper
    }

    /// The current throw and its release time, while one is scheduled, in play or held.
    #[must_use]
    pub fn current_throw(&self) -> Option<(&Throw, u64)> {
        self.active
            .as_ref()
            .filter(|a| !matches!(a.ball, Ball::Gone))
            .map(|a| (&a.throw, a.release_nanos))
    }

    /// Ground truth at the latest step.
    #[must_use]
    pub fn truth(&self) -> &CellTruth {
        &self.truth
    }

    /// The events (releases, outcomes) since the last drain, oldest first.
    pub fn drain_events(&mut self) -> Drain<'_, CellEvent> {
        self.events.drain(..)
    }

    /// The 250 Hz motion-capture rows since the last drain, oldest first.
    pub fn drain_mocap(&mut self) -> Drain<'_, MocapRow> {
        self.mocap.drain(..)
    }

    /// Schedules throw `index` of the scenario for release at `release_nanos`; a throw still
    /// going on ends now.
    ///
    /// # Errors
    /// See [`BeginThrowError`].
    pub fn begin_throw(&mut self, index: u64, release_nanos: u64) -> Result<(), BeginThrowError> {
        self.check_release(index, release_nanos)?;
        let throw = self.generator.throw(index)?;
        self.begin_prepared_throw(throw, release_nanos)
    }

    /// As [`Cell::begin_throw`], with a throw already made by a [`ThrowGenerator`] of this
    /// cell's scenario (on another thread, say, so that solving its launch does not hold up a
    /// real-time loop).
    ///
    /// # Errors
    /// [`BeginThrowError::InThePast`].
    pub fn begin_prepared_throw(
        &mut self,
        throw: Throw,
        release_nanos: u64,
    ) -> Result<(), BeginThrowError> {
        self.check_release(throw.index, release_nanos)?;
        self.end_throw();
        self.active = Some(ActiveThrow {
            state: throw.release,
            throw,
            release_nanos,
            ball: Ball::Pending,
            outcome: None,
            knocked: false,
            was_inside: false,
            next_mocap: 0,
        });
        Ok(())
    }

    fn check_release(&self, index: u64, release_nanos: u64) -> Result<(), BeginThrowError> {
        if release_nanos < self.now_nanos {
            return Err(BeginThrowError::InThePast {
                index,
                release_nanos,
                now_nanos: self.now_nanos,
            });
        }
        Ok(())
    }

    /// Commands the gripper at `now_nanos` (the cell first advances to it); the command takes
    /// effect at that time, within the coming step, and of two commands within one step the later
    /// one wins.
    ///
    /// # Errors
    /// As [`Cell::advance_to`].
    pub fn command_gripper(
        &mut self,
        action: GripperAction,
        now_nanos: u64,
    ) -> Result<(), CellAdvanceError> {
        self.advance_to(now_nanos)?;
        // Takes effect at `now_nanos` itself, inside the coming step.
        self.gripper_command = Some((action, now_nanos));
        Ok(())
    }

    /// Advances to the C4G cycle starting at `now_nanos`, closes the last cycle and writes this
    /// cycle's packet into `out` (at least 1200 bytes); returns its length.
    ///
    /// # Errors
    /// See [`C4gPacketError`].
    pub fn c4g_packet(&mut self, now_nanos: u64, out: &mut [u8]) -> Result<usize, C4gPacketError> {
        self.advance_to(now_nanos)?;
        Ok(self.emulator.packet(now_nanos, out)?)
    }

    /// Hands the PC's reply, received at `now_nanos`, to the C4G.
    ///
    /// # Errors
    /// See [`ReplyError`]; the reply is then counted and dropped.
    pub fn c4g_reply(&mut self, bytes: &[u8], now_nanos: u64) -> Result<ReplyEffect, ReplyError> {
        self.emulator.receive(bytes, now_nanos)
    }

    /// Steps the physics up to `now_nanos` (every grid step at or before it).
    ///
    /// # Errors
    /// See [`CellAdvanceError`].
    pub fn advance_to(&mut self, now_nanos: u64) -> Result<(), CellAdvanceError> {
        self.advance_to_with(now_nanos, |_| {})
    }

    /// As [`Cell::advance_to`], calling `on_step` with the truth of every step.
    ///
    /// # Errors
    /// See [`CellAdvanceError`].
    pub fn advance_to_with(
        &mut self,
        now_nanos: u64,
        mut on_step: impl FnMut(&CellTruth),
    ) -> Result<(), CellAdvanceError> {
        if now_nanos < self.now_nanos {
            return Err(CellAdvanceError::Backwards {
                requested_nanos: now_nanos,
                now_nanos: self.now_nanos,
            });
        }
        while now_nanos - self.now_nanos >= self.step_nanos {
            self.step()?;
            on_step(&self.truth);
        }
        Ok(())
    }

    fn step(&mut self) -> Result<(), CellAdvanceError> {
        let next_nanos = self.now_nanos + self.step_nanos;
        self.emulator.arm_mut().advance(self.step_s)?;
        let closed = self.advance_gripper(next_nanos)?;
        let before = self.capsules;
        self.capsules = self.robot_capsules();
        self.now_nanos = next_nanos;
        self.step_index += 1;
        self.step_ball(&before)?;
        if closed {
            self.judge();
        }
        self.finish_step();
        self.truth = self.make_truth();
        Ok(())
    }

    /// Moves the fingers through the coming step, applying a command at its own time; returns
    /// whether they finished closing in the step.
    fn advance_gripper(&mut self, next_nanos: u64) -> Result<bool, CellAdvanceError> {
        let Some((action, at_nanos)) = self.gripper_command.take() else {
            return Ok(self.gripper.advance(self.step_s)?.is_some());
        };
        let before_s = at_nanos.saturating_sub(self.now_nanos) as f64 * 1e-9;
        let mut closed = self.gripper.advance(before_s)?.is_some();
        self.gripper.command(action);
        if action == GripperAction::Open {
            self.drop_held_ball()?;
        }
        let after_s = next_nanos.saturating_sub(at_nanos) as f64 * 1e-9;
        closed |= self.gripper.advance(after_s)?.is_some();
        Ok(closed)
    }

    fn world_from_camera(&self) -> Isometry3<f64> {
        let arm = self.emulator.arm();
        arm.robot().world_from_camera(arm.positions())
    }

    /// Linear and angular velocity of the camera frame, world coordinates.
    fn camera_twist(&self) -> (Vector3<f64>, Vector3<f64>) {
        let arm = self.emulator.arm();
        let twist = arm.robot().camera_jacobian(arm.positions()) * arm.velocities();
        (
            Vector3::new(twist[0], twist[1], twist[2]),
            Vector3::new(twist[3], twist[4], twist[5]),
        )
    }

    /// Velocity of a point rigidly attached to the gripper.
    fn gripper_point_velocity(&self, point_in_world: &Vector3<f64>) -> Vector3<f64> {
        let (linear, angular) = self.camera_twist();
        let camera = self.world_from_camera().translation.vector;
        linear + angular.cross(&(point_in_world - camera))
    }

    fn robot_capsules(&self) -> RobotCapsules {
        let arm = self.emulator.arm();
        let robot = arm.robot();
        let frames = robot.chain_frames(arm.positions());
        let world_from_camera = frames[ARM_JOINTS] * robot.flange_from_camera();
        let links = arm_capsules(&frames, self.scenario().floor_height_m);
        let config = self.gripper.config();
        let fingers = config.finger_capsules(self.gripper.closure());
        let housing = config.housing_capsule(robot.camera.offset_along_approach_m);
        let mut out = [links[0]; HOUSING + 1];
        out[..FIRST_FINGER].copy_from_slice(&links);
        for (slot, finger) in out[FIRST_FINGER..HOUSING].iter_mut().zip(&fingers) {
            *slot = finger.transformed(&world_from_camera);
        }
        out[HOUSING] = housing.transformed(&world_from_camera);
        out
    }

    fn step_ball(&mut self, before: &RobotCapsules) -> Result<(), CellAdvanceError> {
        let now_nanos = self.now_nanos;
        let world_from_camera = self.world_from_camera();
        let Some(active) = self.active.as_mut() else {
            return Ok(());
        };
        if matches!(active.ball, Ball::Pending) && now_nanos >= active.release_nanos {
            let throw = &active.throw;
            let simulator = BallSimulator::new(
                throw.physics,
                throw.release,
                0.0,
                self.generator.scenario().step_s,
            )?;
            active.ball = Ball::Free(Box::new(simulator));
            self.events.push_back(CellEvent {
                stamp_nanos: active.release_nanos,
                throw_index: throw.index,
                outcome: ThrowOutcome::Released as u32,
                throw_class: motion_class(throw.class) as u32,
                ..CellEvent::default()
            });
        }
        let time_s = since_release_s(now_nanos, active.release_nanos);
        match &mut active.ball {
            Ball::Pending | Ball::Gone => return Ok(()),
            Ball::Held(in_gripper) => {
                let position = world_from_camera
                    .transform_point(&(*in_gripper).into())
                    .coords;
                self.move_held_ball(position);
                return Ok(());
            }
            Ball::Free(simulator) => {
                active.state = simulator.advance_to(time_s)?;
            }
        }
        self.resolve_contacts(before, time_s)?;
        let radius = self
            .active
            .as_ref()
            .map_or(0.0, |a| a.throw.physics.radius_m);
        let volume = self.gripper.config().capture_volume(radius);
        let inverse = world_from_camera.inverse();
        if let Some(active) = self.active.as_mut() {
            let in_gripper = inverse.transform_point(&active.state.position_in_world.into());
            active.was_inside |= volume.contains(&in_gripper.coords);
        }
        Ok(())
    }

    /// A held ball is where its place on the gripper is, with that place's velocity.
    fn move_held_ball(&mut self, position_in_world: Vector3<f64>) {
        let velocity = self.gripper_point_velocity(&position_in_world);
        if let Some(active) = self.active.as_mut() {
            active.state.position_in_world = position_in_world;
            active.state.velocity_in_world = velocity;
            active.state.spin_in_world = Vector3::zeros();
        }
    }

    /// Finds the deepest contact of the free ball with the palm, the fingers, the housing or the
    /// arm, reflects the ball and restarts its simulation from there.
    fn resolve_contacts(
        &mut self,
        before: &RobotCapsules,
        time_s: f64,
    ) -> Result<(), CellAdvanceError> {
        let Some(active) = self.active.as_ref() else {
            return Ok(());
        };
        if active.state.phase == Phase::Resting {
            return Ok(());
        }
        let physics = active.throw.physics;
        let p = active.state.position_in_world;
        let r = physics.radius_m;
        let config = *self.gripper.config();
        let mut best: Option<(f64, Contact, f64, bool)> = None;
        let mut consider = |contact: Contact, restitution: f64, knocks: bool| {
            let depth = (contact.resolved_centre - p).norm();
            if best.is_none_or(|(d, ..)| depth > d) {
                best = Some((depth, contact, restitution, knocks));
            }
        };
        // Fingers close around a ball whose centre lies between them: whether they hold it is
        // the judgement's business, not a contact that throws the ball out.
        let in_gripper = self
            .world_from_camera()
            .inverse_transform_point(&p.into())
            .coords;
        let between_fingers = config.between_fingers(&in_gripper);
        for (k, (now, then)) in self.capsules.iter().zip(before).enumerate() {
            if between_fingers && (FIRST_FINGER..HOUSING).contains(&k) {
                continue;
            }
            if let Some(contact) = capsule_contact(&p, r, now, then, self.step_s) {
                consider(contact, config.body_restitution, true);
            }
        }
        if let Some(contact) = self.palm_contact(&p, r) {
            consider(contact, config.palm_restitution, false);
        }
        let Some((_, contact, restitution, knocks)) = best else {
            return Ok(());
        };
        let velocity = reflect(&active.state.velocity_in_world, &contact, restitution);
        let mut centre = contact.resolved_centre;
        let contact_height = physics.contact_height_m();
        let on_floor = active.state.phase != Phase::Flying;
        let state = if on_floor && velocity.z <= physics.contact.landing_speed_m_s {
            BallState::on_floor(
                &physics,
                centre.x,
                centre.y,
                velocity,
                active.state.spin_in_world,
            )
        } else {
            centre.z = centre.z.max(contact_height);
            BallState::flying(centre, velocity, active.state.spin_in_world)
        };
        let step_s = self.generator.scenario().step_s;
        let simulator = BallSimulator::new(physics, state, time_s, step_s)?;
        if let Some(active) = self.active.as_mut() {
            active.state = *simulator.state();
            active.ball = Ball::Free(Box::new(simulator));
            active.knocked |= knocks;
        }
        Ok(())
    }

    /// The padded palm: a face at `z = palm_offset_m` of the gripper frame, facing +z.
    fn palm_contact(&self, p: &Vector3<f64>, r: f64) -> Option<Contact> {
        let config = self.gripper.config();
        let world_from_camera = self.world_from_camera();
        let in_gripper = world_from_camera
            .inverse_transform_point(&(*p).into())
            .coords;
        let (half_x, half_y) = config.palm_half_extent();
        let height = in_gripper.z - config.palm_offset_m;
        let over_face = in_gripper.x.abs() <= half_x && in_gripper.y.abs() <= half_y;
        if !(over_face && height < r && height > -r) {
            return None;
        }
        let normal = world_from_camera.rotation * Vector3::z();
        let resolved = world_from_camera
            .transform_point(
                &Vector3::new(in_gripper.x, in_gripper.y, config.palm_offset_m + r).into(),
            )
            .coords;
        Some(Contact {
            normal,
            resolved_centre: resolved,
            surface_velocity: self.gripper_point_velocity(p),
        })
    }

    /// Judges the closure that just finished, if a ball is in play and no outcome is decided.
    fn judge(&mut self) {
        let world_from_camera = self.world_from_camera();
        let Some(active) = self.active.as_ref() else {
            return;
        };
        if active.outcome.is_some() || !matches!(active.ball, Ball::Free(_)) {
            return;
        }
        let p = active.state.position_in_world;
        let relative = active.state.velocity_in_world - self.gripper_point_velocity(&p);
        let ball = BallAtClosure {
            ball_in_gripper: world_from_camera.inverse_transform_point(&p.into()).coords,
            relative_velocity_in_gripper: world_from_camera.inverse_transform_vector(&relative),
            was_inside_before: active.was_inside,
            knocked: active.knocked,
        };
        let judgement = judge_closure(self.gripper.config(), active.throw.physics.radius_m, &ball);
        let caught = judgement.outcome == ThrowOutcome::Caught;
        let outcome = if caught || active.throw.passes_through_workspace() {
            judgement.outcome
        } else {
            ThrowOutcome::OutOfReach
        };
        let event = CellEvent {
            stamp_nanos: self.now_nanos,
            throw_index: active.throw.index,
            ball_in_gripper_m: judgement.ball_from_grasp_centre.into(),
            relative_speed_mps: judgement.relative_speed_mps,
            outcome: outcome as u32,
            throw_class: motion_class(active.throw.class) as u32,
        };
        self.events.push_back(event);
        if let Some(active) = self.active.as_mut() {
            active.outcome = Some(outcome);
            if caught {
                active.ball = Ball::Held(ball.ball_in_gripper);
            }
        }
    }

    /// Ends a throw whose ball rests or whose time is up; records the motion-capture row.
    fn finish_step(&mut self) {
        let now_nanos = self.now_nanos;
        let duration_s = self.generator.scenario().duration_s;
        let Some(active) = self.active.as_mut() else {
            return;
        };
        if matches!(active.ball, Ball::Pending | Ball::Gone) {
            return;
        }
        let time_s = since_release_s(now_nanos, active.release_nanos);
        if time_s >= active.next_mocap as f64 * MOCAP_PERIOD_S {
            self.mocap.push_back(MocapRow {
                throw_index: active.throw.index,
                time_s,
                phase: ball_phase(&active.ball, &active.state),
                position_in_world_m: active.state.position_in_world,
                velocity_in_world_mps: active.state.velocity_in_world,
                spin_in_world_radps: active.state.spin_in_world,
            });
            active.next_mocap = (time_s / MOCAP_PERIOD_S).floor() as u64 + 1;
        }
        let resting = matches!(active.ball, Ball::Free(_)) && active.state.phase == Phase::Resting;
        let held = matches!(active.ball, Ball::Held(_));
        if (resting || time_s >= duration_s) && !held {
            self.end_throw();
        }
    }

    /// Ends the current throw: an undecided one gets its outcome, the ball leaves the scene.
    fn end_throw(&mut self) {
        let now_nanos = self.now_nanos;
        let Some(active) = self.active.as_mut() else {
            return;
        };
        if matches!(active.ball, Ball::Gone) {
            return;
        }
        let released = !matches!(active.ball, Ball::Pending);
        if active.outcome.is_none() && released {
            let outcome = if !active.throw.passes_through_workspace() {
                ThrowOutcome::OutOfReach
            } else if active.knocked {
                ThrowOutcome::KnockedAway
            } else {
                ThrowOutcome::NeverClosed
            };
            active.outcome = Some(outcome);
            self.events.push_back(CellEvent {
                stamp_nanos: now_nanos,
                throw_index: active.throw.index,
                outcome: outcome as u32,
                throw_class: motion_class(active.throw.class) as u32,
                ..CellEvent::default()
            });
        }
        active.ball = Ball::Gone;
    }

    /// A held ball falls from the opening fingers with the gripper's velocity there.
    fn drop_held_ball(&mut self) -> Result<(), CellAdvanceError> {
        let Some(active) = self.active.as_ref() else {
            return Ok(());
        };
        if !matches!(active.ball, Ball::Held(_)) {
            return Ok(());
        }
        let physics = active.throw.physics;
        let mut state = active.state;
        state.phase = Phase::Flying;
        state.position_in_world.z = state.position_in_world.z.max(physics.contact_height_m());
        let time_s = since_release_s(self.now_nanos, active.release_nanos);
        let simulator =
            BallSimulator::new(physics, state, time_s, self.generator.scenario().step_s)?;
        if let Some(active) = self.active.as_mut() {
            active.ball = Ball::Free(Box::new(simulator));
        }
        Ok(())
    }

    fn make_truth(&self) -> CellTruth {
        let arm = self.emulator.arm();
        let world_from_camera = self.world_from_camera();
        let rotation = world_from_camera.rotation.coords;
        let mut truth = CellTruth {
            step: self.step_index,
            stamp_nanos: self.now_nanos,
            joint_positions: (*arm.positions()).into(),
            joint_velocities: (*arm.velocities()).into(),
            camera_position_in_world_m: world_from_camera.translation.vector.into(),
            world_from_camera_rotation_xyzw: [rotation.x, rotation.y, rotation.z, rotation.w],
            gripper_closure: self.gripper.closure(),
            sensor_noise_sd_dn: self.scenario().camera.noise_sd_dn,
            illumination: 1.0,
            ball_phase: BallPhase::Absent as u32,
            ..CellTruth::default()
        };
        if let Some(active) = &self.active {
            truth.throw_index = active.throw.index;
            truth.release_nanos = active.release_nanos;
            truth.illumination = active.throw.illumination;
            truth.shadow_depth = active.throw.shadow_depth;
            let phase = ball_phase(&active.ball, &active.state);
            truth.ball_phase = phase as u32;
            if phase != BallPhase::Absent {
                truth.ball_position_in_world_m = active.state.position_in_world.into();
                truth.ball_velocity_in_world_mps = active.state.velocity_in_world.into();
                truth.ball_spin_in_world_radps = active.state.spin_in_world.into();
                truth.ball_radius_m = active.throw.physics.radius_m;
            }
        }
        truth
    }
}

fn since_release_s(now_nanos: u64, release_nanos: u64) -> f64 {
    now_nanos.saturating_sub(release_nanos) as f64 * 1e-9
}

fn ball_phase(ball: &Ball, state: &BallState) -> BallPhase {
    match ball {
        Ball::Pending | Ball::Gone => BallPhase::Absent,
        Ball::Held(_) => BallPhase::Held,
        Ball::Free(_) => match state.phase {
            Phase::Flying => BallPhase::Flying,
            Phase::Sliding => BallPhase::Sliding,
            Phase::Rolling => BallPhase::Rolling,
            Phase::Resting => BallPhase::Resting,
        },
    }
}

fn motion_class(class: ThrowClass) -> MotionClass {
    match class {
        ThrowClass::Flying => MotionClass::Flying,
        ThrowClass::Bouncing => MotionClass::Bouncing,
        ThrowClass::Rolling => MotionClass::Rolling,
    }
}
