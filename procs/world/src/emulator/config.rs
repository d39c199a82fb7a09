//! The emulated C4G's settings: the deadline policy, the transmission it announces, and the
//! init packet built from them.

use shared_types::c4g::{
    AxisMode, CellTransmission, INIT_SEQUENCE, InitPacket, MAX_ARMS, MAX_AXES_PER_ARM, NOT_OPEN,
    SoftwareVersion,
};
use shared_types::kinematics::{AXES, TRACK_INDEX};
use std::f64::consts::TAU;
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// What happens when a cyclic packet gets no valid reply before the next cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeadlinePolicy {
    /// Drive-off at the first miss, like the real C4G.
    Strict,
    /// Up to this many consecutive misses hold the last target; one more drives off. For PCs on
    /// stock kernels, where a 2 ms loop occasionally wakes late.
    Tolerate {
        /// Consecutive misses tolerated.
        consecutive: u32,
    },
}

impl fmt::Display for DeadlinePolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Strict => write!(f, "strict"),
            Self::Tolerate { consecutive } => write!(f, "tolerate:{consecutive}"),
        }
    }
}

/// A deadline policy could not be read from text.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("C4G deadline policy `{text}`: expected `strict` or `tolerate:N` with N a whole number")]
pub struct ParsePolicyError {
    /// The text given.
    pub text: String,
}

impl FromStr for DeadlinePolicy {
    type Err = ParsePolicyError;
    /// `strict` or `tolerate:N`.
    fn from_str(text: &str) -> Result<Self, ParsePolicyError> {
        let bad = || ParsePolicyError {
            text: text.to_owned(),
        };
        match text.split_once(':') {
            None if text == "strict" => Ok(Self::Strict),
            Some(("tolerate", n)) => n
                .parse()
                .map(|consecutive| Self::Tolerate { consecutive })
                .map_err(|_| bad()),
            _ => Err(bad()),
        }
    }
}

/// The emulated C4G's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Missed-deadline policy; default [`DeadlinePolicy::Strict`].
    pub policy: DeadlinePolicy,
    /// Cycle time (ms) announced in the init packet; default 2.
    pub cycle_ms: u32,
    /// Transmission of the seven axes. Default: ratios of the order of a Smart-Six's gearboxes
    /// (gear rotations per joint revolution, per metre for the track), non-zero calibration
    /// constants and a small wrist coupling, so a PC that forgets any conversion is caught.
    pub transmission: CellTransmission,
    /// Following-error thresholds in joint units (rad, track m); default 0.05 rad on the
    /// joints, 0.02 m on the track. Sent in the init packet in gear rotations.
    pub following_error_threshold: [f64; AXES],
    /// Cycle of the cyclic exchange at which each axis enters mode 4; default axis i at cycle i,
    /// so axes switch one by one as on a real C4G.
    pub mode4_entry_cycles: [u32; AXES],
    /// Relative margin on the velocity and acceleration limits of a target, for the rounding of
    /// `f32` motor units; default 0.01.
    pub limit_margin: f64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            policy: DeadlinePolicy::Strict,
            cycle_ms: 2,
            transmission: CellTransmission {
                transmission_ratio: [147.0, 153.0, 141.0, 81.0, 80.0, 50.0, 200.0],
                calibration_rev: [12.5, -3.25, 7.0, 0.5, -1.25, 2.0, 4.0],
                k54: -0.0125,
                k64: 0.01,
                k65: -0.02,
            },
            following_error_threshold: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.02],
            mode4_entry_cycles: [0, 1, 2, 3, 4, 5, 6],
            limit_margin: 0.01,
        }
    }
}

/// Why an emulator could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EmulatorCreateError {
    /// The cycle time is zero.
    #[error("C4G emulator: cycle time must be at least 1 ms")]
    Cycle,
    /// A transmission ratio, calibration constant or coupling is unusable.
    #[error("C4G emulator: {0}")]
    Transmission(#[from] shared_types::c4g::TransmissionError),
    /// A following-error threshold is not positive and finite.
    #[error("C4G emulator: axis {axis} following-error threshold {value} must be positive")]
    Threshold {
        /// Axis number (1–7).
        axis: usize,
        /// The value given.
        value: f64,
    },
    /// The limit margin is negative or not finite.
    #[error("C4G emulator: limit margin {0} must be finite and not negative")]
    Margin(f64),
    /// The packet layout cannot carry the cell's seven axes.
    #[error("C4G emulator: {0}")]
    Layout(#[from] shared_types::c4g::TooManyAxesError),
}

/// The init packet of the cell: seven axes of arm 1 open, in mode 4 when open, 2 ms cycle.
pub(super) fn build_init_packet(config: &EmulatorConfig) -> InitPacket {
    let mut init = InitPacket::empty();
    init.seq = INIT_SEQUENCE;
    init.axis_modes = [[-1; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.open_axis_maps = [[NOT_OPEN; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.calibration_constants_rev = [[0.0; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.current_limits_a = [[0.0; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.kinematic_influence = [[0.0; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.transmission_ratios = [[0.0; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.following_error_thresholds_rev = [[0.0; MAX_AXES_PER_ARM]; MAX_ARMS];
    init.header_field_types = [1, 2, 3];
    init.axis_field_types = [1, 2, 3, 4, 5, 6, 7, 8, 9];
    init.sample_time_ms = i32::try_from(config.cycle_ms).unwrap_or(i32::MAX);
    init.software_version = SoftwareVersion {
        major: 1,
        minor: 0,
        build: 0,
    };
    config.transmission.store_in(&mut init);
    let t = &config.transmission;
    for i in 0..AXES {
        init.axis_modes[0][i] = AxisMode::AbsolutePosition.code();
        // Current limits of a Smart-Six's drives, of the order of 10 A; informative only.
        init.current_limits_a[0][i] = 10.0;
        let per_unit = if i == TRACK_INDEX {
            t.transmission_ratio[i]
        } else {
            t.transmission_ratio[i] / TAU
        };
        init.following_error_thresholds_rev[0][i] =
            (config.following_error_threshold[i] * per_unit.abs()) as f32;
    }
    init
}
