//! Sawyer-style UDP interface: the project's own protobuf messages (`proto/sawyer.proto`,
//! package `hrc.sawyer.v1`), one [`Datagram`] per UDP datagram.
//!
//! Intera itself speaks ROS; these messages mirror Intera's `JointCommand`, `JointState` and
//! `RobotAssemblyState` with Intera's semantics (see `docs/sawyer-udp.md`). The generated prost
//! types are re-exported here; [`decode_datagram`] adds the validation a receiver needs
//! (size limit, joint names and array lengths, finite values, known enum values).

pub mod fuzz;

#[allow(missing_docs, clippy::all, clippy::pedantic)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/hrc.sawyer.v1.rs"));
}

pub use generated::*;

use prost::Message as _;

/// The compiled descriptor set of every `.proto` in the crate (for MCAP schemas and Foxglove).
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/descriptors.bin"));

/// Fully qualified name of the envelope message, for capture schemas.
pub const DATAGRAM_MESSAGE_NAME: &str = "hrc.sawyer.v1.Datagram";

/// Largest datagram accepted: the UDP payload of one unfragmented 1500-byte Ethernet frame.
pub const MAX_DATAGRAM_LEN: usize = 1472;
/// Number of arm joints.
pub const JOINT_COUNT: usize = 7;
/// Intera's arm joint names, in kinematic order.
pub const JOINT_NAMES: [&str; JOINT_COUNT] = [
    "right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6",
];
/// Default command timeout (s): after it without a command the robot holds position.
pub const DEFAULT_COMMAND_TIMEOUT_S: f64 = 0.2;
/// Largest command timeout (s); larger requested values are clamped by the receiver.
pub const MAX_COMMAND_TIMEOUT_S: f64 = 1.0;
/// Default joint-state publish rate (Hz).
pub const DEFAULT_PUBLISH_RATE_HZ: u32 = 100;
/// Highest joint-state publish rate (Hz).
pub const MAX_PUBLISH_RATE_HZ: u32 = 800;
/// Default position-mode speed ratio.
pub const DEFAULT_SPEED_RATIO: f64 = 0.3;
/// Joint position limits (rad), lower, from the URDF (degrees −174.8, −218.3, −174.3, −174.4,
/// −170.5, −170.5, −270.0).
pub const POSITION_LOWER_RAD: [f64; JOINT_COUNT] = [
    -3.050_835_532_486_088,
    -3.810_053_757_103_621,
    -3.042_108_886_226_117,
    -3.043_854_215_478_111,
    -2.975_786_374_650_332,
    -2.975_786_374_650_332,
    -4.712_388_980_384_69,
];
/// Joint position limits (rad), upper (degrees 174.8, 130.3, 174.3, 174.4, 170.5, 170.5, 270.0).
pub const POSITION_UPPER_RAD: [f64; JOINT_COUNT] = [
    3.050_835_532_486_088,
    2.274_164_015_348_611_6,
    3.042_108_886_226_117,
    3.043_854_215_478_111,
    2.975_786_374_650_332,
    2.975_786_374_650_332,
    4.712_388_980_384_69,
];
/// Joint velocity limits (rad/s).
pub const VELOCITY_LIMIT_RAD_S: [f64; JOINT_COUNT] =
    [1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545];
/// Joint effort limits (N·m).
pub const EFFORT_LIMIT_NM: [f64; JOINT_COUNT] = [80.0, 80.0, 40.0, 40.0, 9.0, 9.0, 9.0];

/// Why a Sawyer datagram was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SawyerError {
    /// Larger than [`MAX_DATAGRAM_LEN`].
    #[error("datagram of {actual} bytes exceeds {max}")]
    Oversized {
        /// Limit.
        max: usize,
        /// Received.
        actual: usize,
    },
    /// Not a valid protobuf encoding of `Datagram`.
    #[error("protobuf: {0}")]
    Protobuf(String),
    /// The caller's buffer cannot hold the encoding.
    #[error("output buffer too small: need {needed} bytes, have {available}")]
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// The `oneof body` is empty.
    #[error("datagram has no body")]
    MissingBody,
    /// The sender timestamp is missing.
    #[error("datagram has no sender timestamp")]
    MissingTimestamp,
    /// More than 7 joint names.
    #[error("{0} joints, at most 7")]
    TooManyJoints(usize),
    /// A joint name that is not `right_j0`..`right_j6`.
    #[error("unknown joint name {0:?}")]
    UnknownJointName(String),
    /// A joint named twice.
    #[error("joint {0:?} named twice")]
    DuplicateJointName(String),
    /// A non-empty array whose length differs from `names`.
    #[error("{field} has {values} entries for {names} names")]
    LengthMismatch {
        /// Array field.
        field: &'static str,
        /// Number of names.
        names: usize,
        /// Number of values.
        values: usize,
    },
    /// An array the mode needs is empty (or there are no names).
    #[error("{mode:?} command needs {field}")]
    MissingField {
        /// The command's mode.
        mode: Mode,
        /// The missing array.
        field: &'static str,
    },
    /// NaN or infinity.
    #[error("{field}[{index}] is not finite")]
    NonFinite {
        /// Field.
        field: &'static str,
        /// Index in the array (0 for scalars).
        index: usize,
    },
    /// A value outside its documented range.
    #[error("{field} = {value} out of range")]
    OutOfRange {
        /// Field.
        field: &'static str,
        /// Value received.
        value: f64,
    },
    /// A mode value outside 1..=4 (0 = unspecified included).
    #[error("unknown or unspecified mode {0}")]
    UnknownMode(i32),
    /// An e-stop button value outside 0..=3.
    #[error("unknown e-stop button state {0}")]
    UnknownEstopButton(i32),
    /// An e-stop source value outside 0..=4.
    #[error("unknown e-stop source {0}")]
    UnknownEstopSource(i32),
}

/// Decodes and validates one datagram.
pub fn decode_datagram(bytes: &[u8]) -> Result<Datagram, SawyerError> {
    if bytes.len() > MAX_DATAGRAM_LEN {
        return Err(SawyerError::Oversized {
            max: MAX_DATAGRAM_LEN,
            actual: bytes.len(),
        });
    }
    let datagram = Datagram::decode(bytes).map_err(|e| SawyerError::Protobuf(e.to_string()))?;
    validate(&datagram)?;
    Ok(datagram)
}

/// Validates, then encodes into `buf`; returns the bytes written.
pub fn encode_datagram(datagram: &Datagram, buf: &mut [u8]) -> Result<usize, SawyerError> {
    validate(datagram)?;
    let needed = datagram.encoded_len();
    if needed > MAX_DATAGRAM_LEN {
        return Err(SawyerError::Oversized {
            max: MAX_DATAGRAM_LEN,
            actual: needed,
        });
    }
    let available = buf.len();
    let mut out: &mut [u8] = buf;
    datagram
        .encode(&mut out)
        .map_err(|_| SawyerError::BufferTooSmall { needed, available })?;
    Ok(needed)
}

/// Validates, then encodes into a fresh vector.
pub fn encode_datagram_to_vec(datagram: &Datagram) -> Result<Vec<u8>, SawyerError> {
    let mut buf = vec![0u8; datagram.encoded_len()];
    let n = encode_datagram(datagram, &mut buf)?;
    buf.truncate(n);
    Ok(buf)
}

/// Checks everything a receiver relies on. Called by [`decode_datagram`] and
/// [`encode_datagram`].
pub fn validate(datagram: &Datagram) -> Result<(), SawyerError> {
    if datagram.sent.is_none() {
        return Err(SawyerError::MissingTimestamp);
    }
    use datagram::Body;
    match datagram.body.as_ref().ok_or(SawyerError::MissingBody)? {
        Body::JointCommand(c) => validate_command(c),
        Body::JointState(s) => {
            check_names(&s.names)?;
            for (field, values) in [
                ("position", &s.position),
                ("velocity", &s.velocity),
                ("effort", &s.effort),
            ] {
                check_array(field, &s.names, values)?;
            }
            Ok(())
        }
        Body::RobotState(r) => {
            EstopButton::try_from(r.estop_button)
                .map_err(|_| SawyerError::UnknownEstopButton(r.estop_button))?;
            EstopSource::try_from(r.estop_source)
                .map_err(|_| SawyerError::UnknownEstopSource(r.estop_source))?;
            Ok(())
        }
        Body::Enable(_) | Body::Disable(_) | Body::Reset(_) | Body::Stop(_) => Ok(()),
        Body::SetCommandTimeout(t) => {
            finite("timeout_s", 0, t.timeout_s)?;
            if t.timeout_s < 0.0 {
                return Err(SawyerError::OutOfRange {
                    field: "timeout_s",
                    value: t.timeout_s,
                });
            }
            Ok(())
        }
        Body::SetPublishRate(r) => {
            if r.rate_hz == 0 || r.rate_hz > MAX_PUBLISH_RATE_HZ {
                return Err(SawyerError::OutOfRange {
                    field: "rate_hz",
                    value: f64::from(r.rate_hz),
                });
            }
            Ok(())
        }
        Body::SetSpeedRatio(r) => {
            finite("ratio", 0, r.ratio)?;
            if !(0.0..=1.0).contains(&r.ratio) {
                return Err(SawyerError::OutOfRange {
                    field: "ratio",
                    value: r.ratio,
                });
            }
            Ok(())
        }
    }
}

fn validate_command(c: &JointCommand) -> Result<(), SawyerError> {
    let mode = match Mode::try_from(c.mode) {
        Ok(Mode::Unspecified) | Err(_) => return Err(SawyerError::UnknownMode(c.mode)),
        Ok(m) => m,
    };
    check_names(&c.names)?;
    let arrays = [
        ("position", &c.position),
        ("velocity", &c.velocity),
        ("acceleration", &c.acceleration),
        ("effort", &c.effort),
    ];
    for (field, values) in arrays {
        check_array(field, &c.names, values)?;
    }
    let required: &[(&'static str, &Vec<f64>)] = match mode {
        Mode::Position => &[("position", &c.position)],
        Mode::Velocity => &[("velocity", &c.velocity)],
        Mode::Torque => &[("effort", &c.effort)],
        _ => &[
            ("position", &c.position),
            ("velocity", &c.velocity),
            ("acceleration", &c.acceleration),
        ],
    };
    if c.names.is_empty() {
        return Err(SawyerError::MissingField {
            mode,
            field: "names",
        });
    }
    for (field, values) in required {
        if values.is_empty() {
            return Err(SawyerError::MissingField { mode, field });
        }
    }
    Ok(())
}

fn check_names(names: &[String]) -> Result<(), SawyerError> {
    if names.len() > JOINT_COUNT {
        return Err(SawyerError::TooManyJoints(names.len()));
    }
    let mut seen = [false; JOINT_COUNT];
    for name in names {
        let index = JOINT_NAMES
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| SawyerError::UnknownJointName(name.chars().take(64).collect()))?;
        match seen.get_mut(index) {
            Some(s) if !*s => *s = true,
            _ => return Err(SawyerError::DuplicateJointName(name.clone())),
        }
    }
    Ok(())
}

fn check_array(field: &'static str, names: &[String], values: &[f64]) -> Result<(), SawyerError> {
    if !values.is_empty() && values.len() != names.len() {
        return Err(SawyerError::LengthMismatch {
            field,
            names: names.len(),
            values: values.len(),
        });
    }
    for (index, v) in values.iter().enumerate() {
        finite(field, index, *v)?;
    }
    Ok(())
}

fn finite(field: &'static str, index: usize, v: f64) -> Result<(), SawyerError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SawyerError::NonFinite { field, index })
    }
}

/// The seven arm joint names as owned strings, in order (for building messages).
pub fn arm_joint_names() -> Vec<String> {
    JOINT_NAMES.iter().map(|n| (*n).to_owned()).collect()
}

impl JointCommand {
    /// A command for all seven joints in `mode`; `values` go to the array the mode needs
    /// (position, velocity or effort; trajectory mode fills position only — set the rest).
    pub fn for_arm(mode: Mode, values: [f64; JOINT_COUNT]) -> Self {
        let mut c = Self {
            mode: mode as i32,
            names: arm_joint_names(),
            ..Default::default()
        };
        match mode {
            Mode::Velocity => c.velocity = values.to_vec(),
            Mode::Torque => c.effort = values.to_vec(),
            _ => c.position = values.to_vec(),
        }
        c
    }

    /// The `values` of array `field` reordered to `right_j0..right_j6`, when every joint is
    /// named and the array is full.
    pub fn ordered(names: &[String], values: &[f64]) -> Option<[f64; JOINT_COUNT]> {
        if names.len() != JOINT_COUNT || values.len() != JOINT_COUNT {
            return None;
        }
        let mut out = [0.0; JOINT_COUNT];
        let mut filled = [false; JOINT_COUNT];
        for (name, v) in names.iter().zip(values) {
            let i = JOINT_NAMES.iter().position(|n| n == name)?;
            *out.get_mut(i)? = *v;
            *filled.get_mut(i)? = true;
        }
        filled.iter().all(|f| *f).then_some(out)
    }
}
