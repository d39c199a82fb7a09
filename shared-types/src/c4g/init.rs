//! The 1200-byte init packet the C4G sends once, at sequence 10, and the PC sends back.

use super::{
    EncodeError, FIELDS_PER_AXIS, FIELDS_PER_HEADER, INIT_PACKET_LEN, MAX_ARMS, MAX_AXES_PER_ARM,
    MAX_OPEN_AXES, get_f32, get_i32, put_f32, put_i32,
};

/// Per-arm array of `i32` (four arms × ten axes).
type ArmInts = [[i32; MAX_AXES_PER_ARM]; MAX_ARMS];
/// Per-arm array of `f32` (four arms × ten axes).
type ArmFloats = [[f32; MAX_AXES_PER_ARM]; MAX_ARMS];

/// Open-axis map value of an axis that is not open (the library also accepts −1).
pub const NOT_OPEN: i32 = 0xFF;

/// Software version of the C4G system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SoftwareVersion {
    /// Major number.
    pub major: i32,
    /// Minor number.
    pub minor: i32,
    /// Build number.
    pub build: i32,
}

/// The init packet: what the C4G tells the PC about its open axes.
///
/// Wire order (all fields 4 bytes, little-endian): `seq`, fields per header (3), fields per axis
/// (9), open axes; 4 × 10 `i32` axis modes; 3 `i32` header field types; 9 `i32` axis field
/// types; `i32` sample time (ms); 4 × 10 `i32` open-axis maps; 4 × 10 `f32` calibration
/// constants; 4 × 10 `f32` current limits; `i32` major, minor, build; 4 × 10 `f32` kinematic
/// influence coefficients; 4 × 10 `f32` transmission ratios; 4 × 10 `f32` following-error
/// thresholds. Arrays are indexed `[arm − 1][axis − 1]`.
///
/// The PC sends the packet back unchanged but for the sequence number, so decoding keeps every
/// field as received (codes and NaNs included) and encoding reproduces the bytes exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitPacket {
    /// Sequence number ([`super::INIT_SEQUENCE`] from the C4G).
    pub seq: i32,
    /// Axes in open mode over all arms, at most [`MAX_OPEN_AXES`].
    pub open_axes: usize,
    /// Mode code of each axis of each arm (−1 where not open; see [`super::AxisMode`]).
    pub axis_modes: ArmInts,
    /// Type codes of the three header fields.
    pub header_field_types: [i32; 3],
    /// Type codes of the nine axis-record fields.
    pub axis_field_types: [i32; 9],
    /// Cycle time, milliseconds.
    pub sample_time_ms: i32,
    /// Open index (position in the cyclic packet, 0-based) of each axis, or [`NOT_OPEN`] / −1.
    pub open_axis_maps: ArmInts,
    /// Calibration constant of each axis: the motor position at joint zero, gear rotations.
    pub calibration_constants_rev: ArmFloats,
    /// Current limit of each axis, ampere.
    pub current_limits_a: ArmFloats,
    /// Software version of the C4G.
    pub software_version: SoftwareVersion,
    /// Kinematic influence coefficients (wrist coupling); for an arm, index 3 is k₅₄ (axis 4 on
    /// axis 5), index 4 is k₆₄ and index 5 is k₆₅.
    pub kinematic_influence: ArmFloats,
    /// Transmission ratio of each axis: gear rotations per joint revolution (per metre for a
    /// linear axis).
    pub transmission_ratios: ArmFloats,
    /// Largest allowed |actual − target| position of each axis, gear rotations.
    pub following_error_thresholds_rev: ArmFloats,
}

/// Why bytes are not a valid init packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum InitDecodeError {
    /// The packet is not 1200 bytes long.
    #[error("C4G init packet: expected {INIT_PACKET_LEN} bytes, got {got}")]
    WrongLength {
        /// Bytes received.
        got: usize,
    },
    /// The header is announced with a field count other than this layout's 3.
    #[error("C4G init packet: {got} fields per header, this layout has {FIELDS_PER_HEADER}")]
    FieldsPerHeader {
        /// Count received.
        got: i32,
    },
    /// Axis records are announced with a field count other than this layout's 9.
    #[error("C4G init packet: {got} fields per axis, this layout has {FIELDS_PER_AXIS}")]
    FieldsPerAxis {
        /// Count received.
        got: i32,
    },
    /// The number of open axes is negative or above 20.
    #[error("C4G init packet: {got} open axes, expected 0 to {MAX_OPEN_AXES}")]
    OpenAxes {
        /// Count received.
        got: i32,
    },
    /// An axis maps to an open index outside the packet.
    #[error(
        "C4G init packet: arm {arm} axis {axis} maps to open index {index}, outside 0..{open_axes}"
    )]
    MapOutOfRange {
        /// Arm number, 1-based.
        arm: usize,
        /// Axis number, 1-based.
        axis: usize,
        /// Open index received.
        index: i32,
        /// Open axes announced.
        open_axes: usize,
    },
    /// Two axes map to the same open index.
    #[error("C4G init packet: open index {index} is mapped twice (again by arm {arm} axis {axis})")]
    MapDuplicate {
        /// Arm number of the second axis, 1-based.
        arm: usize,
        /// Axis number of the second axis, 1-based.
        axis: usize,
        /// The open index.
        index: i32,
    },
}

/// Byte offsets of the init packet's fields.
mod offset {
    use super::{MAX_ARMS, MAX_AXES_PER_ARM};
    const ARM_ARRAY: usize = 4 * MAX_ARMS * MAX_AXES_PER_ARM;
    pub const SEQ: usize = 0;
    pub const FIELDS_PER_HEADER: usize = 4;
    pub const FIELDS_PER_AXIS: usize = 8;
    pub const OPEN_AXES: usize = 12;
    pub const AXIS_MODES: usize = 16;
    pub const HEADER_FIELD_TYPES: usize = AXIS_MODES + ARM_ARRAY;
    pub const AXIS_FIELD_TYPES: usize = HEADER_FIELD_TYPES + 3 * 4;
    pub const SAMPLE_TIME: usize = AXIS_FIELD_TYPES + 9 * 4;
    pub const OPEN_AXIS_MAPS: usize = SAMPLE_TIME + 4;
    pub const CALIBRATION: usize = OPEN_AXIS_MAPS + ARM_ARRAY;
    pub const CURRENT_LIMITS: usize = CALIBRATION + ARM_ARRAY;
    pub const VERSION: usize = CURRENT_LIMITS + ARM_ARRAY;
    pub const KINEMATIC_INFLUENCE: usize = VERSION + 3 * 4;
    pub const TRANSMISSION: usize = KINEMATIC_INFLUENCE + ARM_ARRAY;
    pub const FOLLOWING_ERROR: usize = TRANSMISSION + ARM_ARRAY;
    pub const END: usize = FOLLOWING_ERROR + ARM_ARRAY;
}

const _: () = assert!(offset::END == INIT_PACKET_LEN);

impl InitPacket {
    /// A packet with nothing open: modes and maps −1, every coefficient NaN, as the library
    /// initialises its copy before the C4G's arrives.
    pub fn empty() -> Self {
        Self {
            seq: 0,
            open_axes: 0,
            axis_modes: [[-1; MAX_AXES_PER_ARM]; MAX_ARMS],
            header_field_types: [0; 3],
            axis_field_types: [0; 9],
            sample_time_ms: 0,
            open_axis_maps: [[-1; MAX_AXES_PER_ARM]; MAX_ARMS],
            calibration_constants_rev: [[f32::NAN; MAX_AXES_PER_ARM]; MAX_ARMS],
            current_limits_a: [[f32::NAN; MAX_AXES_PER_ARM]; MAX_ARMS],
            software_version: SoftwareVersion::default(),
            kinematic_influence: [[f32::NAN; MAX_AXES_PER_ARM]; MAX_ARMS],
            transmission_ratios: [[f32::NAN; MAX_AXES_PER_ARM]; MAX_ARMS],
            following_error_thresholds_rev: [[f32::NAN; MAX_AXES_PER_ARM]; MAX_ARMS],
        }
    }

    /// Open index (0-based position in the cyclic packet) of an axis of an arm, both 1-based;
    /// `None` if the axis is not open or the numbers are out of range.
    pub fn open_index(&self, arm: usize, axis: usize) -> Option<usize> {
        let entry = *self
            .open_axis_maps
            .get(arm.checked_sub(1)?)?
            .get(axis.checked_sub(1)?)?;
        usize::try_from(entry)
            .ok()
            .filter(|&index| index < self.open_axes)
    }

    /// Writes the 1200 bytes at the start of `buf`; returns the bytes written.
    pub fn encode_into(&self, buf: &mut [u8]) -> Result<usize, EncodeError> {
        let Some(out) = buf.get_mut(..INIT_PACKET_LEN) else {
            return Err(EncodeError::BufferTooSmall {
                packet: "init packet",
                needed: INIT_PACKET_LEN,
                got: buf.len(),
            });
        };
        put_i32(out, offset::SEQ, self.seq);
        put_i32(out, offset::FIELDS_PER_HEADER, FIELDS_PER_HEADER);
        put_i32(out, offset::FIELDS_PER_AXIS, FIELDS_PER_AXIS);
        // `open_axes` above 20 only comes from a caller's mistake; the wire field is an i32.
        put_i32(
            out,
            offset::OPEN_AXES,
            i32::try_from(self.open_axes).unwrap_or(i32::MAX),
        );
        put_arm_ints(out, offset::AXIS_MODES, &self.axis_modes);
        for (k, value) in self.header_field_types.iter().enumerate() {
            put_i32(out, offset::HEADER_FIELD_TYPES + 4 * k, *value);
        }
        for (k, value) in self.axis_field_types.iter().enumerate() {
            put_i32(out, offset::AXIS_FIELD_TYPES + 4 * k, *value);
        }
        put_i32(out, offset::SAMPLE_TIME, self.sample_time_ms);
        put_arm_ints(out, offset::OPEN_AXIS_MAPS, &self.open_axis_maps);
        put_arm_floats(out, offset::CALIBRATION, &self.calibration_constants_rev);
        put_arm_floats(out, offset::CURRENT_LIMITS, &self.current_limits_a);
        put_i32(out, offset::VERSION, self.software_version.major);
        put_i32(out, offset::VERSION + 4, self.software_version.minor);
        put_i32(out, offset::VERSION + 8, self.software_version.build);
        put_arm_floats(out, offset::KINEMATIC_INFLUENCE, &self.kinematic_influence);
        put_arm_floats(out, offset::TRANSMISSION, &self.transmission_ratios);
        put_arm_floats(
            out,
            offset::FOLLOWING_ERROR,
            &self.following_error_thresholds_rev,
        );
        Ok(INIT_PACKET_LEN)
    }

    /// Reads an init packet, checking its length, the announced layout (3 header fields, 9 axis
    /// fields), the number of open axes and that the open-axis maps are in range and distinct.
    pub fn decode(bytes: &[u8]) -> Result<Self, InitDecodeError> {
        if bytes.len() != INIT_PACKET_LEN {
            return Err(InitDecodeError::WrongLength { got: bytes.len() });
        }
        let fields_per_header = get_i32(bytes, offset::FIELDS_PER_HEADER);
        if fields_per_header != FIELDS_PER_HEADER {
            return Err(InitDecodeError::FieldsPerHeader {
                got: fields_per_header,
            });
        }
        let fields_per_axis = get_i32(bytes, offset::FIELDS_PER_AXIS);
        if fields_per_axis != FIELDS_PER_AXIS {
            return Err(InitDecodeError::FieldsPerAxis {
                got: fields_per_axis,
            });
        }
        let open_axes_field = get_i32(bytes, offset::OPEN_AXES);
        let open_axes = usize::try_from(open_axes_field)
            .ok()
            .filter(|&n| n <= MAX_OPEN_AXES)
            .ok_or(InitDecodeError::OpenAxes {
                got: open_axes_field,
            })?;
        let packet = Self {
            seq: get_i32(bytes, offset::SEQ),
            open_axes,
            axis_modes: get_arm_ints(bytes, offset::AXIS_MODES),
            header_field_types: std::array::from_fn(|k| {
                get_i32(bytes, offset::HEADER_FIELD_TYPES + 4 * k)
            }),
            axis_field_types: std::array::from_fn(|k| {
                get_i32(bytes, offset::AXIS_FIELD_TYPES + 4 * k)
            }),
            sample_time_ms: get_i32(bytes, offset::SAMPLE_TIME),
            open_axis_maps: get_arm_ints(bytes, offset::OPEN_AXIS_MAPS),
            calibration_constants_rev: get_arm_floats(bytes, offset::CALIBRATION),
            current_limits_a: get_arm_floats(bytes, offset::CURRENT_LIMITS),
            software_version: SoftwareVersion {
                major: get_i32(bytes, offset::VERSION),
                minor: get_i32(bytes, offset::VERSION + 4),
                build: get_i32(bytes, offset::VERSION + 8),
            },
            kinematic_influence: get_arm_floats(bytes, offset::KINEMATIC_INFLUENCE),
            transmission_ratios: get_arm_floats(bytes, offset::TRANSMISSION),
            following_error_thresholds_rev: get_arm_floats(bytes, offset::FOLLOWING_ERROR),
        };
        packet.check_maps()?;
        Ok(packet)
    }

    fn check_maps(&self) -> Result<(), InitDecodeError> {
        let mut used = 0_u32;
        for (arm_index, map) in self.open_axis_maps.iter().enumerate() {
            for (axis_index, &entry) in map.iter().enumerate() {
                let (arm, axis) = (arm_index + 1, axis_index + 1);
                if entry == NOT_OPEN || entry == -1 {
                    continue;
                }
                let index = usize::try_from(entry)
                    .ok()
                    .filter(|&index| index < self.open_axes)
                    .ok_or(InitDecodeError::MapOutOfRange {
                        arm,
                        axis,
                        index: entry,
                        open_axes: self.open_axes,
                    })?;
                if used & (1 << index) != 0 {
                    return Err(InitDecodeError::MapDuplicate {
                        arm,
                        axis,
                        index: entry,
                    });
                }
                used |= 1 << index;
            }
        }
        Ok(())
    }
}

fn put_arm_ints(out: &mut [u8], start: usize, values: &ArmInts) {
    for (k, value) in values.iter().flatten().enumerate() {
        put_i32(out, start + 4 * k, *value);
    }
}

fn put_arm_floats(out: &mut [u8], start: usize, values: &ArmFloats) {
    for (k, value) in values.iter().flatten().enumerate() {
        put_f32(out, start + 4 * k, *value);
    }
}

fn get_arm_ints(bytes: &[u8], start: usize) -> ArmInts {
    std::array::from_fn(|arm| {
        std::array::from_fn(|axis| get_i32(bytes, start + 4 * (arm * MAX_AXES_PER_ARM + axis)))
    })
}

fn get_arm_floats(bytes: &[u8], start: usize) -> ArmFloats {
    std::array::from_fn(|arm| {
        std::array::from_fn(|axis| get_f32(bytes, start + 4 * (arm * MAX_AXES_PER_ARM + axis)))
    })
}
