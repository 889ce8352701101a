//! One cycle of the Franka handover loop (paper A on a Panda over FCI), factored out of the RT
//! thread so that tests can call it: the robot's state in, supervision, one
//! [`HandoverController::step`], the torque to send out, a log record. Allocation-free and
//! non-blocking; clocked by the robot's 1 kHz state stream (not by a timer).
//!
//! Hand orientation: the MTw task publishes the newest calibrated sample into a latest-value
//! slot. Older than `safety.imu_max_age_ms`, the controller is given an invalid sample, so it
//! HOLDS its last reference (stops moving toward the hand) until a fresh one arrives; older than
//! `safety.imu_stop_age_ms`, the supervisor safe-stops.
//!
//! [`HandoverLoop::step`] is pure: `(now, inputs) → (command, record)`, no clock read, no
//! channel; the supervisor's decisions live in it, so they run identically on the real and on
//! a virtual clock. The RT shell ([`HandoverIo::cycle`]) only reads the input slots, measures
//! the compute time, publishes the gripper command into a wait-free slot (the gripper task
//! polls it: no lock, no wake-up from the RT thread) and pushes the record to the ring.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use controllers::handover::{
    GripperFeedback, GripperRequest, HandoverController, HandoverInput, HandoverOutput,
};
use controllers::model::Joints;
use protocol::fci::{RobotMode, RobotState};

use crate::rt::{LoopStats, RingWriter, SlotReader, SlotWriter, Stamped, monotonic_ns};
use crate::safety::franka::{FrankaInputs, FrankaMode, FrankaSupervisor};
use crate::safety::{JOINTS, StopReason};

/// MTws whose orientation is carried to the capture (the hand's is always among them).
pub const MAX_MTWS: usize = 4;

/// The FCI cycle, ns.
pub const FRANKA_PERIOD_NS: u64 = 1_000_000;

/// One MTw's orientation estimate (VQF, after the eq. 18 calibration).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MtwOrientation {
    /// MTw device id.
    pub device_id: u32,
    /// Extended frame number.
    pub frame: i64,
    /// Reception time (monotonic ns, the RT thread's clock).
    pub t_ns: u64,
    /// Sensor to earth (ENU), (w, x, y, z).
    pub quaternion: [f64; 4],
    /// Paper A's `(α, β, γ)` relative to the calibration pose, rad (eq. 18); zeros before
    /// this MTw was calibrated.
    pub euler_rad: [f64; 3],
}

/// What the MTw task publishes: the hand's orientation and the others' for the capture.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HandSample {
    /// The hand MTw.
    pub hand: MtwOrientation,
    /// Every MTw seen so far (first `count` entries), the hand included.
    pub mtws: [MtwOrientation; MAX_MTWS],
    /// Valid entries of `mtws`.
    pub count: usize,
}

/// A gripper command handed from the RT thread to the gripper task.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GripperCommand {
    /// The controller's command sequence number (`HandoverOutput::gripper_seq`).
    pub seq: u32,
    /// The command.
    pub request: Option<GripperRequest>,
}

/// The decoded Franka state subset the loop uses and records.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrankaSample {
    /// The state's `message_id` (echoed by the command).
    pub message_id: u64,
    /// Joint positions, rad.
    pub q: [f64; JOINTS],
    /// Joint velocities, rad/s.
    pub dq: [f64; JOINTS],
    /// Measured link-side torques, N·m.
    pub tau_j: [f64; JOINTS],
    /// The robot's last desired torque (our previous command after its shaping), N·m.
    pub tau_j_d: [f64; JOINTS],
    /// `robot_mode` wire code.
    pub robot_mode: u8,
    /// `errors` bits.
    pub errors: u64,
}

impl FrankaSample {
    /// The subset of `s`.
    pub fn of(s: &RobotState) -> Self {
        Self {
            message_id: s.message_id,
            q: s.q,
            dq: s.dq,
            tau_j: s.tau_j,
            tau_j_d: s.tau_j_d,
            robot_mode: s.robot_mode.code(),
            errors: s.errors.bits(),
        }
    }
}

/// What the RT thread logs per cycle (copied into the ring; the capture thread encodes it).
#[derive(Debug, Clone, PartialEq)]
pub struct HandoverRecord {
    /// Cycle index, from 1.
    pub cycle: u64,
    /// When the state was taken (monotonic ns).
    pub now_ns: u64,
    /// Time since the previous state (ns; 0 on the first).
    pub interval_ns: u64,
    /// State received to command ready (ns).
    pub compute_ns: u64,
    /// `message_id` step since the previous state (1: none lost).
    pub state_gap: u64,
    /// Time step given to the controller (s): the robot's clock, `state_gap` × 1 ms.
    pub dt: f64,
    /// The robot state used.
    pub robot: FrankaSample,
    /// The hand-orientation slot sample used.
    pub hand: HandSample,
    /// Its slot sequence number (0: never arrived).
    pub hand_seq: u64,
    /// Its age (ns; `u64::MAX` never arrived).
    pub imu_age_ns: u64,
    /// The IMU age given to the controller (s; +∞ while holding).
    pub imu_age_s: f64,
    /// The handover held its reference because the hand orientation is stale.
    pub imu_hold: bool,
    /// The gripper feedback given to the controller.
    pub gripper: GripperFeedback,
    /// The controller's output, when it ran.
    pub output: Option<HandoverOutput>,
    /// The torque sent (N·m, gravity excluded, before the client's shaping).
    pub sent: [f64; JOINTS],
    /// Sent with the motion-finished flag.
    pub finish: bool,
    /// Supervisor mode after this cycle.
    pub mode: FrankaMode,
    /// A safe stop triggered in this cycle.
    pub triggered: Option<StopReason>,
}

/// The RT thread's ends of every channel.
#[derive(Debug)]
pub struct HandoverIo {
    /// Latest hand orientation.
    pub hand: SlotReader<HandSample>,
    /// Gripper commands to the gripper task (which polls the slot).
    pub gripper_command: SlotWriter<GripperCommand>,
    /// The gripper task's results.
    pub gripper_result: SlotReader<GripperFeedback>,
    /// Log records to the capture thread.
    pub log: RingWriter<HandoverRecord>,
    /// Set by the signal handler (Ctrl-C, SIGTERM).
    pub operator_stop: Arc<AtomicBool>,
}

impl HandoverIo {
    /// The RT shell of one cycle: reads the slots, runs [`HandoverLoop::step`] on `state`
    /// received at `now_ns`, publishes a gripper command, stamps the compute time
    /// (CLOCK_MONOTONIC) and pushes the record. Allocation-free; never blocks.
    pub fn cycle(
        &mut self,
        lp: &mut HandoverLoop,
        state: &RobotState,
        now_ns: u64,
    ) -> HandoverStep {
        let inputs = HandoverInputs {
            state,
            hand: *self.hand.latest(),
            gripper: self.gripper_result.latest().value,
            operator_stop: self.operator_stop.load(Ordering::Relaxed),
        };
        let (step, mut record) = lp.step(now_ns, &inputs);
        if let Some(c) = step.gripper {
            self.gripper_command.publish(now_ns, c);
        }
        lp.account(&mut record, monotonic_ns().saturating_sub(now_ns));
        self.log.push(record);
        step
    }

    /// [`HandoverLoop::robot_stopped`], its record pushed to the ring.
    pub fn robot_stopped(&mut self, lp: &mut HandoverLoop, reason: StopReason, now_ns: u64) {
        if let Some(r) = lp.robot_stopped(reason, now_ns) {
            self.log.push(r);
        }
    }
}

/// What one cycle reads: the robot state that clocks it and the newest of every other input.
#[derive(Debug, Clone, Copy)]
pub struct HandoverInputs<'a> {
    /// The robot state received.
    pub state: &'a RobotState,
    /// The hand-orientation slot's newest sample.
    pub hand: Stamped<HandSample>,
    /// The gripper task's newest result.
    pub gripper: GripperFeedback,
    /// The operator asked to stop (Ctrl-C, SIGTERM).
    pub operator_stop: bool,
}

/// What one cycle decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandoverStep {
    /// Torque to send answering this state, N·m.
    pub tau: [f64; JOINTS],
    /// Send it as the motion's last command (then `TorqueControl::finish`).
    pub finish: bool,
    /// A stop triggered in this cycle.
    pub triggered: Option<StopReason>,
    /// A new gripper command for the gripper task.
    pub gripper: Option<GripperCommand>,
}

/// State of the handover loop across cycles.
#[derive(Debug)]
pub struct HandoverLoop {
    controller: HandoverController,
    supervisor: FrankaSupervisor,
    stats: LoopStats,
    cycle: u64,
    prev: Option<(u64, u64)>,
    end_of_run_ns: Option<u64>,
    stop_reason: Option<StopReason>,
    last_pose_error: Option<f64>,
    last_record: Option<HandoverRecord>,
}

impl HandoverLoop {
    /// A loop ending with a safe stop at `end_of_run_ns`, if given.
    pub fn new(
        controller: HandoverController,
        supervisor: FrankaSupervisor,
        end_of_run_ns: Option<u64>,
    ) -> Self {
        Self {
            controller,
            supervisor,
            stats: LoopStats::new(FRANKA_PERIOD_NS),
            cycle: 0,
            prev: None,
            end_of_run_ns,
            stop_reason: None,
            last_pose_error: None,
            last_record: None,
        }
    }

    /// Cycles run so far.
    pub fn cycles(&self) -> u64 {
        self.cycle
    }

    /// Timing statistics so far (lateness = state interval beyond 1 ms).
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// The first stop reason, once a stop was triggered.
    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stop_reason
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &FrankaSupervisor {
        &self.supervisor
    }

    /// The controller.
    pub fn controller(&self) -> &HandoverController {
        &self.controller
    }

    /// `‖p_ee − p_h‖` of the last cycle the controller ran, m.
    pub fn last_position_error(&self) -> Option<f64> {
        self.last_pose_error
    }

    /// Ends the run with a planned stop (damping, then finish) once `now ≥ end_ns`.
    pub fn set_end_of_run(&mut self, end_ns: u64) {
        self.end_of_run_ns = Some(end_ns);
    }

    /// Notes that the robot ended the motion by itself (reflex, user stop) or that its state
    /// stream was lost: nothing more can be sent, so no damping. Returns the stop's record
    /// (also when it interrupts a damping stop already under way; the first reason stays the
    /// run's).
    pub fn robot_stopped(&mut self, reason: StopReason, now_ns: u64) -> Option<HandoverRecord> {
        if self.stop_reason.is_none() {
            self.stop_reason = Some(reason);
        }
        let mut r = self.last_record.take()?;
        self.cycle += 1;
        r.cycle = self.cycle;
        // The time since the last state answered: a stall shows here.
        r.interval_ns = now_ns.saturating_sub(r.now_ns);
        r.now_ns = now_ns;
        r.compute_ns = 0;
        r.output = None;
        r.finish = false;
        r.triggered = Some(reason);
        Some(r)
    }

    /// Records the cycle's compute time (measured by the shell: 0 on a virtual clock, where
    /// computing takes no time) into `record` and the timing statistics.
    pub fn account(&mut self, record: &mut HandoverRecord, compute_ns: u64) {
        record.compute_ns = compute_ns;
        if let Some(last) = self.last_record.as_mut() {
            last.compute_ns = compute_ns;
        }
        self.stats.record(
            record.interval_ns.saturating_sub(FRANKA_PERIOD_NS),
            compute_ns,
            record.imu_age_ns,
            record.state_gap - 1,
        );
    }

    /// One cycle on the robot state received at `now_ns`: supervision, the controller step,
    /// the command and the record (its `compute_ns` still 0, see [`HandoverLoop::account`]).
    /// Pure: no clock, no channel; allocation-free.
    pub fn step(
        &mut self,
        now_ns: u64,
        inputs: &HandoverInputs<'_>,
    ) -> (HandoverStep, HandoverRecord) {
        let state = inputs.state;
        let robot = FrankaSample::of(state);
        let (state_gap, interval_ns) = match self.prev {
            Some((id, t)) => (
                robot.message_id.saturating_sub(id).max(1),
                now_ns.saturating_sub(t),
            ),
            None => (1, 0),
        };
        self.prev = Some((robot.message_id, now_ns));
        let dt = state_gap as f64 * FRANKA_PERIOD_NS as f64 * 1e-9;
        let hand = inputs.hand;
        let imu_age = hand.age_ns(now_ns);
        let imu_hold = self.supervisor.imu_hold(imu_age);
        let fi = FrankaInputs {
            operator_stop: inputs.operator_stop,
            end_of_run: self.end_of_run_ns.is_some_and(|e| now_ns >= e),
            robot_error: !state.errors.is_empty() || state.robot_mode != RobotMode::Move,
            state_gap,
            imu_age_ns: imu_age,
            q: robot.q,
            dq: robot.dq,
        };
        let fault = self.supervisor.check_inputs(&fi);
        let gripper = inputs.gripper;
        let imu_age_s = match imu_age {
            Some(a) if !imu_hold => a as f64 * 1e-9,
            _ => f64::INFINITY,
        };
        let e = hand.value.hand.euler_rad;
        let output = (self.supervisor.is_running() && fault.is_none()).then(|| {
            self.controller.step(&HandoverInput {
                dt,
                q: Joints::from(robot.q),
                dq: Joints::from(robot.dq),
                imu_euler: e.into(),
                imu_age: imu_age_s,
                hand_position: None,
                gripper,
            })
        });
        let command: Option<[f64; JOINTS]> = output
            .as_ref()
            .filter(|o| o.fault.is_none())
            .map(|o| o.tau.into());
        let mut gripper_command = None;
        if let Some(o) = &output {
            self.last_pose_error = Some(o.diagnostics.position_error_norm);
            if o.gripper != GripperRequest::None {
                gripper_command = Some(GripperCommand {
                    seq: o.gripper_seq,
                    request: Some(o.gripper),
                });
            }
        }
        let decision = self
            .supervisor
            .decide(now_ns, fault, command.as_ref(), &robot.dq);
        if self.stop_reason.is_none() {
            self.stop_reason = decision.triggered;
        }
        self.cycle += 1;
        let record = HandoverRecord {
            cycle: self.cycle,
            now_ns,
            interval_ns,
            compute_ns: 0,
            state_gap,
            dt,
            robot,
            hand: hand.value,
            hand_seq: hand.seq,
            imu_age_ns: imu_age.unwrap_or(u64::MAX),
            imu_age_s,
            imu_hold,
            gripper,
            output,
            sent: decision.tau,
            finish: decision.finish,
            mode: self.supervisor.mode(),
            triggered: decision.triggered,
        };
        self.last_record = Some(record.clone());
        (
            HandoverStep {
                tau: decision.tau,
                finish: decision.finish,
                triggered: decision.triggered,
                gripper: gripper_command,
            },
            record,
        )
    }
}
