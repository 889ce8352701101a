//! One cycle of the Sawyer transport loop. The core, [`TransportLoop::step_at`], is pure:
//! inputs (time, the wake-up, the latest samples) in, the command and the cycle's record out,
//! every supervisor decision (stale inputs, limits, ramps, held cycles) inside — so it runs
//! the same on the real clock and in the lock-step harness. [`TransportLoop::step`] is the RT
//! thread's shell: read the slots, run the core, hand the command over, push the record.
//! Allocation-free and non-blocking.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use controllers::model::Joints;
use controllers::transport::{TransportController, TransportInput, TransportOutput};

use crate::rt::{
    LoopStats, RingWriter, SlotReader, SlotWriter, Stamped, Wake, Waker, monotonic_ns,
};
use crate::safety::StopReason;
use crate::safety::sawyer::{
    RobotFlags, SawyerDecision, SawyerInputs, SawyerMode, SawyerSupervisor,
};

/// The robot's latest joint state as published by the Sawyer task.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotSample {
    /// Joint positions (rad).
    pub q: [f64; 7],
    /// Joint velocities (rad/s).
    pub dq: [f64; 7],
    /// Enabled / e-stop / error at the time of the sample.
    pub flags: RobotFlags,
}

/// The latest force/torque reading as published by the Net F/T task: Fx Fy Fz (N), Tx Ty Tz (N·m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WrenchSample {
    /// Force then torque, sensor frame.
    pub wrench: [f64; 6],
    /// The RDT status word when it reports an error (`None`: healthy, or warning only).
    pub error_status: Option<u32>,
}

/// A joint-velocity command handed from the RT thread to the Sawyer task.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocityCommand {
    /// Joint velocities (rad/s), `right_j0..right_j6`.
    pub velocity: [f64; 7],
}

/// What the RT thread logs per cycle (copied into the ring; the capture thread encodes it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRecord {
    /// Cycle index, from 1.
    pub cycle: u64,
    /// When the cycle's work started (monotonic ns).
    pub now_ns: u64,
    /// The deadline it woke for.
    pub deadline_ns: u64,
    /// Wake-up lateness (ns).
    pub lateness_ns: u64,
    /// Wake-up to command handed over (ns).
    pub compute_ns: u64,
    /// Whole periods skipped before this cycle.
    pub missed_periods: u64,
    /// Time step given to the controller (s).
    pub dt: f64,
    /// Joint positions used.
    pub q: [f64; 7],
    /// Joint velocities used.
    pub dq: [f64; 7],
    /// Wrench used.
    pub wrench: [f64; 6],
    /// Age of the F/T sample (ns; `u64::MAX` never arrived).
    pub netft_age_ns: u64,
    /// Age of the joint state (ns; `u64::MAX` never arrived).
    pub robot_age_ns: u64,
    /// Sequence number of the F/T slot sample.
    pub netft_seq: u64,
    /// Sequence number of the joint-state slot sample.
    pub robot_seq: u64,
    /// The controller's output, when it ran.
    pub output: Option<TransportOutput>,
    /// The command sent to the robot, if any.
    pub sent: Option<[f64; 7]>,
    /// SawyerSupervisor mode after this cycle.
    pub mode: SawyerMode,
    /// A safe stop triggered in this cycle.
    pub triggered: Option<StopReason>,
}

/// The RT thread's ends of every channel.
#[derive(Debug)]
pub struct CycleIo {
    /// Latest F/T sample.
    pub netft: SlotReader<WrenchSample>,
    /// Latest joint state.
    pub robot: SlotReader<RobotSample>,
    /// Command hand-over to the Sawyer task.
    pub command: SlotWriter<VelocityCommand>,
    /// Wakes the Sawyer command sender after a new command (a futex wake: no lock, no
    /// allocation, never blocks).
    pub command_ready: Waker,
    /// Log records to the capture thread.
    pub log: RingWriter<CycleRecord>,
    /// Set by the signal handler (Ctrl-C, SIGTERM).
    pub operator_stop: Arc<AtomicBool>,
}

/// What one cycle did, for the loop's control flow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutcome {
    /// The supervisor has finished its safe stop; the loop should end.
    pub stopped: bool,
    /// A stop triggered in this cycle.
    pub triggered: Option<StopReason>,
}

/// What one cycle reads: the time, the wake-up and the latest sample of every input.
#[derive(Debug, Clone, Copy)]
pub struct CycleInputs {
    /// When the cycle's work started (monotonic ns).
    pub now_ns: u64,
    /// The timer's wake-up.
    pub wake: Wake,
    /// The latest F/T sample.
    pub netft: Stamped<WrenchSample>,
    /// The latest joint state.
    pub robot: Stamped<RobotSample>,
    /// The operator asked to stop (Ctrl-C, SIGTERM).
    pub operator_stop: bool,
}

/// What one cycle decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleStep {
    /// The velocity command to send, if any.
    pub command: Option<[f64; 7]>,
    /// The cycle's record (for the capture).
    pub record: CycleRecord,
    /// The loop's control flow.
    pub outcome: CycleOutcome,
}

/// State of the transport loop across cycles.
#[derive(Debug)]
pub struct TransportLoop {
    controller: TransportController,
    supervisor: SawyerSupervisor,
    stats: LoopStats,
    cycle: u64,
    period_ns: u64,
    prev_deadline_ns: Option<u64>,
    end_of_run_ns: Option<u64>,
    stop_reason: Option<StopReason>,
    /// The robot sample and the command of the last controller step: a cycle that finds the
    /// same joint state again holds that command instead of integrating on it twice.
    last_step: Option<(u64, [f64; 7])>,
    /// Cycles that held the last command on a repeated joint state.
    held_cycles: u64,
}

impl TransportLoop {
    /// A loop with period `period_ns`, ending with a ramp-down at `end_of_run_ns` if given.
    pub fn new(
        controller: TransportController,
        supervisor: SawyerSupervisor,
        period_ns: u64,
        end_of_run_ns: Option<u64>,
    ) -> Self {
        Self {
            controller,
            supervisor,
            stats: LoopStats::new(period_ns),
            cycle: 0,
            period_ns,
            prev_deadline_ns: None,
            end_of_run_ns,
            stop_reason: None,
            last_step: None,
            held_cycles: 0,
        }
    }

    /// Cycles that held the last command because the joint state had not changed since the
    /// last controller step (the I/O threads paused).
    pub fn held_cycles(&self) -> u64 {
        self.held_cycles
    }

    /// Cycles run so far.
    pub fn cycles(&self) -> u64 {
        self.cycle
    }

    /// Timing statistics so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// The first stop reason, once a safe stop was triggered.
    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stop_reason
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &SawyerSupervisor {
        &self.supervisor
    }

    /// The RT thread's cycle after the timer woke with `wake`: reads the slots, runs
    /// [`Self::step_at`], hands the command over, pushes the record. Allocation-free; never
    /// blocks.
    pub fn step(&mut self, io: &mut CycleIo, wake: Wake) -> CycleOutcome {
        let inputs = CycleInputs {
            now_ns: monotonic_ns(),
            wake,
            netft: *io.netft.latest(),
            robot: *io.robot.latest(),
            operator_stop: io.operator_stop.load(Ordering::Relaxed),
        };
        let step = self.step_at(&inputs, monotonic_ns);
        if let Some(velocity) = step.command {
            io.command
                .publish(inputs.now_ns, VelocityCommand { velocity });
            io.command_ready.wake();
        }
        io.log.push(step.record);
        step.outcome
    }

    /// One cycle, pure: `inputs` in, the command and the record out. `clock` reads the time
    /// at the end of the decision, for the record's compute time (the lock-step harness passes
    /// its virtual clock: 0). Allocation-free.
    pub fn step_at(&mut self, inputs: &CycleInputs, clock: impl Fn() -> u64) -> CycleStep {
        let start = inputs.now_ns;
        let wake = inputs.wake;
        let ft = inputs.netft;
        let rb = inputs.robot;
        let netft_age = ft.age_ns(start);
        let robot_age = rb.age_ns(start);
        // Since the last controller step (held cycles included).
        let dt = match self.prev_deadline_ns {
            Some(p) if wake.deadline_ns > p => (wake.deadline_ns - p) as f64 * 1e-9,
            _ => self.period_ns as f64 * 1e-9,
        };
        let supervised = SawyerInputs {
            now_ns: start,
            netft_age_ns: netft_age,
            robot_age_ns: robot_age,
            q: rb.value.q,
            dq: rb.value.dq,
            wrench: ft.value.wrench,
            netft_error: ft.value.error_status,
            robot: rb.value.flags,
            operator_stop: inputs.operator_stop,
            end_of_run: self.end_of_run_ns.is_some_and(|e| start >= e),
        };
        let fault = self.supervisor.check_inputs(&supervised);
        // The same joint state as the last step (the I/O threads paused): stepping again would
        // integrate the same acceleration twice and break the sliding terms' alternation (seen:
        // a 27 ms pause, three equal steps on joint 1, then the roll 1° past its band). Hold
        // the last command, as the robot holds it between commands.
        let held = match self.last_step {
            Some((seq, command)) if seq == rb.seq && fault.is_none() => Some(command),
            _ => None,
        };
        let run_controller = self.supervisor.is_running() && fault.is_none() && held.is_none();
        if run_controller || held.is_none() {
            self.prev_deadline_ns = Some(wake.deadline_ns);
        }
        if held.is_some() && self.supervisor.is_running() {
            self.held_cycles += 1;
        }
        let output = run_controller.then(|| {
            self.controller.step(&TransportInput {
                dt,
                q: Joints::from(rb.value.q),
                dq: Joints::from(rb.value.dq),
                wrench: ft.value.wrench,
                // Which F/T sample this is (the slot's publish count, recorded as netft_seq).
                wrench_seq: Some(ft.seq),
            })
        });
        let command: Option<[f64; 7]> = output.map(|o| o.dq_command.into()).or(held);
        if let (Some(o), true) = (&output, run_controller) {
            self.last_step = Some((rb.seq, o.dq_command.into()));
        }
        let SawyerDecision {
            command: sent,
            triggered,
        } = self
            .supervisor
            // The ramp runs on the loop's deadline grid, not on the jittery wake-up time, so a
            // 0.2 s ramp ends after exactly 0.2 s / period cycles (and replays identically).
            .decide(wake.deadline_ns, fault, command.as_ref());
        if self.stop_reason.is_none() {
            self.stop_reason = triggered;
        }
        let compute_ns = clock().saturating_sub(start);
        let oldest = netft_age
            .unwrap_or(u64::MAX)
            .max(robot_age.unwrap_or(u64::MAX));
        self.stats
            .record(wake.lateness_ns, compute_ns, oldest, wake.missed_periods);
        self.cycle += 1;
        CycleStep {
            command: sent,
            record: CycleRecord {
                cycle: self.cycle,
                now_ns: start,
                deadline_ns: wake.deadline_ns,
                lateness_ns: wake.lateness_ns,
                compute_ns,
                missed_periods: wake.missed_periods,
                dt,
                q: rb.value.q,
                dq: rb.value.dq,
                wrench: ft.value.wrench,
                netft_age_ns: netft_age.unwrap_or(u64::MAX),
                robot_age_ns: robot_age.unwrap_or(u64::MAX),
                netft_seq: ft.seq,
                robot_seq: rb.seq,
                output,
                sent,
                mode: self.supervisor.mode(),
                triggered,
            },
            outcome: CycleOutcome {
                stopped: self.supervisor.is_stopped(),
                triggered,
            },
        }
    }
}
