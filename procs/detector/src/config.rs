//! The detector's configuration, with the paper's values (section VIII-A) as defaults.

use serde::Deserialize;
use shared_types::camera::CameraIntrinsics;
use thiserror::Error;

use crate::affinity::Evaluation;
use crate::search::Thresholds;

/// Everything the detector can be tuned with. Unknown keys are refused; missing keys take
/// the defaults below.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// r⁻ of the first, full-frame detection, in pixels. Default 10: with the paper's ball
    /// and lens, 10–14 px is a ball 5–6 m away (VIII-A).
    pub radius_min_px: usize,
    /// r⁺ of the first, full-frame detection, in pixels. Default 14 (VIII-A).
    pub radius_max_px: usize,
    /// Largest radius followed while tracking, in pixels: the ball grows as it approaches.
    /// Default 64, a 9 cm ball at about 0.8 m with the paper's lens.
    pub track_radius_max_px: usize,
    /// α_min: least affinity A_r (eq. 3) of a candidate, in [0, 1]. Default 0.4 (the paper
    /// gives no value): random gradient directions average ½·|C|² (see `affinity`), a clean
    /// circle is near 1. The response S_r below is what tells a ball from the shading and
    /// clutter around it; measured on the simulated camera's frames, α_min above 0.4 only
    /// loses balls under sensor noise, whose rim's purity it lowers (0.45 found 3 % fewer),
    /// and 0.35 finds no more.
    pub alpha_min: f32,
    /// Least affinity of a candidate on the subsampled image of the pyramid, where the
    /// coarser circle fits the edge less well. Default 0.35.
    pub alpha_min_coarse: f32,
    /// Least radial-minus-tangential response S_r = 2·A_r − M_r of a candidate, in [0, 1]
    /// (see the search): 0 for a smooth shading or a straight edge, 1 for a clean circle.
    /// It ranks the candidates and picks each centre's radius. Default 0.35: on the
    /// simulated camera's frames, a ball whose lower half is shaded against a floor of
    /// similar grey, or under 2–6 DN of noise, scores 0.35–0.5 at its true circle (76 of the
    /// 133 balls in 800 missed at 0.5); below `response_clear` the contour must also be
    /// nearly exactly circular. 0.3 finds no more.
    pub response_min: f32,
    /// Least response S_r at which a full-frame candidate is accepted on the sub-pixel
    /// verification alone. Default 0.5: clutter reaches 0.44 on the simulated camera's
    /// ball-free frames and just under 0.5 on the detector tests' cluttered ones.
    pub response_clear: f32,
    /// Largest RMS distance of the contour points from their fitted circle of a full-frame
    /// candidate below `response_clear`, in pixels. Default 0.3: on 2000 of the simulated
    /// camera's ball-free frames, no candidate with S_r in 0.35–0.5 fitted within 0.35 px
    /// (0.35 let one through), while nine in ten still balls fit within 0.2 px and nine in
    /// ten under noise within 0.27 px.
    pub weak_max_residual_px: f64,
    /// Least response S_r on the subsampled image of the pyramid. Default 0.3.
    pub response_min_coarse: f32,
    /// Most circles reported per frame, best first. Default 3.
    pub max_candidates: usize,
    /// Most candidates of the subsampled image confirmed at full resolution, the best local
    /// maxima of its response. Default 8: on the simulated camera's frames, 24 found one ball
    /// in 800 more.
    pub coarse_candidates: usize,
    /// Two full-resolution candidates closer than this many times the smaller radius, with
    /// radii about as far apart, are one circle; only the better is kept (non-maximum
    /// suppression, see the search). Default 1.
    pub nms_radius_factor: f64,
    /// Halvings of the image for the first detection (IV-C): 0 searches the full image; L
    /// searches each radius on every 2^l-th row and column, for the largest l ≤ L (at least 1)
    /// that keeps its circle at least 8 px (radii below 32 on the half image, 32–63 on the
    /// quarter image, …), and confirms at full resolution. Default 2: the cost of a search
    /// grows with the radius, and a large ball loses nothing at a quarter of the resolution
    /// (at 4–6 px on the quarter image, the cell's balls of 16–31 px were found 1–7 points
    /// less often).
    pub pyramid_levels: u32,
    /// The tracking window (IV-C).
    pub window: WindowConfig,
    /// The sub-pixel refinement (IV-D).
    pub subpixel: SubpixelConfig,
    /// The camera the frames come from (`[camera]`, the keys of the cell's camera model).
    /// With it the refinement fits the contour with the silhouette a sphere casts through
    /// this pinhole, an ellipse away from the optical axis, and reports that ellipse's centre
    /// and mean semi-axis; without it (`None`, for images of an unknown camera), a circle, as
    /// the paper does. Default: the cell's camera, as every process assumes. A circle fitted
    /// to the part of an off-axis ball's rim that shows is up to 0.4 px off its centre.
    pub camera: Option<CameraIntrinsics>,
    /// Forces an evaluation path; `None` takes the fastest the processor supports.
    pub evaluation: Option<Evaluation>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            radius_min_px: 10,
            radius_max_px: 14,
            track_radius_max_px: 64,
            alpha_min: 0.4,
            alpha_min_coarse: 0.35,
            response_min: 0.35,
            response_clear: 0.5,
            weak_max_residual_px: 0.3,
            response_min_coarse: 0.3,
            max_candidates: 3,
            coarse_candidates: 8,
            nms_radius_factor: 1.0,
            pyramid_levels: 2,
            window: WindowConfig::default(),
            subpixel: SubpixelConfig::default(),
            camera: Some(CameraIntrinsics::default()),
            evaluation: None,
        }
    }
}

/// The square region searched once the ball is tracked (IV-C): placed at the position
/// predicted from the previous position and velocity, sized from the previous radius.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowConfig {
    /// Smallest side of the window, in pixels. Default 38, the paper's window after the
    /// first detection (VIII-A).
    pub min_side_px: usize,
    /// Side of the window per previous ball diameter (the safety factor). Default 1.6, so a
    /// 12 px ball gets the paper's 38 px window.
    pub side_per_diameter: f64,
    /// Radii searched on each side of the predicted radius, in pixels. Default 2.
    pub radius_margin_px: usize,
    /// Least travel of the centre the window allows around the prediction, in pixels; the
    /// window grows when the side above would leave less. Default 3.
    pub min_centre_slack_px: usize,
    /// α_min inside the window. Default 0.4, below the full frame's: the window already
    /// says where the ball is and how large, and the sub-pixel verification still requires
    /// a circular edge, so a ball whose shaded side or noise lowers its affinity is kept.
    pub alpha_min: f32,
    /// Least response S_r inside the window. Default 0.2, for the same reason.
    pub response_min: f32,
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self {
            min_side_px: 38,
            side_per_diameter: 1.6,
            radius_margin_px: 2,
            min_centre_slack_px: 3,
            alpha_min: 0.4,
            response_min: 0.2,
        }
    }
}

/// The sub-pixel refinement of IV-D.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SubpixelConfig {
    /// Whether circles are refined at all. Default true.
    pub enabled: bool,
    /// Whether a candidate the refinement fails on is dropped. Default true: the affinity
    /// measures only the purity of radial gradients, so any smooth blob of faint texture can
    /// score like a ball; a ball also has a real intensity step (at least `min_edge_step`) in
    /// at least `min_points` directions.
    pub verify: bool,
    /// n_d, radial directions searched for the contour. Default 48.
    pub directions: usize,
    /// Points whose distance from the fitted circle departs from the mean by more than this
    /// many standard deviations are discarded, and the fit repeated. Default 2.5.
    pub rejection_factor: f64,
    /// Fewest contour points a fit may rest on. Default 18, over a third of the default
    /// directions: a ball shows its edge nearly all around, clutter only in places.
    pub min_points: usize,
    /// Least half-width of the band searched around the radius, in pixels. Default 4: the
    /// integer radius can fall short of the edge, because the smooth shading inside a
    /// sphere also has radial gradients.
    pub search_half_width_min_px: f64,
    /// Half-width of that band per pixel of radius. Default 0.3.
    pub search_half_width_fraction: f64,
    /// Least arc of the circle, in degrees, that the kept contour points must cover with no
    /// gap wider than three directions (22.5° at the default 48). Default 80: a ball shows at
    /// least its lit cap whole, while the end of a bar or panel as tall as the ball's diameter
    /// shows three short arcs about its three sides, split at its corners: on the simulated
    /// camera's ball-free frames of one scene such ends gave 32 of 1000 frames a circle, 2
    /// with this bound, and the balls missed among 1600 frames of that scene fell from 16 to 12
    /// (a rejected end no longer outranks the ball). 60° left 4 such frames; 100° lost
    /// blurred balls.
    pub min_arc_deg: f64,
    /// Least intensity step for an edge, in grey levels: across one pixel where the contour
    /// is searched, and between the levels either side where it is placed at the step (all
    /// but transitions too wide to place so). Default 8.
    pub min_edge_step: f32,
    /// Largest RMS distance of the contour points from their fitted circle, in pixels.
    /// Default 0.6: a ball's edge is circular to a fraction of a pixel even when blurred,
    /// while clutter (bar ends, corners) only approximates a circle.
    pub max_residual_px: f64,
    /// For a ball being followed (in the tracking window, or searched for once the window lost
    /// it), the same bound per pixel of radius where that is more. Default 0.02 (above 30 px):
    /// a ball near the camera moves fast across the image, and the blur that leaves a small
    /// ball's contour within 0.6 px can leave a large one's further off. (A ball 1.5 m away,
    /// 45 px, rising off a bounce smears 14 px in a 2 ms exposure; its contour placed at the
    /// step fits to 0.1–0.3 px, at the inflection it fitted to 0.5–0.85 px.) The first
    /// detection keeps the fixed bound: on the simulated camera's noisy frames the looser one
    /// let through fits 2.5 px off the centre.
    pub max_residual_per_radius: f64,
    /// Contour searches, each from the previous fit. Default 1: each contour point is where
    /// its ray crosses the edge, which a ray from a centre a pixel off crosses at nearly the
    /// same angle, so a second search from the fitted centre gains nothing measurable.
    pub passes: usize,
}

impl Default for SubpixelConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            verify: true,
            directions: 48,
            rejection_factor: 2.5,
            min_points: 18,
            min_arc_deg: 80.0,
            search_half_width_min_px: 4.0,
            search_half_width_fraction: 0.3,
            min_edge_step: 8.0,
            max_residual_px: 0.6,
            max_residual_per_radius: 0.02,
            passes: 1,
        }
    }
}

/// Largest radius a detector searches, in pixels: the response sweep's fixed-point sums
/// (`affinity`) hold a kernel of up to 1022 points, and the circle of radius 160 has about 900.
pub const MAX_RADIUS_PX: usize = 160;

/// Why a [`DetectorConfig`] is refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    /// The radii must satisfy 0 < r⁻ ≤ r⁺ ≤ track maximum ≤ [`MAX_RADIUS_PX`].
    #[error(
        "radius range {min}..={max} px with tracking up to {track_max} px: need 0 < min ≤ max ≤ track max ≤ {MAX_RADIUS_PX}"
    )]
    RadiusRange {
        /// r⁻ given.
        min: usize,
        /// r⁺ given.
        max: usize,
        /// Tracking maximum given.
        track_max: usize,
    },
    /// A threshold lies outside [0, 1].
    #[error("{name} = {value} must lie in [0, 1]")]
    Threshold {
        /// Which threshold.
        name: &'static str,
        /// The value given.
        value: f32,
    },
    /// A count that must be positive is zero.
    #[error("{0} must be at least 1")]
    ZeroCount(&'static str),
    /// A factor must be finite and positive.
    #[error("{name} = {value} must be finite and positive")]
    Factor {
        /// Which factor.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The least covered arc lies outside [0°, 360°].
    #[error("subpixel.min_arc_deg = {0} must lie in [0, 360]")]
    Arc(f64),
    /// A coordinate must be finite.
    #[error("{name} = {value} must be finite")]
    NotFinite {
        /// Which coordinate.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The pyramid is deeper than 7 levels, or r⁻ shrinks below 3 px on its first level.
    #[error(
        "{levels} pyramid levels with r⁻ = {radius_min} px: need at most 7 levels and r⁻ ≥ 6 px"
    )]
    PyramidTooDeep {
        /// Levels given.
        levels: u32,
        /// r⁻ given.
        radius_min: usize,
    },
    /// Fewer directions than contour points needed, or fewer than 8.
    #[error(
        "{directions} sub-pixel directions: need at least 8 and at least min_points = {min_points}"
    )]
    Directions {
        /// n_d given.
        directions: usize,
        /// min_points given.
        min_points: usize,
    },
}

impl DetectorConfig {
    /// What a candidate of the full-resolution image must reach.
    pub(crate) fn full_resolution_thresholds(&self) -> Thresholds {
        Thresholds {
            alpha_min: self.alpha_min,
            response_min: self.response_min,
        }
    }

    /// What a candidate inside the tracking window must reach.
    pub(crate) fn window_thresholds(&self) -> Thresholds {
        Thresholds {
            alpha_min: self.window.alpha_min,
            response_min: self.window.response_min,
        }
    }

    /// Checks the values against each other.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.radius_min_px == 0
            || self.radius_min_px > self.radius_max_px
            || self.radius_max_px > self.track_radius_max_px
            || self.track_radius_max_px > MAX_RADIUS_PX
        {
            return Err(ConfigError::RadiusRange {
                min: self.radius_min_px,
                max: self.radius_max_px,
                track_max: self.track_radius_max_px,
            });
        }
        for (name, value) in [
            ("alpha_min", self.alpha_min),
            ("alpha_min_coarse", self.alpha_min_coarse),
            ("window.alpha_min", self.window.alpha_min),
            ("response_min", self.response_min),
            ("response_clear", self.response_clear),
            ("response_min_coarse", self.response_min_coarse),
            ("window.response_min", self.window.response_min),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(ConfigError::Threshold { name, value });
            }
        }
        for (name, value) in [
            ("max_candidates", self.max_candidates),
            ("coarse_candidates", self.coarse_candidates),
            ("subpixel.passes", self.subpixel.passes),
        ] {
            if value == 0 {
                return Err(ConfigError::ZeroCount(name));
            }
        }
        let s = &self.subpixel;
        for (name, value) in [
            ("nms_radius_factor", self.nms_radius_factor),
            ("window.side_per_diameter", self.window.side_per_diameter),
            ("subpixel.rejection_factor", s.rejection_factor),
            (
                "subpixel.search_half_width_min_px",
                s.search_half_width_min_px,
            ),
            (
                "subpixel.search_half_width_fraction",
                s.search_half_width_fraction,
            ),
            ("subpixel.min_edge_step", f64::from(s.min_edge_step)),
            ("subpixel.max_residual_px", s.max_residual_px),
            (
                "subpixel.max_residual_per_radius",
                s.max_residual_per_radius,
            ),
            ("weak_max_residual_px", self.weak_max_residual_px),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::Factor { name, value });
            }
        }
        if self.pyramid_levels > 0 && (self.pyramid_levels >= 8 || self.radius_min_px >> 1 < 3) {
            return Err(ConfigError::PyramidTooDeep {
                levels: self.pyramid_levels,
                radius_min: self.radius_min_px,
            });
        }
        if s.directions < 8 || s.directions < s.min_points {
            return Err(ConfigError::Directions {
                directions: s.directions,
                min_points: s.min_points,
            });
        }
        if !(0.0..=360.0).contains(&s.min_arc_deg) {
            return Err(ConfigError::Arc(s.min_arc_deg));
        }
        if let Some(camera) = &self.camera {
            for (name, value) in [
                ("camera.focal_x_px", camera.focal_x_px),
                ("camera.focal_y_px", camera.focal_y_px),
            ] {
                if !(value.is_finite() && value > 0.0) {
                    return Err(ConfigError::Factor { name, value });
                }
            }
            for (name, value) in [
                ("camera.principal_x_px", camera.principal_x_px),
                ("camera.principal_y_px", camera.principal_y_px),
            ] {
                if !value.is_finite() {
                    return Err(ConfigError::NotFinite { name, value });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_the_paper() {
        let sut = DetectorConfig::default();
        assert_eq!(sut.validate(), Ok(()));
        assert_eq!((sut.radius_min_px, sut.radius_max_px), (10, 14));
        assert_eq!(sut.window.min_side_px, 38);
    }

    #[test]
    fn partial_toml_takes_defaults_and_unknown_keys_are_refused() {
        let sut: DetectorConfig =
            toml::from_str("radius_min_px = 8\n[subpixel]\ndirections = 32\n").unwrap();
        assert_eq!(sut.radius_min_px, 8);
        assert_eq!(sut.radius_max_px, 14);
        assert_eq!(sut.subpixel.directions, 32);
        assert_eq!(sut.subpixel.passes, 1);
        assert!(toml::from_str::<DetectorConfig>("radius_mn_px = 8\n").is_err());
        assert!(toml::from_str::<DetectorConfig>("[window]\nside = 3\n").is_err());
        let forced: DetectorConfig = toml::from_str("evaluation = \"portable\"\n").unwrap();
        assert_eq!(forced.evaluation, Some(Evaluation::Portable));
        // The camera is the cell's unless a `[camera]` table changes some of its keys.
        assert_eq!(sut.camera, Some(CameraIntrinsics::default()));
        let lens: DetectorConfig = toml::from_str("[camera]\nfocal_x_px = 1200.0\n").unwrap();
        let camera = lens.camera.unwrap();
        assert_eq!((camera.focal_x_px, camera.focal_y_px), (1200.0, 1550.0));
        assert!(toml::from_str::<DetectorConfig>("[camera]\nfocal = 1.0\n").is_err());
    }

    #[test]
    fn inconsistent_values_are_refused() {
        let bad = DetectorConfig {
            radius_min_px: 15,
            ..DetectorConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ConfigError::RadiusRange { .. })
        ));
        // Past the largest kernel the fixed-point sums hold, with a message that names it.
        let bad = DetectorConfig {
            track_radius_max_px: MAX_RADIUS_PX + 1,
            ..DetectorConfig::default()
        };
        let error = bad.validate().unwrap_err();
        assert!(matches!(error, ConfigError::RadiusRange { .. }));
        assert!(error.to_string().contains("≤ 160"), "{error}");
        let largest = DetectorConfig {
            track_radius_max_px: MAX_RADIUS_PX,
            ..DetectorConfig::default()
        };
        assert_eq!(largest.validate(), Ok(()));
        let bad = DetectorConfig {
            radius_min_px: 5,
            ..DetectorConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(ConfigError::PyramidTooDeep { .. })
        ));
        let bad = DetectorConfig {
            alpha_min: 1.5,
            ..DetectorConfig::default()
        };
        assert!(matches!(bad.validate(), Err(ConfigError::Threshold { .. })));
        let bad = DetectorConfig {
            response_clear: -0.1,
            ..DetectorConfig::default()
        };
        assert!(matches!(bad.validate(), Err(ConfigError::Threshold { .. })));
        let bad = DetectorConfig {
            nms_radius_factor: f64::NAN,
            ..DetectorConfig::default()
        };
        assert!(matches!(bad.validate(), Err(ConfigError::Factor { .. })));
        let bad = DetectorConfig {
            weak_max_residual_px: 0.0,
            ..DetectorConfig::default()
        };
        assert!(matches!(bad.validate(), Err(ConfigError::Factor { .. })));
        let bad = DetectorConfig {
            subpixel: SubpixelConfig {
                min_arc_deg: 400.0,
                ..SubpixelConfig::default()
            },
            ..DetectorConfig::default()
        };
        assert_eq!(bad.validate(), Err(ConfigError::Arc(400.0)));
        for (focal_x_px, principal_y_px, named) in [
            (0.0, 183.5, "camera.focal_x_px"),
            (1550.0, f64::INFINITY, "camera.principal_y_px"),
        ] {
            let bad = DetectorConfig {
                camera: Some(CameraIntrinsics {
                    focal_x_px,
                    principal_y_px,
                    ..CameraIntrinsics::default()
                }),
                ..DetectorConfig::default()
            };
            let error = bad.validate().unwrap_err();
            assert!(error.to_string().contains(named), "{error}");
        }
    }
}
