//! The capture thread of the handover run: drains the RT thread's log ring into the MCAP file —
//! per-cycle state, hand orientation, controller diagnostics and command (`/handover/cycle`),
//! RT timing (`/timing`, periodically) and safety events (`/safety`, always: stops, and the
//! start and end of every IMU hold), and for Foxglove's 3D panel the end effector's measured
//! and reference poses (`/panda/ee_pose`, `/panda/ee_reference`, forward kinematics of `q` and
//! of `q*`) with the `/tf` transform `panda_link0` → `panda_ee`, every [`POSE_EVERY_CYCLES`].

use std::collections::BTreeMap;
use std::time::Duration;

use anyhow::Result;
use controllers::handover::{GripperFeedback, GripperRequest, GripperResult, HandoverInput, Phase};
use controllers::model::Joints;

use super::cycle::{FRANKA_PERIOD_NS, HandoverRecord};
use crate::capture::{Capture, ChannelId, foxglove, pb, wall_time};
use crate::config::CaptureChannel;
use crate::experiment::record::{
    RecorderOptions, RecorderReport, TapReport, loop_timing, pose_messages, safety_event,
};
use crate::rt::{LoopStats, RingReader};

use crate::safety::franka::FrankaMode;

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

/// The controller input of a recorded `/handover/cycle` (the inverse of [`cycle_message`] for
/// it; `bridge replay` re-runs the controller on it).
pub fn controller_input(c: &pb::HandoverCycle) -> Result<HandoverInput> {
    let euler = <[f64; 3]>::try_from(c.imu_euler.as_slice()).map_err(|_| {
        anyhow::anyhow!(
            "cycle {}: imu_euler has {} values, not 3",
            c.cycle,
            c.imu_euler.len()
        )
    })?;
    Ok(HandoverInput {
        dt: c.dt,
        q: joints("q", c.cycle, &c.q)?,
        dq: joints("dq", c.cycle, &c.dq)?,
        imu_euler: euler.into(),
        imu_age: c.imu_age_s,
        hand_position: None,
        gripper: GripperFeedback {
            seq: c.gripper_feedback_seq,
            result: gripper_result(&c.gripper_result),
        },
    })
}

fn joints(name: &str, cycle: u64, v: &[f64]) -> Result<Joints> {
    let a = <[f64; 7]>::try_from(v)
        .map_err(|_| anyhow::anyhow!("cycle {cycle}: {name} has {} values, not 7", v.len()))?;
    Ok(Joints::from(a))
}

fn gripper_result(name: &str) -> GripperResult {
    match name {
        "success" => GripperResult::Success,
        "failure" => GripperResult::Failure,
        _ => GripperResult::Pending,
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

/// The handover recorder: drains the log ring (and the wire taps) into the capture. The
/// capture thread calls [`HandoverRecorder::pump`] in a loop ([`run_handover_recorder`]); the
/// virtual-time harness calls the same `pump` synchronously after each cycle and hands it the
/// raw frames directly ([`HandoverRecorder::wire_frame`]), so a seed gives one file. The
/// `/timing` period is measured on `clock` (virtual in the harness).
pub struct HandoverRecorder {
    capture: Capture,
    ring: RingReader<HandoverRecord>,
    opts: RecorderOptions,
    imu_hold_ms: f64,
    ee_frame: controllers::model::panda::Frame,
    clock: drivers::clock::Clock,
    cycle_ch: Option<ChannelId>,
    timing_ch: Option<ChannelId>,
    pose_ch: ChannelId,
    reference_ch: ChannelId,
    tf_ch: ChannelId,
    taps: crate::experiment::record::TapSet,
    /// Frames handed over directly (virtual wires), per device, with `/raw/taps` counts.
    direct: BTreeMap<String, TapReport>,
    direct_stats_ch: Option<ChannelId>,
    panda: controllers::model::panda::Panda,
    stats: LoopStats,
    report: RecorderReport,
    last_timing_ns: u64,
    last_mono: u64,
    holding: bool,
}

impl std::fmt::Debug for HandoverRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HandoverRecorder")
            .field("cycles", &self.report.cycles)
            .finish_non_exhaustive()
    }
}

impl HandoverRecorder {
    /// A recorder writing `capture` from `ring` and `taps`; `imu_hold_ms` names the hold
    /// budget in the hold events.
    pub fn new(
        mut capture: Capture,
        ring: RingReader<HandoverRecord>,
        opts: RecorderOptions,
        imu_hold_ms: f64,
        taps: Vec<drivers::tap::TapReader>,
        ee_frame: controllers::model::panda::Frame,
        clock: drivers::clock::Clock,
    ) -> Result<Self> {
        let want = |c| opts.channels.contains(&c);
        let cycle_ch = want(CaptureChannel::Cycles)
            .then(|| capture.channel::<pb::HandoverCycle>("/handover/cycle"))
            .transpose()?;
        let timing_ch = want(CaptureChannel::Timing)
            .then(|| capture.channel::<pb::LoopTiming>("/timing"))
            .transpose()?;
        let taps = crate::experiment::record::TapSet::new(&mut capture, taps)?;
        let pose_ch = capture.channel::<foxglove::PoseInFrame>("/panda/ee_pose")?;
        let reference_ch = capture.channel::<foxglove::PoseInFrame>("/panda/ee_reference")?;
        let tf_ch = capture.channel::<foxglove::FrameTransform>("/tf")?;
        let last_timing_ns = clock.now_ns();
        Ok(Self {
            capture,
            ring,
            opts,
            imu_hold_ms,
            ee_frame,
            clock,
            cycle_ch,
            timing_ch,
            pose_ch,
            reference_ch,
            tf_ch,
            taps,
            direct: BTreeMap::new(),
            direct_stats_ch: None,
            panda: controllers::model::panda::Panda::new(true),
            stats: LoopStats::new(FRANKA_PERIOD_NS),
            report: RecorderReport::default(),
            last_timing_ns,
            last_mono: 0,
            holding: false,
        })
    }

    fn wall(&self, mono: u64) -> u64 {
        (mono as i128 + self.opts.wall_offset_ns).max(0) as u64
    }

    /// Cycle records written so far.
    pub fn cycles(&self) -> u64 {
        self.report.cycles
    }

    /// Writes one raw frame of `device` (a virtual wire's frame, stamped on the virtual clock)
    /// on `/raw/<device>/<rx|tx>`, counted on `/raw/taps` like a tap's.
    pub fn wire_frame(&mut self, device: &str, frame: &drivers::tap::WireFrame) -> Result<()> {
        if self.direct_stats_ch.is_none() {
            self.direct_stats_ch = Some(self.capture.channel::<pb::TapStats>("/raw/taps")?);
        }
        let r = self
            .direct
            .entry(device.to_owned())
            .or_insert_with(|| TapReport {
                device: device.to_owned(),
                ..TapReport::default()
            });
        match frame.direction {
            drivers::tap::TapDirection::Rx => r.rx_frames += 1,
            drivers::tap::TapDirection::Tx => r.tx_frames += 1,
        }
        if frame.truncated() {
            r.truncated += 1;
        }
        self.capture.wire_frame(device, frame)
    }

    fn write_direct_stats(&mut self, mono: u64, wall: u64) -> Result<()> {
        let Some(ch) = self.direct_stats_ch else {
            return Ok(());
        };
        for r in self.direct.values() {
            self.capture.write(ch, wall, &r.stats_message(mono))?;
        }
        Ok(())
    }

    fn write_record(&mut self, r: &HandoverRecord) -> Result<()> {
        self.last_mono = r.now_ns;
        self.report.cycles += 1;
        self.stats.record(
            r.interval_ns.saturating_sub(FRANKA_PERIOD_NS),
            r.compute_ns,
            r.imu_age_ns,
            r.state_gap.saturating_sub(1),
        );
        let log_time = self.wall(r.now_ns);
        if let Some(ch) = self.cycle_ch {
            self.capture.write(ch, log_time, &cycle_message(r))?;
        }
        if r.cycle % POSE_EVERY_CYCLES == 1 {
            let q = controllers::model::Joints::from(r.robot.q);
            let x = self.panda.pose(&q, self.ee_frame);
            let (pose, tf) = pose_messages(&x, "panda_link0", "panda_ee", log_time);
            self.capture.write(self.pose_ch, log_time, &pose)?;
            self.capture.write(self.tf_ch, log_time, &tf)?;
            if let Some(o) = &r.output {
                let x = self.panda.pose(&o.diagnostics.q_ref, self.ee_frame);
                let (reference, _) = pose_messages(&x, "panda_link0", "panda_ee_ref", log_time);
                self.capture
                    .write(self.reference_ch, log_time, &reference)?;
            }
        }
        // Holds while the run is still following the hand (not after a stop).
        let hold = r.imu_hold && matches!(r.mode, FrankaMode::Running);
        if hold != self.holding && (hold || matches!(r.mode, FrankaMode::Running)) {
            self.holding = hold;
            if hold {
                tracing::warn!("hand orientation stale: HOLDING the handover reference");
                eprintln!("HOLD: hand orientation stale, holding the reference");
            } else {
                eprintln!("RESUME: fresh hand orientation, following the hand again");
            }
            self.capture
                .safety_event(&hold_event(hold, r, log_time, self.imu_hold_ms))?;
            self.report.safety_events += 1;
        }
        if let Some(reason) = r.triggered {
            if reason.is_fault() {
                tracing::error!(reason = reason.code(), "SAFE STOP: {reason}");
            } else {
                tracing::info!(reason = reason.code(), "stopping: {reason}");
            }
            let mut ev = safety_event(&reason, r.now_ns, log_time, 0.0);
            FRANKA_STOP_ACTION.clone_into(&mut ev.action);
            self.capture.safety_event(&ev)?;
            self.report.safety_events += 1;
        }
        Ok(())
    }

    fn write_timing(&mut self) -> Result<()> {
        let (mono, wall) = (self.last_mono, self.wall(self.last_mono));
        if let Some(ch) = self.timing_ch
            && self.stats.cycles() > 0
        {
            let timing = loop_timing(&self.stats.summary(), mono, self.ring.dropped());
            self.capture.write(ch, wall, &timing)?;
        }
        self.taps.write_stats(&mut self.capture, mono, wall)?;
        self.write_direct_stats(mono, wall)?;
        self.capture.flush()
    }

    /// Writes every record waiting in the ring and every tapped frame; every
    /// `timing_every` (on the recorder's clock) the `/timing` and `/raw/taps` records and a
    /// flush. Returns whether there was anything to write.
    pub fn pump(&mut self) -> Result<bool> {
        let mut any = false;
        while let Some(r) = self.ring.pop() {
            any = true;
            self.write_record(&r)?;
        }
        any |= self.taps.drain(&mut self.capture)?;
        let now = self.clock.now_ns();
        let every = u64::try_from(self.opts.timing_every.as_nanos()).unwrap_or(u64::MAX);
        if now.saturating_sub(self.last_timing_ns) >= every {
            self.last_timing_ns = now;
            self.write_timing()?;
        }
        Ok(any)
    }

    /// Whether the RT side is gone and every record was taken.
    pub fn is_finished(&self) -> bool {
        self.ring.is_finished()
    }

    /// The last pump, the final `/timing` and `/raw/taps` records, and the file's summary.
    pub fn finish(mut self) -> Result<RecorderReport> {
        while let Some(r) = self.ring.pop() {
            self.write_record(&r)?;
        }
        self.taps.drain(&mut self.capture)?;
        self.write_timing()?;
        let mut report = self.report;
        report.ring_drops = self.ring.dropped();
        report.taps = self.taps.into_reports();
        report.taps.extend(self.direct.into_values());
        report.capture = self.capture.finish()?;
        Ok(report)
    }
}

/// Runs until the RT thread is gone and the ring is empty; then finishes the file.
/// `imu_hold_ms` names the hold budget in the hold events.
pub fn run_handover_recorder(
    capture: Capture,
    ring: RingReader<HandoverRecord>,
    opts: RecorderOptions,
    imu_hold_ms: f64,
    taps: Vec<drivers::tap::TapReader>,
    ee_frame: controllers::model::panda::Frame,
) -> Result<RecorderReport> {
    let mut rec = HandoverRecorder::new(
        capture,
        ring,
        opts,
        imu_hold_ms,
        taps,
        ee_frame,
        drivers::clock::Clock::real(),
    )?;
    loop {
        let finished = rec.is_finished();
        let busy = rec.pump()?;
        if finished {
            // The last command and the state answering it are still in the taps.
            std::thread::sleep(crate::experiment::record::TAP_GRACE);
            rec.pump()?;
            break;
        }
        if !busy {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    rec.finish()
}
