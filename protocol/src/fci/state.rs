//! `RobotState`, the UDP datagram the robot sends every millisecond (spec §2.6).
//!
//! One version-independent struct (all floats stored as f64) decoded from and encoded to:
//! - v5–v9: 2373 B, every float f64, no accelerometers;
//! - v10: 1377 B, every float f32, plus `accelerometer_top` / `accelerometer_bottom`.

use super::Version;
use super::codec::{FastReader, FastWriter, Precision, Reader, Writer, all_finite, ensure_room};
use super::errors::FciError;
use super::modes::{ControllerMode, ERROR_COUNT, Errors, MotionGeneratorMode, RobotMode};

/// Robot state datagram in a version-independent form. Field names follow libfranka's
/// `RobotState` (JSON uses libfranka's exact spelling, e.g. `O_T_EE`). Matrices are
/// column-major 4×4 or 3×3.
///
/// Defaults for fields a version lacks: decoding v5–v9 gives zero accelerometers;
/// encoding to v5–v9 drops them.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct RobotState {
    /// Robot tick in ms (libfranka `RobotState.time`); strictly increasing.
    pub message_id: u64,
    /// Measured end effector pose in the base frame.
    #[serde(rename = "O_T_EE")]
    pub o_t_ee: [f64; 16],
    /// Last desired end effector pose.
    #[serde(rename = "O_T_EE_d")]
    pub o_t_ee_d: [f64; 16],
    /// Flange to end effector.
    #[serde(rename = "F_T_EE")]
    pub f_t_ee: [f64; 16],
    /// End effector to stiffness frame.
    #[serde(rename = "EE_T_K")]
    pub ee_t_k: [f64; 16],
    /// Flange to nominal end effector.
    #[serde(rename = "F_T_NE")]
    pub f_t_ne: [f64; 16],
    /// Nominal end effector to end effector.
    #[serde(rename = "NE_T_EE")]
    pub ne_t_ee: [f64; 16],
    /// End effector mass, kg.
    pub m_ee: f64,
    /// End effector inertia, kg m².
    #[serde(rename = "I_ee")]
    pub i_ee: [f64; 9],
    /// End effector centre of mass in the flange frame, m.
    #[serde(rename = "F_x_Cee")]
    pub f_x_cee: [f64; 3],
    /// External load mass, kg.
    pub m_load: f64,
    /// External load inertia, kg m².
    #[serde(rename = "I_load")]
    pub i_load: [f64; 9],
    /// External load centre of mass, m.
    #[serde(rename = "F_x_Cload")]
    pub f_x_cload: [f64; 3],
    /// Elbow configuration.
    pub elbow: [f64; 2],
    /// Desired elbow configuration.
    pub elbow_d: [f64; 2],
    /// Measured link-side joint torques, Nm.
    #[serde(rename = "tau_J")]
    pub tau_j: [f64; 7],
    /// Desired torques (echo of the last commanded `tau_J_d`), Nm.
    #[serde(rename = "tau_J_d")]
    pub tau_j_d: [f64; 7],
    /// Derivative of measured torques, Nm/s.
    #[serde(rename = "dtau_J")]
    pub dtau_j: [f64; 7],
    /// Measured joint positions, rad.
    pub q: [f64; 7],
    /// Desired joint positions, rad.
    pub q_d: [f64; 7],
    /// Measured joint velocities, rad/s.
    pub dq: [f64; 7],
    /// Desired joint velocities, rad/s.
    pub dq_d: [f64; 7],
    /// Desired joint accelerations, rad/s².
    pub ddq_d: [f64; 7],
    /// Joint contact flags (0/1 as floats).
    pub joint_contact: [f64; 7],
    /// Cartesian contact flags.
    pub cartesian_contact: [f64; 6],
    /// Joint collision flags.
    pub joint_collision: [f64; 7],
    /// Cartesian collision flags.
    pub cartesian_collision: [f64; 6],
    /// Filtered external torque estimate, Nm.
    pub tau_ext_hat_filtered: [f64; 7],
    /// External wrench in the base frame.
    #[serde(rename = "O_F_ext_hat_K")]
    pub o_f_ext_hat_k: [f64; 6],
    /// External wrench in the stiffness frame.
    #[serde(rename = "K_F_ext_hat_K")]
    pub k_f_ext_hat_k: [f64; 6],
    /// Desired end effector twist.
    #[serde(rename = "O_dP_EE_d")]
    pub o_dp_ee_d: [f64; 6],
    /// Base acceleration; the robot reports (0, 0, −9.81).
    #[serde(rename = "O_ddP_O")]
    pub o_ddp_o: [f64; 3],
    /// Commanded elbow.
    pub elbow_c: [f64; 2],
    /// Commanded elbow velocity.
    pub delbow_c: [f64; 2],
    /// Commanded elbow acceleration.
    pub ddelbow_c: [f64; 2],
    /// Commanded end effector pose.
    #[serde(rename = "O_T_EE_c")]
    pub o_t_ee_c: [f64; 16],
    /// Commanded end effector twist.
    #[serde(rename = "O_dP_EE_c")]
    pub o_dp_ee_c: [f64; 6],
    /// Commanded end effector acceleration.
    #[serde(rename = "O_ddP_EE_c")]
    pub o_ddp_ee_c: [f64; 6],
    /// Motor positions, rad.
    pub theta: [f64; 7],
    /// Motor velocities, rad/s.
    pub dtheta: [f64; 7],
    /// v10 only: six 3-axis accelerometer readings (top); zeros when decoded from v5–v9.
    pub accelerometer_top: [[f64; 3]; 6],
    /// v10 only: six 3-axis accelerometer readings (bottom); zeros when decoded from v5–v9.
    pub accelerometer_bottom: [[f64; 3]; 6],
    /// Running motion generator.
    pub motion_generator_mode: MotionGeneratorMode,
    /// Running controller.
    pub controller_mode: ControllerMode,
    /// Current errors.
    pub errors: Errors,
    /// Errors that aborted the last motion (libfranka `last_motion_errors`).
    pub reflex_reason: Errors,
    /// Robot mode.
    pub robot_mode: RobotMode,
    /// Fraction of the last 100 commands received (0 when idle).
    pub control_command_success_rate: f64,
}

/// v5–v9 RobotState size.
pub const STATE_SIZE_V5: usize = 2373;
/// v10 RobotState size.
pub const STATE_SIZE_V10: usize = 1377;
/// The larger of the two, for receive buffers.
pub const STATE_MAX_SIZE: usize = STATE_SIZE_V5;

fn precision(version: Version) -> Precision {
    if version.has_float_state() {
        Precision::F32
    } else {
        Precision::F64
    }
}

impl RobotState {
    /// Encoded size in `version`: 2373 (v5–v9) or 1377 (v10).
    pub const fn size(version: Version) -> usize {
        if version.has_float_state() {
            STATE_SIZE_V10
        } else {
            STATE_SIZE_V5
        }
    }

    /// Decodes one datagram of `version`. Any size other than [`RobotState::size`],
    /// a NaN/infinite float, a bool byte other than 0/1 or an out-of-range mode is an error.
    #[inline]
    pub fn decode(version: Version, bytes: &[u8]) -> Result<Self, FciError> {
        let mut out = Self::default();
        out.decode_into(version, bytes)?;
        Ok(out)
    }

    /// Decodes one datagram of `version` into `self`, in place (no copy of the ~2.5 kB
    /// struct; the 1 kHz loop can reuse one `RobotState`). Same checks as
    /// [`RobotState::decode`]; on error `self` holds unspecified (but valid) values.
    pub fn decode_into(&mut self, version: Version, bytes: &[u8]) -> Result<(), FciError> {
        let expected = Self::size(version);
        if bytes.len() != expected {
            return Err(FciError::WrongSize {
                what: "RobotState",
                expected,
                actual: bytes.len(),
            });
        }
        // Fast path without per-field error plumbing; on any invalid field, the checked
        // decoder runs again to name the field in the error.
        let ok = match precision(version) {
            Precision::F64 => Self::decode_fast_into::<false>(version, bytes, self),
            Precision::F32 => Self::decode_fast_into::<true>(version, bytes, self),
        };
        if ok {
            return Ok(());
        }
        *self = Self::decode_with(version, bytes, precision(version))?;
        Ok(())
    }

    #[cold]
    #[inline(never)]
    fn decode_with(version: Version, bytes: &[u8], p: Precision) -> Result<Self, FciError> {
        let mut r = Reader::new(bytes, "RobotState");
        let message_id = r.u64()?;
        let o_t_ee = r.floats(p, "O_T_EE")?;
        let o_t_ee_d = r.floats(p, "O_T_EE_d")?;
        let f_t_ee = r.floats(p, "F_T_EE")?;
        let ee_t_k = r.floats(p, "EE_T_K")?;
        let f_t_ne = r.floats(p, "F_T_NE")?;
        let ne_t_ee = r.floats(p, "NE_T_EE")?;
        let [m_ee] = r.floats(p, "m_ee")?;
        let i_ee = r.floats(p, "I_ee")?;
        let f_x_cee = r.floats(p, "F_x_Cee")?;
        let [m_load] = r.floats(p, "m_load")?;
        let i_load = r.floats(p, "I_load")?;
        let f_x_cload = r.floats(p, "F_x_Cload")?;
        let elbow = r.floats(p, "elbow")?;
        let elbow_d = r.floats(p, "elbow_d")?;
        let tau_j = r.floats(p, "tau_J")?;
        let tau_j_d = r.floats(p, "tau_J_d")?;
        let dtau_j = r.floats(p, "dtau_J")?;
        let q = r.floats(p, "q")?;
        let q_d = r.floats(p, "q_d")?;
        let dq = r.floats(p, "dq")?;
        let dq_d = r.floats(p, "dq_d")?;
        let ddq_d = r.floats(p, "ddq_d")?;
        let joint_contact = r.floats(p, "joint_contact")?;
        let cartesian_contact = r.floats(p, "cartesian_contact")?;
        let joint_collision = r.floats(p, "joint_collision")?;
        let cartesian_collision = r.floats(p, "cartesian_collision")?;
        let tau_ext_hat_filtered = r.floats(p, "tau_ext_hat_filtered")?;
        let o_f_ext_hat_k = r.floats(p, "O_F_ext_hat_K")?;
        let k_f_ext_hat_k = r.floats(p, "K_F_ext_hat_K")?;
        let o_dp_ee_d = r.floats(p, "O_dP_EE_d")?;
        let o_ddp_o = r.floats(p, "O_ddP_O")?;
        let elbow_c = r.floats(p, "elbow_c")?;
        let delbow_c = r.floats(p, "delbow_c")?;
        let ddelbow_c = r.floats(p, "ddelbow_c")?;
        let o_t_ee_c = r.floats(p, "O_T_EE_c")?;
        let o_dp_ee_c = r.floats(p, "O_dP_EE_c")?;
        let o_ddp_ee_c = r.floats(p, "O_ddP_EE_c")?;
        let theta = r.floats(p, "theta")?;
        let dtheta = r.floats(p, "dtheta")?;
        let mut accelerometer_top = [[0.0; 3]; 6];
        let mut accelerometer_bottom = [[0.0; 3]; 6];
        if version.has_float_state() {
            for a in &mut accelerometer_top {
                *a = r.floats(p, "accelerometer_top")?;
            }
            for a in &mut accelerometer_bottom {
                *a = r.floats(p, "accelerometer_bottom")?;
            }
        }
        let motion_generator_mode = MotionGeneratorMode::from_code(version, r.u8()?)?;
        let controller_mode = ControllerMode::from_code(r.u8()?)?;
        let errors = Errors::from_array(&r.bools::<ERROR_COUNT>("errors")?);
        let reflex_reason = Errors::from_array(&r.bools::<ERROR_COUNT>("reflex_reason")?);
        let robot_mode = RobotMode::from_code(r.u8()?)?;
        let [control_command_success_rate] = r.floats(p, "control_command_success_rate")?;
        Ok(Self {
            message_id,
            o_t_ee,
            o_t_ee_d,
            f_t_ee,
            ee_t_k,
            f_t_ne,
            ne_t_ee,
            m_ee,
            i_ee,
            f_x_cee,
            m_load,
            i_load,
            f_x_cload,
            elbow,
            elbow_d,
            tau_j,
            tau_j_d,
            dtau_j,
            q,
            q_d,
            dq,
            dq_d,
            ddq_d,
            joint_contact,
            cartesian_contact,
            joint_collision,
            cartesian_collision,
            tau_ext_hat_filtered,
            o_f_ext_hat_k,
            k_f_ext_hat_k,
            o_dp_ee_d,
            o_ddp_o,
            elbow_c,
            delbow_c,
            ddelbow_c,
            o_t_ee_c,
            o_dp_ee_c,
            o_ddp_ee_c,
            theta,
            dtheta,
            accelerometer_top,
            accelerometer_bottom,
            motion_generator_mode,
            controller_mode,
            errors,
            reflex_reason,
            robot_mode,
            control_command_success_rate,
        })
    }

    /// Infallible in-place read of a correctly sized datagram; `false` if any field is invalid
    /// (then `out` holds partial data and the checked decoder reports the error).
    #[inline(always)]
    fn decode_fast_into<const F32: bool>(version: Version, bytes: &[u8], out: &mut Self) -> bool {
        // Every float sits in one block after message_id, plus the success rate at the end.
        let (float_end, last) = if F32 { (1288, 1373) } else { (2280, 2365) };
        let floats_ok = bytes.get(8..float_end).is_some_and(all_finite::<F32>)
            && bytes.get(last..).is_some_and(all_finite::<F32>);
        if !floats_ok {
            return false;
        }
        let mut r = FastReader::new(bytes);
        out.message_id = r.u64();
        r.fill_raw::<F32>(&mut out.o_t_ee);
        r.fill_raw::<F32>(&mut out.o_t_ee_d);
        r.fill_raw::<F32>(&mut out.f_t_ee);
        r.fill_raw::<F32>(&mut out.ee_t_k);
        r.fill_raw::<F32>(&mut out.f_t_ne);
        r.fill_raw::<F32>(&mut out.ne_t_ee);
        r.fill_raw::<F32>(core::slice::from_mut(&mut out.m_ee));
        r.fill_raw::<F32>(&mut out.i_ee);
        r.fill_raw::<F32>(&mut out.f_x_cee);
        r.fill_raw::<F32>(core::slice::from_mut(&mut out.m_load));
        r.fill_raw::<F32>(&mut out.i_load);
        r.fill_raw::<F32>(&mut out.f_x_cload);
        r.fill_raw::<F32>(&mut out.elbow);
        r.fill_raw::<F32>(&mut out.elbow_d);
        r.fill_raw::<F32>(&mut out.tau_j);
        r.fill_raw::<F32>(&mut out.tau_j_d);
        r.fill_raw::<F32>(&mut out.dtau_j);
        r.fill_raw::<F32>(&mut out.q);
        r.fill_raw::<F32>(&mut out.q_d);
        r.fill_raw::<F32>(&mut out.dq);
        r.fill_raw::<F32>(&mut out.dq_d);
        r.fill_raw::<F32>(&mut out.ddq_d);
        r.fill_raw::<F32>(&mut out.joint_contact);
        r.fill_raw::<F32>(&mut out.cartesian_contact);
        r.fill_raw::<F32>(&mut out.joint_collision);
        r.fill_raw::<F32>(&mut out.cartesian_collision);
        r.fill_raw::<F32>(&mut out.tau_ext_hat_filtered);
        r.fill_raw::<F32>(&mut out.o_f_ext_hat_k);
        r.fill_raw::<F32>(&mut out.k_f_ext_hat_k);
        r.fill_raw::<F32>(&mut out.o_dp_ee_d);
        r.fill_raw::<F32>(&mut out.o_ddp_o);
        r.fill_raw::<F32>(&mut out.elbow_c);
        r.fill_raw::<F32>(&mut out.delbow_c);
        r.fill_raw::<F32>(&mut out.ddelbow_c);
        r.fill_raw::<F32>(&mut out.o_t_ee_c);
        r.fill_raw::<F32>(&mut out.o_dp_ee_c);
        r.fill_raw::<F32>(&mut out.o_ddp_ee_c);
        r.fill_raw::<F32>(&mut out.theta);
        r.fill_raw::<F32>(&mut out.dtheta);
        if version.has_float_state() {
            for a in &mut out.accelerometer_top {
                r.fill_raw::<F32>(a);
            }
            for a in &mut out.accelerometer_bottom {
                r.fill_raw::<F32>(a);
            }
        } else {
            out.accelerometer_top = [[0.0; 3]; 6];
            out.accelerometer_bottom = [[0.0; 3]; 6];
        }
        let modes = (
            MotionGeneratorMode::from_code(version, r.u8()),
            ControllerMode::from_code(r.u8()),
        );
        out.errors = Errors::from_bits(r.bool_bits::<ERROR_COUNT>());
        out.reflex_reason = Errors::from_bits(r.bool_bits::<ERROR_COUNT>());
        let robot_mode = RobotMode::from_code(r.u8());
        r.fill_raw::<F32>(core::slice::from_mut(&mut out.control_command_success_rate));
        match (modes, robot_mode) {
            ((Ok(mg), Ok(cm)), Ok(rm)) if !r.bad => {
                out.motion_generator_mode = mg;
                out.controller_mode = cm;
                out.robot_mode = rm;
                true
            }
            _ => false,
        }
    }

    /// Encodes into `buf` for `version`; returns the datagram size.
    ///
    /// v10 narrows every float to f32 (round to nearest); a finite value beyond f32's range
    /// is [`FciError::NotRepresentable`]. v5–v9 drop the accelerometers. A non-finite float
    /// is [`FciError::NonFinite`]; `MotionGeneratorMode::None` before v7 is
    /// [`FciError::FieldNotInVersion`].
    pub fn encode(&self, version: Version, buf: &mut [u8]) -> Result<usize, FciError> {
        let size = Self::size(version);
        ensure_room(buf, size)?;
        let ok = match precision(version) {
            Precision::F64 => self.encode_fast(version, buf, Precision::F64),
            Precision::F32 => self.encode_fast(version, buf, Precision::F32),
        };
        if !ok {
            // Re-run the checked encoder to report which field is invalid.
            self.encode_with(version, buf, precision(version))?;
        }
        Ok(size)
    }

    /// Encodes into a new `Vec` (convenience for tests and tools).
    pub fn to_vec(&self, version: Version) -> Result<Vec<u8>, FciError> {
        let mut out = vec![0u8; Self::size(version)];
        self.encode(version, &mut out)?;
        Ok(out)
    }

    #[cold]
    #[inline(never)]
    fn encode_with(&self, version: Version, buf: &mut [u8], p: Precision) -> Result<(), FciError> {
        let mut w = Writer::new(buf);
        w.u64(self.message_id)?;
        w.floats(&self.o_t_ee, p, "O_T_EE")?;
        w.floats(&self.o_t_ee_d, p, "O_T_EE_d")?;
        w.floats(&self.f_t_ee, p, "F_T_EE")?;
        w.floats(&self.ee_t_k, p, "EE_T_K")?;
        w.floats(&self.f_t_ne, p, "F_T_NE")?;
        w.floats(&self.ne_t_ee, p, "NE_T_EE")?;
        w.floats(&[self.m_ee], p, "m_ee")?;
        w.floats(&self.i_ee, p, "I_ee")?;
        w.floats(&self.f_x_cee, p, "F_x_Cee")?;
        w.floats(&[self.m_load], p, "m_load")?;
        w.floats(&self.i_load, p, "I_load")?;
        w.floats(&self.f_x_cload, p, "F_x_Cload")?;
        w.floats(&self.elbow, p, "elbow")?;
        w.floats(&self.elbow_d, p, "elbow_d")?;
        w.floats(&self.tau_j, p, "tau_J")?;
        w.floats(&self.tau_j_d, p, "tau_J_d")?;
        w.floats(&self.dtau_j, p, "dtau_J")?;
        w.floats(&self.q, p, "q")?;
        w.floats(&self.q_d, p, "q_d")?;
        w.floats(&self.dq, p, "dq")?;
        w.floats(&self.dq_d, p, "dq_d")?;
        w.floats(&self.ddq_d, p, "ddq_d")?;
        w.floats(&self.joint_contact, p, "joint_contact")?;
        w.floats(&self.cartesian_contact, p, "cartesian_contact")?;
        w.floats(&self.joint_collision, p, "joint_collision")?;
        w.floats(&self.cartesian_collision, p, "cartesian_collision")?;
        w.floats(&self.tau_ext_hat_filtered, p, "tau_ext_hat_filtered")?;
        w.floats(&self.o_f_ext_hat_k, p, "O_F_ext_hat_K")?;
        w.floats(&self.k_f_ext_hat_k, p, "K_F_ext_hat_K")?;
        w.floats(&self.o_dp_ee_d, p, "O_dP_EE_d")?;
        w.floats(&self.o_ddp_o, p, "O_ddP_O")?;
        w.floats(&self.elbow_c, p, "elbow_c")?;
        w.floats(&self.delbow_c, p, "delbow_c")?;
        w.floats(&self.ddelbow_c, p, "ddelbow_c")?;
        w.floats(&self.o_t_ee_c, p, "O_T_EE_c")?;
        w.floats(&self.o_dp_ee_c, p, "O_dP_EE_c")?;
        w.floats(&self.o_ddp_ee_c, p, "O_ddP_EE_c")?;
        w.floats(&self.theta, p, "theta")?;
        w.floats(&self.dtheta, p, "dtheta")?;
        if version.has_float_state() {
            for a in &self.accelerometer_top {
                w.floats(a, p, "accelerometer_top")?;
            }
            for a in &self.accelerometer_bottom {
                w.floats(a, p, "accelerometer_bottom")?;
            }
        }
        let mg = self
            .motion_generator_mode
            .code(version)
            .ok_or(FciError::FieldNotInVersion {
                field: "motion_generator_mode = None",
                version: version.as_u16(),
            })?;
        w.u8(mg)?;
        w.u8(self.controller_mode.code())?;
        w.bools(&self.errors.to_array())?;
        w.bools(&self.reflex_reason.to_array())?;
        w.u8(self.robot_mode.code())?;
        w.floats(
            &[self.control_command_success_rate],
            p,
            "control_command_success_rate",
        )?;
        debug_assert_eq!(w.position(), Self::size(version));
        Ok(())
    }

    #[inline(always)]
    fn encode_fast(&self, version: Version, buf: &mut [u8], p: Precision) -> bool {
        let mut w = FastWriter::new(buf);
        w.u64(self.message_id);
        w.floats(&self.o_t_ee, p);
        w.floats(&self.o_t_ee_d, p);
        w.floats(&self.f_t_ee, p);
        w.floats(&self.ee_t_k, p);
        w.floats(&self.f_t_ne, p);
        w.floats(&self.ne_t_ee, p);
        w.floats(&[self.m_ee], p);
        w.floats(&self.i_ee, p);
        w.floats(&self.f_x_cee, p);
        w.floats(&[self.m_load], p);
        w.floats(&self.i_load, p);
        w.floats(&self.f_x_cload, p);
        w.floats(&self.elbow, p);
        w.floats(&self.elbow_d, p);
        w.floats(&self.tau_j, p);
        w.floats(&self.tau_j_d, p);
        w.floats(&self.dtau_j, p);
        w.floats(&self.q, p);
        w.floats(&self.q_d, p);
        w.floats(&self.dq, p);
        w.floats(&self.dq_d, p);
        w.floats(&self.ddq_d, p);
        w.floats(&self.joint_contact, p);
        w.floats(&self.cartesian_contact, p);
        w.floats(&self.joint_collision, p);
        w.floats(&self.cartesian_collision, p);
        w.floats(&self.tau_ext_hat_filtered, p);
        w.floats(&self.o_f_ext_hat_k, p);
        w.floats(&self.k_f_ext_hat_k, p);
        w.floats(&self.o_dp_ee_d, p);
        w.floats(&self.o_ddp_o, p);
        w.floats(&self.elbow_c, p);
        w.floats(&self.delbow_c, p);
        w.floats(&self.ddelbow_c, p);
        w.floats(&self.o_t_ee_c, p);
        w.floats(&self.o_dp_ee_c, p);
        w.floats(&self.o_ddp_ee_c, p);
        w.floats(&self.theta, p);
        w.floats(&self.dtheta, p);
        if version.has_float_state() {
            for a in &self.accelerometer_top {
                w.floats(a, p);
            }
            for a in &self.accelerometer_bottom {
                w.floats(a, p);
            }
        }
        let Some(mg) = self.motion_generator_mode.code(version) else {
            return false;
        };
        w.u8(mg);
        w.u8(self.controller_mode.code());
        w.bool_bits::<ERROR_COUNT>(self.errors.bits());
        w.bool_bits::<ERROR_COUNT>(self.reflex_reason.bits());
        w.u8(self.robot_mode.code());
        w.floats(&[self.control_command_success_rate], p);
        !w.bad
    }
}
