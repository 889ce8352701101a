//! The capture thread of the handover run: drains the RT thread's log ring into the MCAP file —
//! per-cycle state, hand orientation, controller diagnostics and command (`/handover/cycle`),
//! RT timing (`/timing`, periodically) and safety events (`/safety`, always: stops, and the
//! start and end of every IMU hold), and for Foxglove's 3D panel the end effector's measured
//! and reference poses (`/panda/ee_pose`, `/panda/ee_reference`, forward kinematics of `q` and
//! of `q*`) with the `/tf` transform `panda_link0` → `panda_ee`, every [`POSE_EVERY_CYCLES`].

use std::time::Duration;

use anyhow::Result;
use controllers::handover::{GripperRequest, GripperResult, Phase};

use super::handover_cycle::{FRANKA_PERIOD_NS, HandoverRecord};
use super::record::{RecorderOptions, RecorderReport, loop_timing, pose_messages, safety_event};
use crate::capture::{Capture, foxglove, pb, wall_time};
use crate::config::CaptureChannel;
use crate::rt::{LoopStats, RingReader};
use crate::safety::FrankaMode;

/// The `action` of a Franka stop in `SafetyEvent`.
pub const FRANKA_STOP_ACTION: &str = "joint_damping_then_finish";

fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Reach => "reach",
        Phase::Grasp => "grasp",
        Phase::Place => "place",
        Phase::Release => "release",
    }
}

fn mode_name(m: &FrankaMode) -> &'static str {
    match m {
        FrankaMode::Running => "running",
        FrankaMode::Damping { .. } => "damping",
        FrankaMode::Finished { .. } => "finished",
    }
}

fn gripper_result_name(r: GripperResult) -> &'static str {
    match r {
        GripperResult::Pending => "pending",
        GripperResult::Success => "success",
        GripperResult::Failure => "failure",
    }
}

/// The Foxglove poses (`/panda/ee_pose`, `/panda/ee_reference`, `/tf`) are written every this
/// many robot cycles (100 Hz: enough for a 3D view, a tenth of the per-cycle volume).
pub const POSE_EVERY_CYCLES: u64 = 10;

/// The protobuf record of one cycle.
pub fn cycle_message(r: &HandoverRecord) -> pb::HandoverCycle {
    let out = r.output.as_ref();
    let d = out.map(|o| &o.diagnostics);
    let v = |x: &[f64]| x.to_vec();
    let n = r.hand.count.min(r.hand.mtws.len());
    pb::HandoverCycle {
        monotonic_ns: r.now_ns,
        cycle: r.cycle,
        message_id: r.robot.message_id,
        state_gap: r.state_gap,
        interval_ns: r.interval_ns,
        compute_ns: r.compute_ns,
        dt: r.dt,
        q: v(&r.robot.q),
        dq: v(&r.robot.dq),
        tau_j: v(&r.robot.tau_j),
        tau_j_d: v(&r.robot.tau_j_d),
        robot_mode: u32::from(r.robot.robot_mode),
        robot_errors: r.robot.errors,
        imu_seq: r.hand_seq,
        imu_age_ns: r.imu_age_ns,
        imu_age_s: r.imu_age_s,
        imu_hold: r.imu_hold,
        imu_euler: v(&r.hand.hand.euler_rad),
        mtws: r
            .hand
            .mtws
            .iter()
            .take(n)
            .map(|m| pb::MtwOrientation {
                device_id: m.device_id,
                frame: m.frame,
                age_ns: r.now_ns.saturating_sub(m.t_ns),
                quaternion: v(&m.quaternion),
                euler_rad: v(&m.euler_rad),
                hand: m.device_id == r.hand.hand.device_id,
            })
            .collect(),
        gripper_feedback_seq: r.gripper.seq,
        gripper_result: gripper_result_name(r.gripper.result).to_owned(),
        controller_ran: out.is_some(),
        tau_controller: out.map(|o| v(o.tau.as_slice())).unwrap_or_default(),
        phase: d.map(|d| phase_name(d.phase)).unwrap_or("").to_owned(),
        q_ref: d.map(|d| v(d.q_ref.as_slice())).unwrap_or_default(),
        pose_error: d.map(|d| v(d.pose_error.as_slice())).unwrap_or_default(),
        position_error_norm: d.map_or(0.0, |d| d.position_error_norm),
        orientation_error_norm: d.map_or(0.0, |d| d.orientation_error_norm),
        joint_error_norm: d.map_or(0.0, |d| d.joint_error_norm),
        imu_valid: d.is_some_and(|d| d.imu_valid),
        sigma_norm: d.map_or(0.0, |d| d.sigma_norm),
        rho_hat: d.map_or(0.0, |d| d.rho_hat),
        weight_norms: d.map(|d| v(&d.weight_norms)).unwrap_or_default(),
        gripper_request: match out.map(|o| o.gripper) {
            Some(GripperRequest::Grasp { .. }) => "grasp",
            Some(GripperRequest::Open { .. }) => "open",
            _ => "",
        }
        .to_owned(),
        gripper_seq: out.map_or(0, |o| o.gripper_seq),
        controller_fault: out
            .and_then(|o| o.fault)
            .map(|f| f.to_string())
            .unwrap_or_default(),
        sent_torque: v(&r.sent),
        finish: r.finish,
        supervisor: mode_name(&r.mode).to_owned(),
    }
}

fn hold_event(hold: bool, r: &HandoverRecord, wall_ns: u64, budget_ms: f64) -> pb::SafetyEvent {
    let (reason, detail, action) = if hold {
        (
            "imu_stale_hold",
            if r.imu_age_ns == u64::MAX {
                "no hand orientation yet".to_owned()
            } else {
                format!(
                    "hand orientation is {:.1} ms old (hold budget {budget_ms} ms)",
                    r.imu_age_ns as f64 / 1e6
                )
            },
            "hold_reference",
        )
    } else {
        (
            "imu_resumed",
            "fresh hand orientation".to_owned(),
            "follow_hand",
        )
    };
    pb::SafetyEvent {
        monotonic_ns: r.now_ns,
        wall_time: Some(wall_time(wall_ns)),
        reason: reason.to_owned(),
        detail,
        action: action.to_owned(),
    }
}

/// Runs until the RT thread is gone and the ring is empty; then finishes the file.
/// `imu_hold_ms` names the hold budget in the hold events.
pub fn run_handover_recorder(
    mut capture: Capture,
    mut ring: RingReader<HandoverRecord>,
    opts: RecorderOptions,
    imu_hold_ms: f64,
    taps: Vec<drivers::tap::TapReader>,
    ee_frame: controllers::model::panda::Frame,
) -> Result<RecorderReport> {
    let want = |c| opts.channels.contains(&c);
    let cycle_ch = want(CaptureChannel::Cycles)
        .then(|| capture.channel::<pb::HandoverCycle>("/handover/cycle"))
        .transpose()?;
    let timing_ch = want(CaptureChannel::Timing)
        .then(|| capture.channel::<pb::LoopTiming>("/timing"))
        .transpose()?;
    let mut taps = super::record::TapSet::new(&mut capture, taps)?;
    let pose_ch = capture.channel::<foxglove::PoseInFrame>("/panda/ee_pose")?;
    let reference_ch = capture.channel::<foxglove::PoseInFrame>("/panda/ee_reference")?;
    let tf_ch = capture.channel::<foxglove::FrameTransform>("/tf")?;
    let panda = controllers::model::panda::Panda::new(true);
    let wall = |mono: u64| (mono as i128 + opts.wall_offset_ns).max(0) as u64;
    let mut stats = LoopStats::new(FRANKA_PERIOD_NS);
    let mut report = RecorderReport::default();
    let mut last_timing = std::time::Instant::now();
    let mut last_mono = 0u64;
    let mut holding = false;
    loop {
        let mut idle = true;
        while let Some(r) = ring.pop() {
            idle = false;
            last_mono = r.now_ns;
            report.cycles += 1;
            stats.record(
                r.interval_ns.saturating_sub(FRANKA_PERIOD_NS),
                r.compute_ns,
                r.imu_age_ns,
                r.state_gap.saturating_sub(1),
            );
            let log_time = wall(r.now_ns);
            if let Some(ch) = cycle_ch {
                capture.write(ch, log_time, &cycle_message(&r))?;
            }
            if r.cycle % POSE_EVERY_CYCLES == 1 {
                let q = controllers::model::Joints::from(r.robot.q);
                let x = panda.pose(&q, ee_frame);
                let (pose, tf) = pose_messages(&x, "panda_link0", "panda_ee", log_time);
                capture.write(pose_ch, log_time, &pose)?;
                capture.write(tf_ch, log_time, &tf)?;
                if let Some(o) = &r.output {
                    let x = panda.pose(&o.diagnostics.q_ref, ee_frame);
                    let (reference, _) = pose_messages(&x, "panda_link0", "panda_ee_ref", log_time);
                    capture.write(reference_ch, log_time, &reference)?;
                }
            }
            // Holds while the run is still following the hand (not after a stop).
            let hold = r.imu_hold && matches!(r.mode, FrankaMode::Running);
            if hold != holding && (hold || matches!(r.mode, FrankaMode::Running)) {
                holding = hold;
                if hold {
                    tracing::warn!("hand orientation stale: HOLDING the handover reference");
                    eprintln!("HOLD: hand orientation stale, holding the reference");
                } else {
                    eprintln!("RESUME: fresh hand orientation, following the hand again");
                }
                capture.safety_event(&hold_event(hold, &r, log_time, imu_hold_ms))?;
                report.safety_events += 1;
            }
            if let Some(reason) = r.triggered {
                if reason.is_fault() {
                    tracing::error!(reason = reason.code(), "SAFE STOP: {reason}");
                } else {
                    tracing::info!(reason = reason.code(), "stopping: {reason}");
                }
                let mut ev = safety_event(&reason, r.now_ns, log_time, 0.0);
                FRANKA_STOP_ACTION.clone_into(&mut ev.action);
                capture.safety_event(&ev)?;
                report.safety_events += 1;
            }
        }
        let finished = ring.is_finished();
        if finished {
            std::thread::sleep(super::record::TAP_GRACE);
        }
        idle &= !taps.drain(&mut capture)?;
        if last_timing.elapsed() >= opts.timing_every || finished {
            last_timing = std::time::Instant::now();
            if let Some(ch) = timing_ch
                && stats.cycles() > 0
            {
                let timing = loop_timing(&stats.summary(), last_mono, ring.dropped());
                capture.write(ch, wall(last_mono), &timing)?;
            }
            taps.write_stats(&mut capture, last_mono, wall(last_mono))?;
            capture.flush()?;
        }
        if finished {
            break;
        }
        if idle {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    report.ring_drops = ring.dropped();
    report.taps = taps.into_reports();
    report.capture = capture.finish()?;
    Ok(report)
}
