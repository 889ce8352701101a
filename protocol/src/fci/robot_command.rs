//! `RobotCommand`, the UDP datagram the client sends in answer to each state (spec §2.7):
//! 370 B in v5/v6, 371 B from v7 on (adds `torque_command_finished`).

use super::Version;
use super::codec::{FastReader, Precision, Reader, Writer, ensure_room};
use super::errors::FciError;

const F64: Precision = Precision::F64;

/// Motion generator half of a RobotCommand (all zeros when no generator runs).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MotionGeneratorCommand {
    /// Commanded joint positions, rad.
    pub q_c: [f64; 7],
    /// Commanded joint velocities, rad/s.
    pub dq_c: [f64; 7],
    /// Commanded end effector pose, column-major 4×4.
    #[serde(rename = "O_T_EE_c")]
    pub o_t_ee_c: [f64; 16],
    /// Commanded end effector twist.
    #[serde(rename = "O_dP_EE_c")]
    pub o_dp_ee_c: [f64; 6],
    /// Commanded elbow.
    pub elbow_c: [f64; 2],
    /// Whether `elbow_c` is valid.
    pub valid_elbow: bool,
    /// Set (and repeated) to end the motion.
    pub motion_generation_finished: bool,
}

/// Controller half of a RobotCommand.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ControllerCommand {
    /// Desired torques, Nm, added to the robot's gravity and friction compensation.
    #[serde(rename = "tau_J_d")]
    pub tau_j_d: [f64; 7],
    /// v7+: set (and repeated) to end a torque-only motion; `false` in v5/v6.
    pub torque_command_finished: bool,
}

/// One command datagram.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct RobotCommand {
    /// Id of the state this command answers.
    pub message_id: u64,
    /// Motion generator part.
    pub motion: MotionGeneratorCommand,
    /// Controller part.
    pub control: ControllerCommand,
}

/// v5/v6 RobotCommand size.
pub const COMMAND_SIZE_V5: usize = 370;
/// v7+ RobotCommand size.
pub const COMMAND_SIZE_V7: usize = 371;
/// The larger of the two, for send buffers.
pub const COMMAND_MAX_SIZE: usize = COMMAND_SIZE_V7;

impl RobotCommand {
    /// Encoded size in `version`: 370 (v5, v6) or 371 (v7+).
    pub const fn size(version: Version) -> usize {
        if version.has_torque_command_finished() {
            COMMAND_SIZE_V7
        } else {
            COMMAND_SIZE_V5
        }
    }

    /// Decodes one datagram of `version` (exact size; floats finite; bools 0/1).
    pub fn decode(version: Version, bytes: &[u8]) -> Result<Self, FciError> {
        let expected = Self::size(version);
        if bytes.len() != expected {
            return Err(FciError::WrongSize {
                what: "RobotCommand",
                expected,
                actual: bytes.len(),
            });
        }
        if let Some(c) = Self::decode_fast(version, bytes) {
            return Ok(c);
        }
        Self::decode_checked(version, bytes)
    }

    /// Infallible read of a correctly sized datagram; `None` if any field is invalid.
    #[inline(always)]
    fn decode_fast(version: Version, bytes: &[u8]) -> Option<Self> {
        let mut r = FastReader::new(bytes);
        let message_id = r.u64();
        let motion = MotionGeneratorCommand {
            q_c: r.floats(F64),
            dq_c: r.floats(F64),
            o_t_ee_c: r.floats(F64),
            o_dp_ee_c: r.floats(F64),
            elbow_c: r.floats(F64),
            valid_elbow: r.bool(),
            motion_generation_finished: r.bool(),
        };
        let tau_j_d = r.floats(F64);
        let torque_command_finished = version.has_torque_command_finished() && r.bool();
        if r.bad {
            return None;
        }
        Some(Self {
            message_id,
            motion,
            control: ControllerCommand {
                tau_j_d,
                torque_command_finished,
            },
        })
    }

    /// Checked read that names the invalid field.
    #[cold]
    #[inline(never)]
    fn decode_checked(version: Version, bytes: &[u8]) -> Result<Self, FciError> {
        let mut r = Reader::new(bytes, "RobotCommand");
        let message_id = r.u64()?;
        let motion = MotionGeneratorCommand {
            q_c: r.floats(F64, "q_c")?,
            dq_c: r.floats(F64, "dq_c")?,
            o_t_ee_c: r.floats(F64, "O_T_EE_c")?,
            o_dp_ee_c: r.floats(F64, "O_dP_EE_c")?,
            elbow_c: r.floats(F64, "elbow_c")?,
            valid_elbow: r.bool("valid_elbow")?,
            motion_generation_finished: r.bool("motion_generation_finished")?,
        };
        let tau_j_d = r.floats(F64, "tau_J_d")?;
        let torque_command_finished = if version.has_torque_command_finished() {
            r.bool("torque_command_finished")?
        } else {
            false
        };
        Ok(Self {
            message_id,
            motion,
            control: ControllerCommand {
                tau_j_d,
                torque_command_finished,
            },
        })
    }

    /// Encodes into `buf` for `version`; returns the datagram size (370 or 371).
    ///
    /// `torque_command_finished = true` cannot be sent in v5/v6 and is
    /// [`FciError::FieldNotInVersion`]; a non-finite float is [`FciError::NonFinite`].
    pub fn encode(&self, version: Version, buf: &mut [u8]) -> Result<usize, FciError> {
        let size = Self::size(version);
        ensure_room(buf, size)?;
        let mut w = Writer::new(buf);
        w.u64(self.message_id)?;
        let m = &self.motion;
        w.floats(&m.q_c, F64, "q_c")?;
        w.floats(&m.dq_c, F64, "dq_c")?;
        w.floats(&m.o_t_ee_c, F64, "O_T_EE_c")?;
        w.floats(&m.o_dp_ee_c, F64, "O_dP_EE_c")?;
        w.floats(&m.elbow_c, F64, "elbow_c")?;
        w.bool(m.valid_elbow)?;
        w.bool(m.motion_generation_finished)?;
        w.floats(&self.control.tau_j_d, F64, "tau_J_d")?;
        if version.has_torque_command_finished() {
            w.bool(self.control.torque_command_finished)?;
        } else if self.control.torque_command_finished {
            return Err(FciError::FieldNotInVersion {
                field: "torque_command_finished",
                version: version.as_u16(),
            });
        }
        Ok(size)
    }

    /// Encodes into a fixed buffer of the largest size; returns the bytes used.
    pub fn encode_into(
        &self,
        version: Version,
        buf: &mut [u8; COMMAND_MAX_SIZE],
    ) -> Result<usize, FciError> {
        self.encode(version, buf)
    }

    /// Encodes into a new `Vec` (convenience for tests and tools).
    pub fn to_vec(&self, version: Version) -> Result<Vec<u8>, FciError> {
        let mut out = vec![0u8; Self::size(version)];
        self.encode(version, &mut out)?;
        Ok(out)
    }

    /// A torque command answering state `message_id`.
    pub fn torques(message_id: u64, tau_j_d: [f64; 7]) -> Self {
        Self {
            message_id,
            motion: MotionGeneratorCommand::default(),
            control: ControllerCommand {
                tau_j_d,
                torque_command_finished: false,
            },
        }
    }
}
