//! The scenario file: everything that varies from throw to throw, and its seed.
//!
//! A TOML file with the sections below; a key left out keeps its default, an unknown key is an
//! error that names it. `scenarios/default.toml` in this crate is the commented example and
//! holds exactly the defaults, which reproduce the paper's set-up (section VIII): a thrower 6–7 m
//! in front of the arm, flights of about a second, interception points inside a Smart-Six's
//! reach.

use crate::ball::{BallPhysics, ContactParams, PhysicsError};
use crate::simulator::MAX_STEP_S;
use crate::spread::{NormalSpread, UniformRange};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a scenario could not be loaded.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The text is not valid TOML for a scenario; the message names the bad key and its line.
    #[error("scenario is malformed: {message}")]
    Parse {
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    #[error("scenario key `{key}`: {reason}")]
    Invalid {
        /// Dotted path of the key, e.g. `ball.mass_kg`.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn invalid(key: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        key: key.to_owned(),
        reason: reason.into(),
    }
}

/// A complete scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Seed of all random draws; throw i uses ChaCha8 stream i of this seed.
    pub seed: u64,
    /// Height of the floor plane (m).
    pub floor_height_m: f64,
    /// Physics step (s), at most 0.5 ms.
    pub step_s: f64,
    /// How long each throw is simulated at most (s); a ball at rest ends it earlier.
    pub duration_s: f64,
    /// The ball and the floor, with per-throw spreads.
    pub ball: BallSpreads,
    /// The air.
    pub air: AirScenario,
    /// Where the arm is and what it can reach.
    pub arm: ArmWorkspace,
    /// Where the thrower stands and how well they aim.
    pub thrower: ThrowerScenario,
    /// Relative frequencies of the three kinds of throw.
    pub mix: ThrowMix,
    /// Throws that reach the arm in the air.
    pub flying: FlyingThrows,
    /// Throws that bounce once on the way.
    pub bouncing: BouncingThrows,
    /// Throws rolled along the floor.
    pub rolling: RollingThrows,
    /// Camera noise and lighting, carried for the renderer.
    pub camera: CameraScenario,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            seed: 1,
            floor_height_m: 0.0,
            step_s: 0.25e-3,
            duration_s: 3.0,
            ball: BallSpreads::default(),
            air: AirScenario::default(),
            arm: ArmWorkspace::default(),
            thrower: ThrowerScenario::default(),
            mix: ThrowMix::default(),
            flying: FlyingThrows::default(),
            bouncing: BouncingThrows::default(),
            rolling: RollingThrows::default(),
            camera: CameraScenario::default(),
        }
    }
}

/// Per-throw spreads of the ball's and the floor's coefficients (see [`BallPhysics`] and
/// [`ContactParams`] for what each means). Nominal values are the paper's ball.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BallSpreads {
    /// Radius (m).
    pub radius_m: NormalSpread,
    /// Mass (kg).
    pub mass_kg: NormalSpread,
    /// Moment of inertia as a fraction of m r².
    pub inertia_factor: NormalSpread,
    /// Drag coefficient c_w.
    pub drag_coefficient: NormalSpread,
    /// Lift-coefficient slope C_Lα.
    pub lift_slope: NormalSpread,
    /// Lift-coefficient saturation C_Lmax.
    pub lift_max: NormalSpread,
    /// Aerodynamic spin-decay coefficient C_M.
    pub spin_decay_coefficient: NormalSpread,
    /// Normal restitution at the reference speed.
    pub restitution: NormalSpread,
    /// Reference impact speed of `restitution` (m/s).
    pub restitution_reference_speed_m_s: f64,
    /// Relative fall of restitution per m/s of impact speed.
    pub restitution_slope_per_m_s: NormalSpread,
    /// Coulomb friction coefficient with the floor.
    pub friction_coefficient: NormalSpread,
    /// Tangential restitution of a sticking impact.
    pub tangential_restitution: NormalSpread,
    /// Rolling resistance coefficient.
    pub rolling_resistance: NormalSpread,
    /// Pivot friction coefficient.
    pub pivot_friction: NormalSpread,
    /// Impacts sending the ball up slower than this leave it on the floor (m/s).
    pub landing_speed_m_s: f64,
}

impl Default for BallSpreads {
    fn default() -> Self {
        Self {
            radius_m: NormalSpread::fixed(0.0425),
            mass_kg: NormalSpread::new(0.032, 0.0008),
            inertia_factor: NormalSpread::new(0.6, 0.02),
            drag_coefficient: NormalSpread::new(0.45, 0.03),
            lift_slope: NormalSpread::new(1.0, 0.15),
            lift_max: NormalSpread::fixed(0.5),
            spin_decay_coefficient: NormalSpread::new(0.05, 0.01),
            restitution: NormalSpread::new(0.785, 0.03),
            restitution_reference_speed_m_s: 5.0,
            restitution_slope_per_m_s: NormalSpread::new(0.02, 0.005),
            friction_coefficient: NormalSpread::new(0.5, 0.08),
            tangential_restitution: NormalSpread::new(0.15, 0.04),
            rolling_resistance: NormalSpread::new(0.03, 0.008),
            pivot_friction: NormalSpread::new(0.05, 0.01),
            landing_speed_m_s: 0.15,
        }
    }
}

/// The air.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AirScenario {
    /// Air density (kg/m³); the paper uses 1.293.
    pub density_kg_m3: NormalSpread,
    /// Gravitational acceleration (m/s²).
    pub gravity_m_s2: f64,
}

impl Default for AirScenario {
    fn default() -> Self {
        Self {
            density_kg_m3: NormalSpread::fixed(1.293),
            gravity_m_s2: 9.81,
        }
    }
}

/// The arm's place in the world and the sphere it can reach.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmWorkspace {
    /// The arm base (m): near the world origin, on a plinth 0.4 m above the floor.
    pub base_in_world: [f64; 3],
    /// Centre of the reachable sphere (m): the shoulder, 0.45 m above the base.
    pub reach_centre_in_world: [f64; 3],
    /// Radius of the sphere the grasp centre reaches (m): a Smart-Six's wrist reaches ≈ 1.4 m,
    /// and the grasp centre lies 0.22 m beyond the flange (camera 0.10 m, grasp 0.12 m), so 1.6.
    /// The arm's level pose over the floor at the goal line is inside it.
    pub reach_radius_m: f64,
}

impl Default for ArmWorkspace {
    fn default() -> Self {
        Self {
            base_in_world: [0.0, 0.0, 0.4],
            reach_centre_in_world: [0.0, 0.0, 0.85],
            reach_radius_m: 1.6,
        }
    }
}

/// Where the thrower stands (towards +x) and how well they aim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrowerScenario {
    /// Release point x (m).
    pub x_m: UniformRange,
    /// Release point y (m).
    pub y_m: UniformRange,
    /// Relative error of the launch speed after aiming (0.01 = 1 %).
    pub speed_error: NormalSpread,
    /// Error of the launch direction after aiming, in azimuth and in elevation (rad).
    pub aim_error_rad: NormalSpread,
}

impl Default for ThrowerScenario {
    fn default() -> Self {
        Self {
            x_m: UniformRange::new(6.0, 7.0),
            y_m: UniformRange::new(-0.5, 0.5),
            speed_error: NormalSpread::new(0.0, 0.005),
            aim_error_rad: NormalSpread::new(0.0, 0.002),
        }
    }
}

/// Relative frequencies of the three kinds of throw (weights, not necessarily summing to 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrowMix {
    /// Weight of flying throws.
    pub flying: f64,
    /// Weight of bouncing throws.
    pub bouncing: f64,
    /// Weight of rolling throws.
    pub rolling: f64,
}

impl Default for ThrowMix {
    /// The paper's campaign: 100 throws of each kind.
    fn default() -> Self {
        Self {
            flying: 1.0,
            bouncing: 1.0,
            rolling: 1.0,
        }
    }
}

/// A box of interception points (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetBox {
    /// x range (m).
    pub x_m: UniformRange,
    /// y range (m).
    pub y_m: UniformRange,
    /// z range (m).
    pub z_m: UniformRange,
}

/// Spin at release in the throw's own frame: forward f̂ the horizontal launch direction, up ẑ.
/// ω = backspin·(f̂ × ẑ) + sidespin·ẑ + gyrospin·f̂ (rad/s): backspin lifts, sidespin bends the
/// path to the left of f̂ (seen from above), gyrospin (about f̂) lifts nothing in the air but
/// kicks sideways at a bounce.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpinSpreads {
    /// Backspin (rad/s); negative is topspin.
    pub backspin_rad_s: NormalSpread,
    /// Sidespin about the vertical (rad/s).
    pub sidespin_rad_s: NormalSpread,
    /// Spin about the direction of travel (rad/s).
    pub gyrospin_rad_s: NormalSpread,
}

/// Throws that reach the interception point in the air.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlyingThrows {
    /// Height of the release point (m).
    pub release_height_m: UniformRange,
    /// Time from release to the interception point (s).
    pub flight_time_s: UniformRange,
    /// Where the ball is aimed.
    pub target: TargetBox,
    /// Spin at release.
    pub spin: SpinSpreads,
}

impl Default for FlyingThrows {
    fn default() -> Self {
        Self {
            release_height_m: UniformRange::new(1.6, 2.0),
            flight_time_s: UniformRange::new(0.9, 1.1),
            target: TargetBox {
                x_m: UniformRange::new(0.6, 1.0),
                y_m: UniformRange::new(-0.4, 0.4),
                z_m: UniformRange::new(0.7, 1.3),
            },
            spin: SpinSpreads {
                backspin_rad_s: NormalSpread::new(15.0, 10.0),
                sidespin_rad_s: NormalSpread::new(0.0, 6.0),
                gyrospin_rad_s: NormalSpread::new(0.0, 6.0),
            },
        }
    }
}

/// Throws that bounce once on the floor before the interception point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BouncingThrows {
    /// Height of the release point (m).
    pub release_height_m: UniformRange,
    /// Where the bounce lies, as a fraction of the horizontal way from release to target.
    pub bounce_fraction: UniformRange,
    /// Preferred time from release to the target (s); of the launches that bounce there and
    /// reach the target, the solve takes the one arriving closest to it.
    pub arrival_time_s: UniformRange,
    /// Where the ball is aimed after the bounce.
    pub target: TargetBox,
    /// Spin at release.
    pub spin: SpinSpreads,
}

impl Default for BouncingThrows {
    fn default() -> Self {
        Self {
            release_height_m: UniformRange::new(1.2, 1.8),
            bounce_fraction: UniformRange::new(0.65, 0.8),
            arrival_time_s: UniformRange::new(0.9, 1.2),
            target: TargetBox {
                x_m: UniformRange::new(0.6, 1.0),
                y_m: UniformRange::new(-0.4, 0.4),
                z_m: UniformRange::new(0.4, 0.8),
            },
            spin: SpinSpreads {
                backspin_rad_s: NormalSpread::new(5.0, 10.0),
                sidespin_rad_s: NormalSpread::new(0.0, 6.0),
                gyrospin_rad_s: NormalSpread::new(0.0, 6.0),
            },
        }
    }
}

/// Throws rolled (bowled) along the floor towards the goal line x = `goal_line_x_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RollingThrows {
    /// The goal line in the arm's workspace, the line x = this on the floor (m); default 1.2.
    /// The catch there (V-D) holds the camera 5 cm off the floor with a level axis, 12 cm short
    /// of the ball: the arm reaches that pose only for a camera between x = 0.9 and 1.3 m.
    pub goal_line_x_m: f64,
    /// Where along the goal line the ball is aimed (m).
    pub goal_y_m: UniformRange,
    /// Time from release to the goal line (s).
    pub arrival_time_s: UniformRange,
    /// Forward spin at release as a fraction of the rolling spin (1 rolls at once, 0 skids).
    pub roll_fraction: NormalSpread,
    /// Spin about the direction of travel (rad/s): while the ball slides, friction turns it into
    /// a sideways force and the path curves.
    pub hook_spin_rad_s: NormalSpread,
    /// Spin about the vertical (rad/s): Magnus lift bends the path of the rolling ball.
    pub vertical_spin_rad_s: NormalSpread,
}

impl Default for RollingThrows {
    fn default() -> Self {
        Self {
            goal_line_x_m: 1.2,
            goal_y_m: UniformRange::new(-0.5, 0.5),
            arrival_time_s: UniformRange::new(1.3, 1.8),
            roll_fraction: NormalSpread::new(0.6, 0.2),
            hook_spin_rad_s: NormalSpread::new(0.0, 15.0),
            vertical_spin_rad_s: NormalSpread::new(0.0, 10.0),
        }
    }
}

/// Camera noise and lighting; the world only carries them to the renderer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraScenario {
    /// Standard deviation of the sensor noise (8-bit digital numbers).
    pub noise_sd_dn: f64,
    /// Scene illumination relative to nominal, drawn per throw.
    pub illumination: UniformRange,
    /// Fraction of the light lost where the ball's path crosses shadows.
    pub shadow_depth: UniformRange,
    /// Exposure time of a frame (s).
    pub exposure_s: f64,
    /// Delay from the end of the exposure to the frame being available (s).
    pub readout_latency_s: f64,
}

impl Default for CameraScenario {
    fn default() -> Self {
        Self {
            noise_sd_dn: 2.0,
            illumination: UniformRange::new(0.6, 1.0),
            shadow_depth: UniformRange::new(0.0, 0.5),
            exposure_s: 0.002,
            readout_latency_s: 0.004,
        }
    }
}

impl Scenario {
    /// Parses and validates a scenario from TOML text.
    ///
    /// # Errors
    /// [`ScenarioError::Parse`] for malformed TOML or an unknown or mistyped key (the message
    /// names it), [`ScenarioError::Invalid`] for a value out of range.
    pub fn from_toml_str(text: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            message: e.to_string(),
        })?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Reads, parses and validates a scenario file.
    ///
    /// # Errors
    /// [`ScenarioError::Read`] if the file cannot be read, otherwise as
    /// [`Scenario::from_toml_str`].
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// The physical coefficients with every spread at its `pick`ed value.
    pub(crate) fn physics_with(&self, mut pick: impl FnMut(&NormalSpread) -> f64) -> BallPhysics {
        let b = &self.ball;
        BallPhysics {
            radius_m: pick(&b.radius_m),
            mass_kg: pick(&b.mass_kg),
            inertia_factor: pick(&b.inertia_factor),
            drag_coefficient: pick(&b.drag_coefficient),
            lift_slope: pick(&b.lift_slope),
            lift_max: pick(&b.lift_max),
            spin_decay_coefficient: pick(&b.spin_decay_coefficient),
            air_density_kg_m3: pick(&self.air.density_kg_m3),
            gravity_m_s2: self.air.gravity_m_s2,
            floor_height_m: self.floor_height_m,
            contact: ContactParams {
                restitution: pick(&b.restitution),
                restitution_reference_speed_m_s: b.restitution_reference_speed_m_s,
                restitution_slope_per_m_s: pick(&b.restitution_slope_per_m_s),
                friction_coefficient: pick(&b.friction_coefficient),
                tangential_restitution: pick(&b.tangential_restitution),
                rolling_resistance: pick(&b.rolling_resistance),
                pivot_friction: pick(&b.pivot_friction),
                landing_speed_m_s: b.landing_speed_m_s,
            },
        }
    }

    /// Checks every value; the error names the first bad key.
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`].
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let finite = |key: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(invalid(key, "must be finite"))
            }
        };
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, format!("must be positive, is {v}")))
            }
        };
        finite("floor_height_m", self.floor_height_m)?;
        if !(self.step_s > 0.0 && self.step_s <= MAX_STEP_S) {
            return Err(invalid(
                "step_s",
                format!("must lie in (0, {MAX_STEP_S}] s, is {}", self.step_s),
            ));
        }
        positive("duration_s", self.duration_s)?;
        self.validate_ball()?;

        let arm = &self.arm;
        for (key, v) in [
            ("arm.base_in_world", arm.base_in_world),
            ("arm.reach_centre_in_world", arm.reach_centre_in_world),
        ] {
            if v.iter().any(|c| !c.is_finite()) {
                return Err(invalid(key, "must be finite"));
            }
        }
        positive("arm.reach_radius_m", arm.reach_radius_m)?;

        let t = &self.thrower;
        range("thrower.x_m", &t.x_m)?;
        range("thrower.y_m", &t.y_m)?;
        spread("thrower.speed_error", &t.speed_error)?;
        spread("thrower.aim_error_rad", &t.aim_error_rad)?;
        if t.speed_error.bounds().0 <= -0.5 {
            return Err(invalid(
                "thrower.speed_error",
                "may not cost half the speed or more",
            ));
        }

        let m = &self.mix;
        for (key, w) in [
            ("mix.flying", m.flying),
            ("mix.bouncing", m.bouncing),
            ("mix.rolling", m.rolling),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(invalid(
                    key,
                    format!("a weight must be finite and >= 0, is {w}"),
                ));
            }
        }
        if m.flying + m.bouncing + m.rolling <= 0.0 {
            return Err(invalid("mix", "at least one weight must be positive"));
        }

        let contact_z = self.floor_height_m + self.ball.radius_m.bounds().1;
        let f = &self.flying;
        self.validate_release("flying", &f.release_height_m, contact_z, &f.target)?;
        range("flying.flight_time_s", &f.flight_time_s)?;
        if f.flight_time_s.min <= 0.0 {
            return Err(invalid("flying.flight_time_s", "must be positive"));
        }
        spins("flying.spin", &f.spin)?;

        let b = &self.bouncing;
        self.validate_release("bouncing", &b.release_height_m, contact_z, &b.target)?;
        range("bouncing.bounce_fraction", &b.bounce_fraction)?;
        if !(b.bounce_fraction.min > 0.0 && b.bounce_fraction.max < 1.0) {
            return Err(invalid(
                "bouncing.bounce_fraction",
                "must lie inside (0, 1)",
            ));
        }
        range("bouncing.arrival_time_s", &b.arrival_time_s)?;
        if b.arrival_time_s.min <= 0.0 {
            return Err(invalid("bouncing.arrival_time_s", "must be positive"));
        }
        spins("bouncing.spin", &b.spin)?;

        let r = &self.rolling;
        finite("rolling.goal_line_x_m", r.goal_line_x_m)?;
        if r.goal_line_x_m >= t.x_m.min {
            return Err(invalid(
                "rolling.goal_line_x_m",
                "must lie between the arm and the thrower (below thrower.x_m)",
            ));
        }
        range("rolling.goal_y_m", &r.goal_y_m)?;
        range("rolling.arrival_time_s", &r.arrival_time_s)?;
        if r.arrival_time_s.min <= 0.0 {
            return Err(invalid("rolling.arrival_time_s", "must be positive"));
        }
        spread("rolling.roll_fraction", &r.roll_fraction)?;
        spread("rolling.hook_spin_rad_s", &r.hook_spin_rad_s)?;
        spread("rolling.vertical_spin_rad_s", &r.vertical_spin_rad_s)?;

        let c = &self.camera;
        if !(c.noise_sd_dn.is_finite() && c.noise_sd_dn >= 0.0) {
            return Err(invalid("camera.noise_sd_dn", "must be finite and >= 0"));
        }
        range("camera.illumination", &c.illumination)?;
        range("camera.shadow_depth", &c.shadow_depth)?;
        positive("camera.exposure_s", c.exposure_s)?;
        if !(c.readout_latency_s.is_finite() && c.readout_latency_s >= 0.0) {
            return Err(invalid(
                "camera.readout_latency_s",
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }

    fn validate_ball(&self) -> Result<(), ScenarioError> {
        let b = &self.ball;
        for (key, s) in [
            ("ball.radius_m", &b.radius_m),
            ("ball.mass_kg", &b.mass_kg),
            ("ball.inertia_factor", &b.inertia_factor),
            ("ball.drag_coefficient", &b.drag_coefficient),
            ("ball.lift_slope", &b.lift_slope),
            ("ball.lift_max", &b.lift_max),
            ("ball.spin_decay_coefficient", &b.spin_decay_coefficient),
            ("ball.restitution", &b.restitution),
            (
                "ball.restitution_slope_per_m_s",
                &b.restitution_slope_per_m_s,
            ),
            ("ball.friction_coefficient", &b.friction_coefficient),
            ("ball.tangential_restitution", &b.tangential_restitution),
            ("ball.rolling_resistance", &b.rolling_resistance),
            ("ball.pivot_friction", &b.pivot_friction),
            ("air.density_kg_m3", &self.air.density_kg_m3),
        ] {
            spread(key, s)?;
        }
        // Each coefficient's valid set is an interval, so both ends of every spread being valid
        // means every draw is.
        for physics in [
            self.physics_with(|s| s.bounds().0),
            self.physics_with(|s| s.bounds().1),
        ] {
            physics.validate().map_err(|e| match e {
                PhysicsError::OutOfRange {
                    name,
                    value,
                    expected,
                } => {
                    let section = match name {
                        "air_density_kg_m3" => "air.density_kg_m3".to_owned(),
                        "gravity_m_s2" => "air.gravity_m_s2".to_owned(),
                        "floor_height_m" => "floor_height_m".to_owned(),
                        other => format!("ball.{other}"),
                    };
                    invalid(
                        &section,
                        format!("draws reach {value}, outside the physical range {expected}"),
                    )
                }
            })?;
        }
        Ok(())
    }

    fn validate_release(
        &self,
        section: &str,
        release_height_m: &UniformRange,
        contact_z: f64,
        target: &TargetBox,
    ) -> Result<(), ScenarioError> {
        let key = format!("{section}.release_height_m");
        range(&key, release_height_m)?;
        if release_height_m.min < contact_z {
            return Err(invalid(&key, "the ball would start inside the floor"));
        }
        range(&format!("{section}.target.x_m"), &target.x_m)?;
        range(&format!("{section}.target.y_m"), &target.y_m)?;
        let key = format!("{section}.target.z_m");
        range(&key, &target.z_m)?;
        if target.z_m.min < contact_z {
            return Err(invalid(&key, "targets must lie above the floor"));
        }
        if target.x_m.max >= self.thrower.x_m.min {
            return Err(invalid(
                &format!("{section}.target.x_m"),
                "targets must lie between the arm and the thrower (below thrower.x_m)",
            ));
        }
        Ok(())
    }
}

fn spread(key: &str, s: &NormalSpread) -> Result<(), ScenarioError> {
    s.problem().map_or(Ok(()), |p| Err(invalid(key, p)))
}

fn range(key: &str, r: &UniformRange) -> Result<(), ScenarioError> {
    r.problem().map_or(Ok(()), |p| Err(invalid(key, p)))
}

fn spins(key: &str, s: &SpinSpreads) -> Result<(), ScenarioError> {
    spread(&format!("{key}.backspin_rad_s"), &s.backspin_rad_s)?;
    spread(&format!("{key}.sidespin_rad_s"), &s.sidespin_rad_s)?;
    spread(&format!("{key}.gyrospin_rad_s"), &s.gyrospin_rad_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT_TOML: &str = include_str!("../scenarios/default.toml");

    #[test]
    fn shipped_default_scenario_parses_to_the_defaults() {
        let parsed = Scenario::from_toml_str(DEFAULT_TOML).unwrap();
        assert_eq!(parsed, Scenario::default());
    }

    #[test]
    fn load_reads_the_shipped_file_and_names_a_missing_one() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        assert_eq!(
            Scenario::load(&dir.join("default.toml")).unwrap(),
            Scenario::default()
        );
        let missing = dir.join("no-such-scenario.toml");
        let err = Scenario::load(&missing).unwrap_err();
        assert!(matches!(err, ScenarioError::Read { .. }));
        assert!(err.to_string().contains("no-such-scenario.toml"), "{err}");
    }

    #[test]
    fn empty_file_gives_the_defaults() {
        assert_eq!(Scenario::from_toml_str("").unwrap(), Scenario::default());
    }

    #[test]
    fn unknown_key_is_refused_by_name() {
        let err =
            Scenario::from_toml_str("[ball]\nmas_kg = { mean = 0.03, sd = 0.0 }\n").unwrap_err();
        assert!(matches!(err, ScenarioError::Parse { .. }));
        assert!(err.to_string().contains("mas_kg"), "{err}");

        let err = Scenario::from_toml_str(
            "[flying.spin]\nbackspin_rad_s = { mean = 1.0, sigma = 2.0 }\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("sigma"), "{err}");
    }

    #[test]
    fn out_of_range_value_is_refused_by_key() {
        let err = Scenario::from_toml_str("[ball]\nrestitution = { mean = 0.9, sd = 0.1 }\n")
            .unwrap_err();
        match err {
            ScenarioError::Invalid { key, .. } => assert_eq!(key, "ball.restitution"),
            other => panic!("expected Invalid, got {other}"),
        }
        let err = Scenario::from_toml_str("step_s = 0.001\n").unwrap_err();
        assert!(err.to_string().contains("step_s"), "{err}");
        let err = Scenario::from_toml_str("[mix]\nflying = 0.0\nbouncing = 0.0\nrolling = 0.0\n")
            .unwrap_err();
        assert!(err.to_string().contains("mix"), "{err}");
    }

    #[test]
    fn a_partial_file_overrides_only_its_keys() {
        let s = Scenario::from_toml_str("seed = 42\n[rolling]\ngoal_line_x_m = 0.7\n").unwrap();
        assert_eq!(s.seed, 42);
        assert_eq!(s.rolling.goal_line_x_m, 0.7);
        assert_eq!(s.flying, FlyingThrows::default());
    }
}
