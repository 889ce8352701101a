//! The capture thread: drains the RT thread's log ring into the MCAP file — per-cycle inputs
//! and outputs (`/transport/cycle`), controller signals (`/transport/signals`), RT timing
//! (`/timing`, periodically) and safety events (`/safety`, always) — and the drivers' wire taps
//! (`/raw/<device>/<rx|tx>`, with per-device counts and drops on `/raw/taps`, always). The
//! Sawyer's `right_hand` pose from forward kinematics goes to Foxglove's well-known schemas:
//! `foxglove.PoseInFrame` on `/sawyer/right_hand_pose` and `foxglove.FrameTransform`
//! (`base` → `right_hand`) on `/tf`, once per cycle with a joint state.

use std::collections::BTreeMap;
use std::time::Duration;

use anyhow::Result;
use controllers::model::Joints;
use controllers::transport::{TransportDiagnostics, TransportInput};
use drivers::tap::TapReader;

use super::cycle::CycleRecord;
use crate::capture::{Capture, ChannelId, foxglove, pb};
use crate::config::CaptureChannel;
use crate::experiment::record::{
    RecorderOptions, RecorderReport, TAP_GRACE, TapSet, loop_timing, pose_messages, safety_event,
};
use crate::rt::{LoopStats, RingReader};
use crate::safety::sawyer::SawyerMode;

/// Foxglove's pose and transform of the Sawyer's `right_hand` in `base` for joint positions `q`.
pub fn right_hand_pose(
    q: &[f64; 7],
    wall_ns: u64,
) -> (foxglove::PoseInFrame, foxglove::FrameTransform) {
    let x = controllers::model::sawyer::forward_kinematics(&controllers::model::Joints::from(*q));
    pose_messages(&x, "base", "right_hand", wall_ns)
}

fn mode_name(m: &SawyerMode) -> &'static str {
    match m {
        SawyerMode::Running => "running",
        SawyerMode::Ramping { .. } => "ramping",
        SawyerMode::Stopped { .. } => "stopped",
    }
}

/// The codec between a cycle and the capture's `/transport/cycle` record: [`cycle_message`]
/// writes it (the recorder), [`controller_input`] and [`recorded_commands`] read back what the
/// controller saw and gave (`bridge replay`).
pub fn cycle_message(r: &CycleRecord) -> pb::TransportCycle {
    pb::TransportCycle {
        monotonic_ns: r.now_ns,
        cycle: r.cycle,
        deadline_ns: r.deadline_ns,
        lateness_ns: r.lateness_ns,
        compute_ns: r.compute_ns,
        dt: r.dt,
        q: r.q.to_vec(),
        dq: r.dq.to_vec(),
        wrench: r.wrench.to_vec(),
        netft_age_ns: r.netft_age_ns,
        robot_age_ns: r.robot_age_ns,
        netft_seq: r.netft_seq,
        robot_seq: r.robot_seq,
        controller_ran: r.output.is_some(),
        dq_command: r
            .output
            .map(|o| o.dq_command.iter().copied().collect())
            .unwrap_or_default(),
        ddq_command: r
            .output
            .map(|o| o.ddq_command.iter().copied().collect())
            .unwrap_or_default(),
        sent_command: r.sent.map(|c| c.to_vec()).unwrap_or_default(),
        supervisor: mode_name(&r.mode).to_owned(),
    }
}

fn joints<const N: usize>(field: &str, cycle: u64, v: &[f64]) -> Result<[f64; N]> {
    <[f64; N]>::try_from(v)
        .map_err(|_| anyhow::anyhow!("cycle {cycle}: {field} has {} values, not {N}", v.len()))
}

/// The controller input of a recorded cycle (the inverse of [`cycle_message`] for it).
pub fn controller_input(c: &pb::TransportCycle) -> Result<TransportInput> {
    Ok(TransportInput {
        dt: c.dt,
        q: Joints::from(joints::<7>("q", c.cycle, &c.q)?),
        dq: Joints::from(joints::<7>("dq", c.cycle, &c.dq)?),
        wrench: joints::<6>("wrench", c.cycle, &c.wrench)?,
        wrench_seq: Some(c.netft_seq),
    })
}

/// The controller's recorded `(q̇_c, q̈_c)` of a cycle in which it ran.
pub fn recorded_commands(c: &pb::TransportCycle) -> Result<([f64; 7], [f64; 7])> {
    Ok((
        joints("dq_command", c.cycle, &c.dq_command)?,
        joints("ddq_command", c.cycle, &c.ddq_command)?,
    ))
}

/// The command sent in a cycle (empty when none was).
pub fn sent_command(c: &pb::TransportCycle) -> Result<[f64; 7]> {
    joints("sent_command", c.cycle, &c.sent_command)
}

/// The diagnostic signals of one controller step, as written on `/transport/signals` (and
/// compared by `bridge replay`).
pub fn signal_values(d: &TransportDiagnostics) -> BTreeMap<String, f64> {
    let mut values = BTreeMap::new();
    let mut put = |k: &str, v: &[f64]| {
        for (i, x) in v.iter().enumerate() {
            values.insert(format!("{k}[{i}]"), *x);
        }
    };
    put("position", &d.position);
    put("rpy", &d.rpy);
    put("force", &d.force);
    put("sigma1", &d.sigma1);
    put("phi1", &d.phi1);
    put("w1", &d.w1);
    put("sigma2", &d.sigma2);
    put("phi2", &d.phi2);
    put("w2bar", &d.w2bar);
    put("active1", &d.active1.map(f64::from));
    put("active2", &d.active2.map(f64::from));
    for (l, ddq) in d.level_ddq.iter().enumerate() {
        let norm = ddq.iter().map(|x| x * x).sum::<f64>().sqrt();
        values.insert(format!("level{}_ddq_norm", l + 1), norm);
    }
    values
}

/// The transport recorder: cycle records and tapped frames into the capture. The capture
/// thread pumps it in a loop ([`run_recorder`]); the lock-step harness pumps it after every
/// cycle, so what it writes, and in which order, depends only on the records.
pub struct TransportRecorder {
    capture: Capture,
    opts: RecorderOptions,
    ramp_s: f64,
    cycle_ch: Option<ChannelId>,
    signals_ch: Option<ChannelId>,
    timing_ch: Option<ChannelId>,
    pose_ch: ChannelId,
    tf_ch: ChannelId,
    taps: TapSet,
    stats: LoopStats,
    report: RecorderReport,
    last_timing_mono: u64,
    last_mono: u64,
}

impl std::fmt::Debug for TransportRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TransportRecorder")
            .field("capture", &self.capture)
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

impl TransportRecorder {
    /// Opens the recorder's channels on `capture`.
    pub fn new(
        mut capture: Capture,
        opts: RecorderOptions,
        ramp_s: f64,
        taps: Vec<TapReader>,
    ) -> Result<Self> {
        let want = |c| opts.channels.contains(&c);
        let cycle_ch = want(CaptureChannel::Cycles)
            .then(|| capture.channel::<pb::TransportCycle>("/transport/cycle"))
            .transpose()?;
        let signals_ch = want(CaptureChannel::Signals)
            .then(|| capture.channel::<pb::Signals>("/transport/signals"))
            .transpose()?;
        let timing_ch = want(CaptureChannel::Timing)
            .then(|| capture.channel::<pb::LoopTiming>("/timing"))
            .transpose()?;
        let pose_ch = capture.channel::<foxglove::PoseInFrame>("/sawyer/right_hand_pose")?;
        let tf_ch = capture.channel::<foxglove::FrameTransform>("/tf")?;
        let taps = TapSet::new(&mut capture, taps)?;
        let stats = LoopStats::new(opts.period_ns);
        Ok(Self {
            capture,
            opts,
            ramp_s,
            cycle_ch,
            signals_ch,
            timing_ch,
            pose_ch,
            tf_ch,
            taps,
            stats,
            report: RecorderReport::default(),
            last_timing_mono: 0,
            last_mono: 0,
        })
    }

    fn wall(&self, mono: u64) -> u64 {
        (mono as i128 + self.opts.wall_offset_ns).max(0) as u64
    }

    /// Writes one cycle record.
    pub fn record(&mut self, r: &CycleRecord) -> Result<()> {
        self.last_mono = r.now_ns;
        self.report.cycles += 1;
        self.stats.record(
            r.lateness_ns,
            r.compute_ns,
            r.netft_age_ns.max(r.robot_age_ns),
            r.missed_periods,
        );
        let log_time = self.wall(r.now_ns);
        if r.robot_age_ns != u64::MAX {
            let (pose, tf) = right_hand_pose(&r.q, log_time);
            self.capture.write(self.pose_ch, log_time, &pose)?;
            self.capture.write(self.tf_ch, log_time, &tf)?;
        }
        if let Some(ch) = self.cycle_ch {
            let msg = cycle_message(r);
            self.capture.write(ch, log_time, &msg)?;
        }
        if let (Some(ch), Some(o)) = (self.signals_ch, r.output) {
            let msg = pb::Signals {
                monotonic_ns: r.now_ns,
                values: signal_values(&o.diagnostics),
            };
            self.capture.write(ch, log_time, &msg)?;
        }
        if let Some(reason) = r.triggered {
            if reason.is_fault() {
                tracing::error!(reason = reason.code(), "SAFE STOP: {reason}");
            } else {
                tracing::info!(reason = reason.code(), "stopping: {reason}");
            }
            let event = safety_event(&reason, r.now_ns, log_time, self.ramp_s);
            self.capture.safety_event(&event)?;
            self.report.safety_events += 1;
        }
        Ok(())
    }

    /// Writes the tapped frames waiting in the taps; whether there were any.
    pub fn drain_taps(&mut self) -> Result<bool> {
        self.taps.drain(&mut self.capture)
    }

    /// Writes the timing and tap statistics when `timing_every` of record time has passed
    /// since the last time (or `force`), and flushes the chunk; `ring_drops`: records the ring
    /// dropped so far.
    pub fn timing(&mut self, force: bool, ring_drops: u64) -> Result<()> {
        let every = self.opts.timing_every.as_nanos() as u64;
        if !force && self.last_mono.saturating_sub(self.last_timing_mono) < every {
            return Ok(());
        }
        self.last_timing_mono = self.last_mono;
        let (last_mono, wall) = (self.last_mono, self.wall(self.last_mono));
        if let Some(ch) = self.timing_ch
            && self.stats.cycles() > 0
        {
            let timing = loop_timing(&self.stats.summary(), last_mono, ring_drops);
            self.capture.write(ch, wall, &timing)?;
        }
        self.taps.write_stats(&mut self.capture, last_mono, wall)?;
        self.capture.flush()
    }

    /// Finishes the file.
    pub fn finish(mut self, ring_drops: u64) -> Result<RecorderReport> {
        self.timing(true, ring_drops)?;
        self.report.ring_drops = ring_drops;
        self.report.taps = self.taps.into_reports();
        self.report.capture = self.capture.finish()?;
        Ok(self.report)
    }
}

/// Runs until the RT thread is gone and the ring is empty; then finishes the file.
pub fn run_recorder(
    capture: Capture,
    mut ring: RingReader<CycleRecord>,
    opts: RecorderOptions,
    ramp_s: f64,
    taps: Vec<TapReader>,
) -> Result<RecorderReport> {
    let mut rec = TransportRecorder::new(capture, opts, ramp_s, taps)?;
    loop {
        let mut idle = true;
        while let Some(r) = ring.pop() {
            idle = false;
            rec.record(&r)?;
        }
        let finished = ring.is_finished();
        if finished {
            std::thread::sleep(TAP_GRACE);
        }
        idle &= !rec.drain_taps()?;
        if finished {
            break;
        }
        rec.timing(false, ring.dropped())?;
        if idle {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    rec.finish(ring.dropped())
}
