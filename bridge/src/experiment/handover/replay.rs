//! `bridge replay` of a handover capture: re-runs paper A's [`HandoverController`] offline on
//! the inputs `/handover/cycle` recorded (dt, q, q̇, the hand angles and IMU age as given to
//! the controller, the gripper feedback) and checks its outputs bit for bit.
//!
//! [`HandoverController::step`] is deterministic, so any difference means the capture was
//! altered, the controller code changed since the run, or cycles are missing. Compared per
//! cycle in which the controller ran: the torque `τ`, the reference `q*`, the pose error `e`,
//! `‖σ‖`, `ρ̂`, the error norms, the DNN weight norms and the gripper sequence. The torque
//! actually sent is the supervisor's (rate-limited, or damping after a stop) and is not compared.

use anyhow::{Context, Result, bail};
use controllers::handover::{HandoverController, HandoverParams};
use prost::Message;

use super::record::controller_input;
use crate::bitcompare::{Comparer, ReplayReport, read_capture};
use crate::capture::pb;

/// The `/handover/cycle` topic.
pub const HANDOVER_CYCLE_TOPIC: &str = "/handover/cycle";

/// Whether `bytes` is an MCAP capture with handover cycles.
pub fn is_handover_capture(bytes: &[u8]) -> bool {
    let Ok(stream) = mcap::MessageStream::new(bytes) else {
        return false;
    };
    stream
        .take_while(Result::is_ok)
        .flatten()
        .any(|m| m.channel.topic == HANDOVER_CYCLE_TOPIC)
}

/// Replays the handover capture in `bytes`; the parameters come from its RunInfo.
pub fn replay_handover_bytes(bytes: &[u8]) -> Result<ReplayReport> {
    let mut info = None;
    let mut cycles = Vec::new();
    // A file cut short still holds its completed chunks: those are replayed (`cut_short`).
    let cut_short = read_capture(bytes, |topic, data| {
        match topic {
            "/run_info" => {
                info = Some(pb::RunInfo::decode(data).context("decoding RunInfo")?);
            }
            HANDOVER_CYCLE_TOPIC => {
                cycles.push(pb::HandoverCycle::decode(data).context("decoding a HandoverCycle")?)
            }
            _ => {}
        }
        Ok(())
    })?;
    let Some(info) = info else {
        bail!("the capture has no /run_info record");
    };
    let config = crate::config::parse(&info.config_path, &info.config_toml)
        .context("parsing the configuration recorded in the capture's RunInfo")?;
    let Some(params) = config.handover() else {
        bail!("the recorded configuration has no [controller.handover]");
    };
    if cycles.is_empty() {
        bail!(
            "the capture has no {HANDOVER_CYCLE_TOPIC} records (was the \"cycles\" channel enabled?)"
        );
    }
    let mut report = replay_handover_cycles(params, &cycles)?;
    report.cut_short = cut_short;
    Ok(report)
}

/// Re-runs a controller with `params` on `cycles` (in order) and compares.
pub fn replay_handover_cycles(
    params: &HandoverParams,
    cycles: &[pb::HandoverCycle],
) -> Result<ReplayReport> {
    let mut controller = HandoverController::new(params.clone());
    let mut report = ReplayReport::default();
    let mut prev = None;
    for c in cycles {
        report.cycles += 1;
        if let Some(p) = prev
            && c.cycle > p + 1
        {
            report.missing_cycles += c.cycle - p - 1;
        }
        prev = Some(c.cycle);
        if !c.controller_ran {
            continue;
        }
        let out = controller.step(&controller_input(c)?);
        report.compared += 1;
        let d = &out.diagnostics;
        let mut cmp = Comparer {
            report: &mut report,
            cycle: c.cycle,
            differs: false,
        };
        cmp.slice("tau_controller", &c.tau_controller, out.tau.as_slice());
        cmp.slice("q_ref", &c.q_ref, d.q_ref.as_slice());
        cmp.slice("pose_error", &c.pose_error, d.pose_error.as_slice());
        cmp.slice("weight_norms", &c.weight_norms, &d.weight_norms);
        for (name, r, p) in [
            ("sigma_norm", c.sigma_norm, d.sigma_norm),
            ("rho_hat", c.rho_hat, d.rho_hat),
            (
                "position_error_norm",
                c.position_error_norm,
                d.position_error_norm,
            ),
            (
                "orientation_error_norm",
                c.orientation_error_norm,
                d.orientation_error_norm,
            ),
            ("joint_error_norm", c.joint_error_norm, d.joint_error_norm),
            (
                "gripper_seq",
                f64::from(c.gripper_seq),
                f64::from(out.gripper_seq),
            ),
        ] {
            cmp.value(|| name.to_owned(), r, p);
        }
        if cmp.differs {
            report.mismatched_cycles += 1;
        }
    }
    Ok(report)
}
