//! The arm behind the C4G: seven servo-driven axes that follow (position, velocity) targets.
//!
//! Each axis `i` follows its target `(pᵢ*, vᵢ*)` through a second-order servo,
//!
//! `q̈ᵢ = ωᵢ²·(pᵢ* − qᵢ) + 2·ζᵢ·ωᵢ·(vᵢ* − q̇ᵢ)`,
//!
//! with the natural frequency ωᵢ and damping ratio ζᵢ of the joints, or of the much slower track.
//! The target velocity acts as feed-forward, so a ramp is followed without steady lag. A target
//! reaches the servo after a transport delay of a whole number of C4G cycles
//! ([`ArmConfig::delay_cycles`]): what the PC sent in cycle k drives the axes from the boundary of
//! cycle k + d on. The physical limits of the robot model bound the motion: accelerations are
//! clamped to `±q̈_max`, velocities to `±q̇_max`, and an axis that reaches the end of its range
//! stops there. The PC never sets positions: they only ever come out of the servo.
//!
//! Integration is fixed-step RK4 of the (clamped) servo law, each step at most
//! [`MAX_ARM_STEP_S`]. Time is an argument: nothing here reads a clock.

use shared_types::kinematics::{AXES, JointVector, SmartSixOnTrack, TRACK_INDEX};
use thiserror::Error;

/// Largest integration step of the servo model (s).
pub const MAX_ARM_STEP_S: f64 = 0.5e-3;
/// Longest transport delay the model holds, in C4G cycles.
pub const MAX_DELAY_CYCLES: usize = 4;

/// A second-order servo response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoResponse {
    /// Natural frequency ω (rad/s).
    pub natural_frequency_rad_s: f64,
    /// Damping ratio ζ (1 is critical damping).
    pub damping_ratio: f64,
}

/// What a position-and-velocity target asks of every axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTarget {
    /// Target positions (rad, track m).
    pub positions: JointVector,
    /// Target velocities (rad/s, track m/s).
    pub velocities: JointVector,
}

impl JointTarget {
    /// Holding still at `positions`.
    #[must_use]
    pub fn hold(positions: JointVector) -> Self {
        Self {
            positions,
            velocities: JointVector::zeros(),
        }
    }
}

/// The arm's model and servo behaviour.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmConfig {
    /// Kinematics and limits (positions, velocities, accelerations).
    pub robot: SmartSixOnTrack,
    /// Servo of joints 1–6. Default ω = 60 rad/s (≈ 10 Hz), ζ = 0.9: a stiff industrial
    /// position loop that settles a small step in ≈ 0.1 s.
    pub joint_servo: ServoResponse,
    /// Servo of the track (axis 7). Default ω = 12 rad/s, ζ = 1.0: a heavy carriage, five times
    /// slower than the joints, as the paper's track is.
    pub track_servo: ServoResponse,
    /// Transport delay from the PC's reply to the drives, in 2 ms cycles (1 to
    /// [`MAX_DELAY_CYCLES`]); default 2.
    pub delay_cycles: usize,
    /// Joints at start (rad, track m); default `[0, 0.8, −0.5, 0, −0.3, 0, 0]`, the camera
    /// looking towards the thrower (+x).
    pub initial_joints: JointVector,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            robot: SmartSixOnTrack::default(),
            joint_servo: ServoResponse {
                natural_frequency_rad_s: 60.0,
                damping_ratio: 0.9,
            },
            track_servo: ServoResponse {
                natural_frequency_rad_s: 12.0,
                damping_ratio: 1.0,
            },
            delay_cycles: 2,
            initial_joints: JointVector::from([0.0, 0.8, -0.5, 0.0, -0.3, 0.0, 0.0]),
        }
    }
}

/// Why an arm model could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ArmCreateError {
    /// The robot model is unusable.
    #[error("arm: {0}")]
    Model(#[from] shared_types::kinematics::ModelConfigError),
    /// A servo's natural frequency or damping is not positive and finite.
    #[error(
        "arm: {which} servo ω = {natural_frequency_rad_s} rad/s, ζ = {damping_ratio}: both must be positive and finite"
    )]
    Servo {
        /// "joint" or "track".
        which: &'static str,
        /// Natural frequency given (rad/s).
        natural_frequency_rad_s: f64,
        /// Damping ratio given.
        damping_ratio: f64,
    },
    /// The transport delay is outside 1 to [`MAX_DELAY_CYCLES`] cycles.
    #[error("arm: transport delay of {got} cycles, expected 1 to {MAX_DELAY_CYCLES}")]
    Delay {
        /// Cycles given.
        got: usize,
    },
    /// The initial joints lie outside the limits.
    #[error("arm: initial joints: {0}")]
    InitialJoints(shared_types::kinematics::LimitViolation),
}

/// Why the arm could not be advanced.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ArmAdvanceError {
    /// The time step is negative or not finite.
    #[error("arm: cannot advance by {dt_s} s")]
    BadStep {
        /// Step asked for (s).
        dt_s: f64,
    },
}

/// The seven axes with their servos, limits and transport delay.
#[derive(Debug, Clone)]
pub struct ArmModel {
    config: ArmConfig,
    positions: JointVector,
    velocities: JointVector,
    accelerations: JointVector,
    /// Targets on their way to the drives, oldest first; `pending_len` of them are valid.
    pending: [JointTarget; MAX_DELAY_CYCLES],
    pending_len: usize,
    active: JointTarget,
    braking: bool,
}

impl ArmModel {
    /// The arm at rest at its initial joints, holding them.
    ///
    /// # Errors
    /// See [`ArmCreateError`].
    pub fn new(config: ArmConfig) -> Result<Self, ArmCreateError> {
        config.robot.validate()?;
        for (which, servo) in [("joint", config.joint_servo), ("track", config.track_servo)] {
            let ok = |v: f64| v.is_finite() && v > 0.0;
            if !ok(servo.natural_frequency_rad_s) || !ok(servo.damping_ratio) {
                return Err(ArmCreateError::Servo {
                    which,
                    natural_frequency_rad_s: servo.natural_frequency_rad_s,
                    damping_ratio: servo.damping_ratio,
                });
            }
        }
        if !(1..=MAX_DELAY_CYCLES).contains(&config.delay_cycles) {
            return Err(ArmCreateError::Delay {
                got: config.delay_cycles,
            });
        }
        config
            .robot
            .check_positions(&config.initial_joints)
            .map_err(ArmCreateError::InitialJoints)?;
        let hold = JointTarget::hold(config.initial_joints);
        Ok(Self {
            positions: config.initial_joints,
            velocities: JointVector::zeros(),
            accelerations: JointVector::zeros(),
            pending: [hold; MAX_DELAY_CYCLES],
            pending_len: 0,
            active: hold,
            braking: false,
            config,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    /// The robot model.
    #[must_use]
    pub fn robot(&self) -> &SmartSixOnTrack {
        &self.config.robot
    }

    /// Actual joint positions (rad, track m).
    #[must_use]
    pub fn positions(&self) -> &JointVector {
        &self.positions
    }

    /// Actual joint velocities (rad/s, track m/s).
    #[must_use]
    pub fn velocities(&self) -> &JointVector {
        &self.velocities
    }

    /// Joint accelerations of the latest step (rad/s², track m/s²).
    #[must_use]
    pub fn accelerations(&self) -> &JointVector {
        &self.accelerations
    }

    /// The target the drives follow now (after the transport delay).
    #[must_use]
    pub fn active_target(&self) -> &JointTarget {
        &self.active
    }

    /// Whether the drives are braking to rest (after a drive-off).
    #[must_use]
    pub fn is_braking(&self) -> bool {
        self.braking
    }

    /// Whether the arm has settled in its ready pose (`initial_joints`): every axis within
    /// 2·10⁻³ of it and slower than 10⁻² per second, as the controller leaves it when its return
    /// ends. A thrower waits for this (the world process).
    #[must_use]
    pub fn is_settled_in_ready_pose(&self) -> bool {
        (self.positions - self.config.initial_joints).amax() < 2e-3 && self.velocities.amax() < 1e-2
    }

    /// Whether every axis is still.
    #[must_use]
    pub fn is_at_rest(&self) -> bool {
        self.velocities.iter().all(|v| *v == 0.0)
    }

    /// Hands the target of one C4G cycle to the drives, at a cycle boundary: it becomes active
    /// `delay_cycles − 1` boundaries later (at once for a delay of one cycle). Ignored while
    /// braking.
    pub fn command(&mut self, target: JointTarget) {
        if self.braking {
            return;
        }
        let delay = self.config.delay_cycles;
        if delay == 1 {
            self.active = target;
            return;
        }
        self.pending[self.pending_len] = target;
        self.pending_len += 1;
        if self.pending_len == delay {
            self.active = self.pending[0];
            self.pending.copy_within(1..delay, 0);
            self.pending_len -= 1;
        }
    }

    /// Drops every target in transit and holds the current positions from the next step: what
    /// the drives do when a new open session starts.
    pub fn hold_here(&mut self) {
        self.pending_len = 0;
        self.active = JointTarget::hold(self.positions);
        self.braking = false;
    }

    /// Drive-off: every axis decelerates at its largest acceleration to rest and stays there;
    /// targets are ignored from now on until [`ArmModel::hold_here`].
    pub fn brake(&mut self) {
        self.braking = true;
        self.pending_len = 0;
    }

    /// Advances the servos by `dt_s` (in steps of at most [`MAX_ARM_STEP_S`]).
    ///
    /// # Errors
    /// [`ArmAdvanceError::BadStep`] for a negative or non-finite step.
    pub fn advance(&mut self, dt_s: f64) -> Result<(), ArmAdvanceError> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(ArmAdvanceError::BadStep { dt_s });
        }
        if dt_s == 0.0 {
            return Ok(());
        }
        let steps = (dt_s / MAX_ARM_STEP_S).ceil().max(1.0) as usize;
        let h = dt_s / steps as f64;
        for _ in 0..steps {
            if self.braking {
                self.brake_step(h);
            } else {
                self.servo_step(h);
            }
        }
        Ok(())
    }

    /// The clamped servo law: `q̈ = clamp(ω²(p* − q) + 2ζω(v* − q̇), ±q̈_max)`.
    fn servo_acceleration(&self, q: &JointVector, q_dot: &JointVector) -> JointVector {
        let a_max = self.config.robot.acceleration_max();
        let mut out = JointVector::zeros();
        for i in 0..AXES {
            let servo = if i == TRACK_INDEX {
                self.config.track_servo
            } else {
                self.config.joint_servo
            };
            let w = servo.natural_frequency_rad_s;
            let raw = w * w * (self.active.positions[i] - q[i])
                + 2.0 * servo.damping_ratio * w * (self.active.velocities[i] - q_dot[i]);
            out[i] = raw.max(-a_max[i]).min(a_max[i]);
        }
        out
    }

    fn servo_step(&mut self, h: f64) {
        // RK4 on (q, q̇); the clamps make the law piecewise smooth, which RK4 tolerates.
        let (q0, v0) = (self.positions, self.velocities);
        let k1v = self.servo_acceleration(&q0, &v0);
        let k1q = v0;
        let k2v = self.servo_acceleration(&(q0 + k1q * (h / 2.0)), &(v0 + k1v * (h / 2.0)));
        let k2q = v0 + k1v * (h / 2.0);
        let k3v = self.servo_acceleration(&(q0 + k2q * (h / 2.0)), &(v0 + k2v * (h / 2.0)));
        let k3q = v0 + k2v * (h / 2.0);
        let k4v = self.servo_acceleration(&(q0 + k3q * h), &(v0 + k3v * h));
        let k4q = v0 + k3v * h;
        let q1 = q0 + (k1q + 2.0 * k2q + 2.0 * k3q + k4q) * (h / 6.0);
        let v1 = v0 + (k1v + 2.0 * k2v + 2.0 * k3v + k4v) * (h / 6.0);
        self.commit(q1, v1, h);
    }

    fn brake_step(&mut self, h: f64) {
        let a_max = self.config.robot.acceleration_max();
        let mut q1 = self.positions;
        let mut v1 = self.velocities;
        for i in 0..AXES {
            let v = self.velocities[i];
            let dv = a_max[i] * h;
            // Stops within the step when it can: the exact position of a uniform deceleration.
            let v_next = if v.abs() <= dv {
                0.0
            } else {
                v - dv * v.signum()
            };
            q1[i] += 0.5 * (v + v_next) * h;
            v1[i] = v_next;
        }
        self.commit(q1, v1, h);
    }

    /// Applies the velocity and position limits and records the step's acceleration.
    fn commit(&mut self, mut q1: JointVector, mut v1: JointVector, h: f64) {
        let robot = &self.config.robot;
        let (min, max) = (robot.position_min(), robot.position_max());
        let v_max = robot.velocity_max();
        for i in 0..AXES {
            v1[i] = v1[i].max(-v_max[i]).min(v_max[i]);
            if q1[i] <= min[i] {
                q1[i] = min[i];
                v1[i] = v1[i].max(0.0);
            } else if q1[i] >= max[i] {
                q1[i] = max[i];
                v1[i] = v1[i].min(0.0);
            }
        }
        self.accelerations = (v1 - self.velocities) / h;
        self.positions = q1;
        self.velocities = v1;
    }
}
