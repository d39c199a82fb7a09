//! The controller's configuration: one typed struct, unknown keys refused, every default the
//! paper's (section VIII-A) or, where the paper gives none, a documented choice.

use serde::Deserialize;
use shared_types::flight::FlightConfig;

/// Everything the control law needs besides the robot model and the camera.
///
/// An empty TOML text is a valid configuration; a field left out keeps its default.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Control cycle Δt (s): the C4G's 2 ms.
    pub cycle_secs: f64,
    /// `K_p` of eq. 20, its diagonal (1/s). Paper: `500·I₃`.
    pub translation_gain_per_s: [f64; 3],
    /// Bound on the norm of the feedback term `K_p·e_p` of eq. 20 (m/s).
    pub max_position_correction_mps: f64,
    /// Deceleration `a_c` (m/s²) the feedback term of eq. 20 may count on: its norm is also
    /// bounded by `√(2·a_c·‖e_p‖)`, the speed from which the camera can still stop on its path.
    /// Without it the 500/s gain meets the joints' acceleration limits as a bang-bang loop and
    /// overshoots.
    pub max_correction_acceleration_mps2: f64,
    /// `k_o` of eq. 23 (1/s). Paper: 200.
    pub rotation_gain_per_s: f64,
    /// `e_b1` of eq. 22 (px). Paper: 10.
    pub dead_zone_px: f64,
    /// `e_b2` of eq. 23 (px). Paper: 100.
    pub gain_growth_threshold_px: f64,
    /// `β_o` of eq. 23. Not given in the paper; 0.4 (see the `servo` module).
    pub gain_growth_rate: f64,
    /// Cap on `K_so` (1/s): 450, so that `K·Δt < 1` at 2 ms.
    pub max_rotation_gain_per_s: f64,
    /// Angular deceleration `α` (rad/s²) the corrective term of eq. 21 may count on (see
    /// `servo::RotationGains`): a wrist at its acceleration limit then settles on the ball
    /// instead of swinging across it.
    pub max_correction_angular_acceleration_rad_per_s2: f64,
    /// Largest camera angular velocity the servo asks for (rad/s): `k_o = 200/s` would ask for
    /// tens of rad/s on a large image error, which no wrist reaches within a few cycles.
    pub max_angular_velocity_rad_per_s: f64,
    /// Gain turning the optical axis onto the catch direction (V-E) or the horizontal (V-D), 1/s.
    pub alignment_gain_per_s: f64,
    /// `K_r` of eq. 24, applied to the gradient of the joint-limit distance.
    pub null_space_gain: f64,
    /// Damping λ₀ of the pseudo-inverse of eq. 24.
    pub pseudo_inverse_damping: f64,
    /// Extra damping λ_max at a singularity (see the `saturation` module).
    pub singular_damping: f64,
    /// Smallest singular value ε of the task Jacobian below which the extra damping starts.
    pub singular_region: f64,
    /// Weight ρ (m) of the camera's angular velocity against its linear velocity when not all of
    /// the twist is reachable within the joint limits (see the `saturation` module), for a catch
    /// on the ball's first flight and before the first plan. 0.1: flying balls knocked off the
    /// fingers had met a camera 3–4 cm off its path, its translation given up for a rotation the
    /// saturated arm could not give either. Over four series of flying throws in lockstep (30,
    /// 30, 60 and 60 from throws 0, 100, 200 and 400), 0.3 caught 18, 18, 34 and 30, 0.1 caught
    /// 26, 24, 46 and 47; on 60 from throw 200, 0.12 caught 35 and 0.07 25, the rotation then
    /// too weak to keep the ball in view.
    pub rotation_task_weight_m: f64,
    /// ρ for a catch off the floor, rolling (V-D) or after a bounce: 0.3. There the rotation
    /// decides, levelling the camera for a rolling ball and keeping a bouncing one in view as the
    /// camera pitches down to its bounce; at 0.1 the closed-loop tests' rolling catch ended with
    /// the axis 4.7° off level and their bouncing ball left the image for 4 frames.
    pub floor_rotation_task_weight_m: f64,
    /// Weight of track motion in the pseudo-inverse (above 1: the slow track moves less).
    pub track_weight: f64,
    /// Largest acceleration commanded to the track (m/s²), below the robot model's if that is
    /// higher. The heavy carriage's servo (`ω ≈ 12 rad/s`, critically damped) lags an
    /// accelerating target by `a/ω²`, 12.5 mm of its 20 mm following-error window at 1.8 m/s²;
    /// and when the target's acceleration reverses, the servo's own acceleration overshoots the
    /// new one by 13.5% of the change, so a reversal at more than 0.79 of its 2 m/s² saturates
    /// the drive and the lag grows past `a/ω²`. At 1.8 m/s² two flying catches of twelve
    /// (lockstep) drove off at 20.1 mm while braking in the follow-through; at 1.6 none.
    pub max_track_acceleration_mps2: f64,
    /// Share of each arm joint's acceleration limit the controller commands, in (0, 1]. The
    /// C4G's servo has no acceleration feed-forward and its drives saturate at the same limit, so
    /// a target accelerating at the full limit leaves them nothing to catch up with: the lag
    /// grows until the following-error check drives the arm off (seen when braking to rest).
    /// The margin is needed above all when the target's acceleration reverses, as the wrist's
    /// does when the rotation servo swings it limit to limit: the servo's acceleration then
    /// overshoots the new one by 15.5% of the change (`ω = 60 rad/s`, `ζ = 0.9`), and at 0.9 the
    /// drive saturates on each swing, its lag builds up to 50 mrad and axis 4 drives off (three
    /// flying throws of twelve, lockstep). 0.85 measured best: no drive-off and the most
    /// catches (with the track at 1.6 m/s², 0.8: 8 of 12, 0.85: 9; 0.75 at 1.8 m/s²: 6).
    pub joint_acceleration_share: f64,
    /// `a_max` of V-E (m/s²): norm of the camera acceleration the replanner may ask for.
    pub max_cartesian_acceleration_mps2: f64,
    /// `v_max` of V-E (m/s): norm of the camera velocity the replanner may ask for, and so the
    /// reduced catch velocity `v̄×`. 0.5 m/s: with 1.5 m/s the last cubic of a catch near the
    /// edge of the workspace swings out towards the stretched elbow to come back at speed, which
    /// the arm's accelerations cannot follow (a 3 cm miss in the closed loop, 7 mm at 0.5).
    pub max_cartesian_velocity_mps: f64,
    /// Length of the initial baseline (V-A), m. Paper: 0.5; here 0.15. The camera's catch
    /// positions facing the thrower lie in a shell some 30 cm deep in front of the arm, and the
    /// first estimate comes mid-baseline: after 0.5 m the camera is up to 0.8 m from a catch a
    /// third of a second away, beyond what its accelerations reach in time (lockstep, 8 throws
    /// without spin lift: 0 caught at 0.5 m, 4 at 0.15 m; the estimates are as good).
    pub baseline_length_m: f64,
    /// Duration of the initial baseline (V-A), s. Paper: 0.5.
    pub baseline_duration_secs: f64,
    /// Preferred baseline direction (world); made orthogonal to the throw. Default +y, along the
    /// track, across a throw along −x. Its sense is then the side of the first detection's line
    /// of sight: moving away, the camera drew the ball towards the image's edge as it came
    /// closer, and the wrist, near straight in the ready pose, turns the camera about the
    /// vertical only by the base, whose yaw swings the camera further against the baseline.
    /// In lockstep (`monocatch eval --each-class --throws 30`) the ball then stayed in the image
    /// for 10, 90 and 47 more frames (flying, bouncing, rolling), one bouncing throw fewer left
    /// it before a first estimate (6 of 30) and the median final catch point errors fell from
    /// 1.5, 5.6, 1.1 to 1.2, 5.0, 0.8 cm; the catches, 27 / 1 / 28 against 26 / 1 / 27 before,
    /// and 49 / 54 against 50 / 55 over the 60 flying and rolling throws from throw 100, moved
    /// within the campaign's spread.
    pub baseline_preferred_direction: [f64; 3],
    /// Prior `p₀` of the ball at its first detection (m, world), VII-A's "statistical
    /// calibration" before the first estimate: a throw from 6.5 m in front of the robot, 1.6 m up.
    pub prior_ball_position_m: [f64; 3],
    /// Prior `v₀` of the ball at its first detection (m/s, world).
    pub prior_ball_velocity_mps: [f64; 3],
    /// A detection older than this is not used for the image error (s); the prediction is.
    pub detection_fresh_secs: f64,
    /// The ball counts as lost when not detected for this long before the final estimate (s).
    /// 0.15 s, the estimator's own `absence_ms`: a ball 5–7 m away, a few pixels across on the
    /// floor, is missed for up to 0.11 s at a time, and the arm must not give up a throw the
    /// estimator is still tracking. While a catch after a bounce is planned, counted from the
    /// bounce at the earliest.
    pub ball_lost_secs: f64,
    /// When the ball is lost or the estimates stop this close to the planned catch time (s),
    /// the last plan becomes final instead of the arm stopping. 0.3 s: the detector follows
    /// the ball up to 64 px, about 1 m from the camera, which a 6 m/s ball covers in the last
    /// 0.15 s, and the ball may leave the narrow image a little before.
    pub commit_horizon_secs: f64,
    /// Estimates count as stopped when none arrived for this long before the final one (s),
    /// once the first has arrived. While a catch after a bounce is planned, counted from the
    /// bounce at the earliest.
    pub estimate_timeout_secs: f64,
    /// Longest wait for the first estimate after the first detection (s).
    pub first_estimate_timeout_secs: f64,
    /// No replanning closer than this to the catch time (s): the path in use is kept.
    pub min_replan_horizon_secs: f64,
    /// Half the window of time over which the ball's predicted motion is averaged into where the
    /// camera looks while a catch after a bounce is planned (s; see `Controller`'s module docs).
    /// 0.13: over 30 bouncing throws in lockstep (`monocatch eval --class bouncing --throws
    /// 30`), the detections in the frames after the bounce went from 69 (looking at the ball
    /// itself) to 138 at 0.08 and 147 at 0.13, and the median final catch point error from 6.6
    /// to 7.0 and 5.6 cm.
    pub bounce_look_half_window_secs: f64,
    /// How long after a planned bounce the camera's look point takes to go from that window's
    /// mean back to the ball itself (s; `ball::look_after_bounce`). 0.05: over 100 bouncing
    /// throws in lockstep (`monocatch eval --class bouncing --throws 100`) the catches went
    /// from 3 (the window's mean throughout) to 5, the median final catch point error from 6.0
    /// to 5.8 cm; in throw 3 the rising ball stayed in the image until it grew too large for
    /// the detector (85 px), where it had left the top of the image 0.07 s after the bounce.
    pub bounce_look_return_secs: f64,
    /// Time the gripper takes to close (s).
    pub gripper_closing_secs: f64,
    /// Gap between the open fingers (m): the closing fingers narrow below the ball's diameter
    /// before they are shut, which times the close (see `Controller`'s module docs).
    pub gripper_opening_m: f64,
    /// Distance from the camera's origin to the grasp centre between the fingers, along the
    /// optical axis (m): the camera aims to be this far behind the catch point.
    pub grasp_offset_m: f64,
    /// Longest follow-through after the catch (s).
    pub follow_through_secs: f64,
    /// Longest follow-through distance after the catch (m).
    pub follow_through_max_distance_m: f64,
    /// Height of the floor (m).
    pub floor_height_m: f64,
    /// Height of the camera's origin above the floor when waiting for a rolling ball (m): the
    /// safety height of V-D. The grasp centre lies on the level optical axis, and the fingers,
    /// closing across it, hold a ball whose centre is within half their width (±2.5 cm) of it:
    /// 0.05 puts the axis 7.5 mm above the centre of the 8.5 cm ball and keeps the 4.5 cm
    /// housing around the axis 5 mm off the floor.
    pub rolling_camera_height_m: f64,
    /// How long the arm rests at the end of a throw before it returns to the ready pose (s).
    pub return_after_secs: f64,
    /// The ready pose between throws (rad, track m); `None`: the joints of the first cycle.
    pub ready_joints: Option<[f64; 7]>,
    /// The ballistic model used to predict the ball (eq. 12–13).
    pub flight: FlightConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            cycle_secs: 0.002,
            translation_gain_per_s: [500.0; 3],
            max_position_correction_mps: 1.0,
            max_correction_acceleration_mps2: 6.0,
            rotation_gain_per_s: 200.0,
            dead_zone_px: 10.0,
            gain_growth_threshold_px: 100.0,
            gain_growth_rate: 0.4,
            max_rotation_gain_per_s: 450.0,
            max_correction_angular_acceleration_rad_per_s2: 10.0,
            max_angular_velocity_rad_per_s: 4.0,
            alignment_gain_per_s: 20.0,
            null_space_gain: 50.0,
            pseudo_inverse_damping: 1e-3,
            singular_damping: 0.08,
            singular_region: 0.1,
            rotation_task_weight_m: 0.1,
            floor_rotation_task_weight_m: 0.3,
            track_weight: 4.0,
            max_track_acceleration_mps2: 1.6,
            joint_acceleration_share: 0.85,
            max_cartesian_acceleration_mps2: 25.0,
            max_cartesian_velocity_mps: 0.5,
            baseline_length_m: 0.15,
            baseline_duration_secs: 0.5,
            baseline_preferred_direction: [0.0, 1.0, 0.0],
            prior_ball_position_m: [6.5, 0.0, 1.6],
            prior_ball_velocity_mps: [-6.5, 0.0, 2.5],
            detection_fresh_secs: 0.02,
            ball_lost_secs: 0.15,
            commit_horizon_secs: 0.3,
            estimate_timeout_secs: 0.1,
            first_estimate_timeout_secs: 1.0,
            min_replan_horizon_secs: 0.03,
            bounce_look_half_window_secs: 0.13,
            bounce_look_return_secs: 0.05,
            gripper_closing_secs: 0.05,
            gripper_opening_m: 0.14,
            grasp_offset_m: 0.12,
            follow_through_secs: 0.3,
            follow_through_max_distance_m: 0.3,
            floor_height_m: 0.0,
            rolling_camera_height_m: 0.05,
            return_after_secs: 0.5,
            ready_joints: None,
            flight: FlightConfig::default(),
        }
    }
}

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerConfigError {
    /// The text is not TOML, has an unknown key or a value of the wrong type.
    #[error("controller config: {0}")]
    Parse(String),
    /// A value is NaN or infinite.
    #[error("controller config: `{field}` is {value}, expected a finite number")]
    NotFinite {
        /// The key.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value that must be positive is not.
    #[error("controller config: `{field}` is {value}, expected a positive number")]
    NotPositive {
        /// The key.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A share of a limit is not in (0, 1].
    #[error("controller config: `{field}` is {value}, expected a share in (0, 1]")]
    ShareOutOfRange {
        /// The key.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// `e_b2` must exceed `e_b1` (eq. 23).
    #[error("controller config: gain_growth_threshold_px {e_b2} must exceed dead_zone_px {e_b1}")]
    ThresholdsOutOfOrder {
        /// `e_b1` (px).
        e_b1: f64,
        /// `e_b2` (px).
        e_b2: f64,
    },
    /// The flight model is unusable.
    #[error("controller config: flight: {0}")]
    Flight(#[from] shared_types::flight::FlightConfigError),
}

impl ControllerConfig {
    /// Parses and checks a configuration from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, ControllerConfigError> {
        let config: Self =
            toml::from_str(text).map_err(|e| ControllerConfigError::Parse(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), ControllerConfigError> {
        let positive = [
            ("cycle_secs", self.cycle_secs),
            ("translation_gain_per_s[0]", self.translation_gain_per_s[0]),
            ("translation_gain_per_s[1]", self.translation_gain_per_s[1]),
            ("translation_gain_per_s[2]", self.translation_gain_per_s[2]),
            (
                "max_position_correction_mps",
                self.max_position_correction_mps,
            ),
            ("rotation_gain_per_s", self.rotation_gain_per_s),
            ("dead_zone_px", self.dead_zone_px),
            ("gain_growth_threshold_px", self.gain_growth_threshold_px),
            ("gain_growth_rate", self.gain_growth_rate),
            ("max_rotation_gain_per_s", self.max_rotation_gain_per_s),
            ("alignment_gain_per_s", self.alignment_gain_per_s),
            (
                "max_angular_velocity_rad_per_s",
                self.max_angular_velocity_rad_per_s,
            ),
            ("pseudo_inverse_damping", self.pseudo_inverse_damping),
            ("singular_region", self.singular_region),
            ("rotation_task_weight_m", self.rotation_task_weight_m),
            (
                "floor_rotation_task_weight_m",
                self.floor_rotation_task_weight_m,
            ),
            (
                "max_correction_acceleration_mps2",
                self.max_correction_acceleration_mps2,
            ),
            (
                "max_correction_angular_acceleration_rad_per_s2",
                self.max_correction_angular_acceleration_rad_per_s2,
            ),
            ("track_weight", self.track_weight),
            (
                "max_track_acceleration_mps2",
                self.max_track_acceleration_mps2,
            ),
            (
                "max_cartesian_acceleration_mps2",
                self.max_cartesian_acceleration_mps2,
            ),
            (
                "max_cartesian_velocity_mps",
                self.max_cartesian_velocity_mps,
            ),
            ("baseline_duration_secs", self.baseline_duration_secs),
            ("gripper_opening_m", self.gripper_opening_m),
            ("detection_fresh_secs", self.detection_fresh_secs),
            ("ball_lost_secs", self.ball_lost_secs),
            ("commit_horizon_secs", self.commit_horizon_secs),
            ("estimate_timeout_secs", self.estimate_timeout_secs),
            (
                "first_estimate_timeout_secs",
                self.first_estimate_timeout_secs,
            ),
            ("min_replan_horizon_secs", self.min_replan_horizon_secs),
            ("follow_through_secs", self.follow_through_secs),
            (
                "follow_through_max_distance_m",
                self.follow_through_max_distance_m,
            ),
        ];
        let non_negative = [
            ("null_space_gain", self.null_space_gain),
            ("singular_damping", self.singular_damping),
            ("baseline_length_m", self.baseline_length_m),
            ("gripper_closing_secs", self.gripper_closing_secs),
            ("grasp_offset_m", self.grasp_offset_m),
            ("rolling_camera_height_m", self.rolling_camera_height_m),
            ("return_after_secs", self.return_after_secs),
            (
                "bounce_look_half_window_secs",
                self.bounce_look_half_window_secs,
            ),
            ("bounce_look_return_secs", self.bounce_look_return_secs),
        ];
        let finite = [
            (
                "baseline_preferred_direction",
                self.baseline_preferred_direction,
            ),
            ("prior_ball_position_m", self.prior_ball_position_m),
            ("prior_ball_velocity_mps", self.prior_ball_velocity_mps),
        ];
        for (field, value) in positive.iter().chain(&non_negative) {
            if !value.is_finite() {
                return Err(ControllerConfigError::NotFinite {
                    field,
                    value: *value,
                });
            }
        }
        for (field, value) in positive {
            if value <= 0.0 {
                return Err(ControllerConfigError::NotPositive { field, value });
            }
        }
        for (field, value) in non_negative {
            if value < 0.0 {
                return Err(ControllerConfigError::NotPositive { field, value });
            }
        }
        for (field, values) in finite {
            if let Some(value) = values.iter().find(|v| !v.is_finite()) {
                return Err(ControllerConfigError::NotFinite {
                    field,
                    value: *value,
                });
            }
        }
        if let Some(value) = self
            .ready_joints
            .and_then(|ready| ready.into_iter().find(|v| !v.is_finite()))
        {
            return Err(ControllerConfigError::NotFinite {
                field: "ready_joints",
                value,
            });
        }
        if !self.floor_height_m.is_finite() {
            return Err(ControllerConfigError::NotFinite {
                field: "floor_height_m",
                value: self.floor_height_m,
            });
        }
        if !(self.joint_acceleration_share > 0.0 && self.joint_acceleration_share <= 1.0) {
            return Err(ControllerConfigError::ShareOutOfRange {
                field: "joint_acceleration_share",
                value: self.joint_acceleration_share,
            });
        }
        if self.gain_growth_threshold_px <= self.dead_zone_px {
            return Err(ControllerConfigError::ThresholdsOutOfOrder {
                e_b1: self.dead_zone_px,
                e_b2: self.gain_growth_threshold_px,
            });
        }
        shared_types::flight::BallisticModel::new(&self.flight)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_acceleration_share_outside_zero_to_one_is_refused() {
        for value in [0.0, 1.5, f64::NAN] {
            let sut = ControllerConfig {
                joint_acceleration_share: value,
                ..ControllerConfig::default()
            };
            assert!(matches!(
                sut.validate(),
                Err(ControllerConfigError::ShareOutOfRange { .. })
            ));
        }
    }

    #[test]
    fn empty_text_gives_the_paper_gains_and_the_documented_baseline() {
        let sut = ControllerConfig::from_toml_str("").unwrap();
        assert_eq!(sut, ControllerConfig::default());
        assert_eq!(sut.translation_gain_per_s, [500.0; 3]);
        assert_eq!(
            (
                sut.rotation_gain_per_s,
                sut.dead_zone_px,
                sut.gain_growth_threshold_px
            ),
            (200.0, 10.0, 100.0)
        );
        // The paper's 500 ms, over 15 cm rather than its 50 (see the field's docs).
        assert_eq!(
            (sut.baseline_length_m, sut.baseline_duration_secs),
            (0.15, 0.5)
        );
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_with_their_name() {
        let unknown = ControllerConfig::from_toml_str("kp = 3.0").unwrap_err();
        assert!(unknown.to_string().contains("kp"), "{unknown}");
        let negative = ControllerConfig::from_toml_str("cycle_secs = -0.002").unwrap_err();
        assert!(negative.to_string().contains("cycle_secs"), "{negative}");
        let order = ControllerConfig::from_toml_str("dead_zone_px = 150.0").unwrap_err();
        assert!(matches!(
            order,
            ControllerConfigError::ThresholdsOutOfOrder { .. }
        ));
        let ready =
            ControllerConfig::from_toml_str("ready_joints = [0.0, nan, 0.0, 0.0, 0.0, 0.0, 0.0]")
                .unwrap_err();
        assert!(ready.to_string().contains("ready_joints"), "{ready}");
        let braking =
            ControllerConfig::from_toml_str("max_correction_acceleration_mps2 = 0.0").unwrap_err();
        assert!(braking.to_string().contains("max_correction"), "{braking}");
        let partial = ControllerConfig::from_toml_str("rotation_gain_per_s = 150.0").unwrap();
        assert_eq!(partial.rotation_gain_per_s, 150.0);
        assert_eq!(partial.dead_zone_px, 10.0);
    }
}
