//! A transport cycle that finds the same joint state as the last controller step (the I/O
//! threads paused) holds the last command instead of integrating on the same state again; the
//! next step then covers both periods.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use bridge::config::SafetyConfig;
use bridge::experiment::transport::cycle::{
    CycleIo, RobotSample, TransportLoop, VelocityCommand, WrenchSample,
};
use bridge::rt::{Wake, latest_value, log_ring, monotonic_ns};
use bridge::safety::sawyer::{RobotFlags, SawyerLimits, SawyerSupervisor};
use controllers::transport::{TransportController, TransportParams};

const PERIOD: u64 = 20_000_000;

#[test]
fn a_repeated_joint_state_holds_the_last_command() {
    let (mut ft_w, ft_r) = latest_value::<WrenchSample>();
    let (mut robot_w, robot_r) = latest_value::<RobotSample>();
    let (cmd_w, mut cmd_r) = latest_value::<VelocityCommand>();
    let (log_w, mut log_r) = log_ring(64);
    let mut io = CycleIo {
        netft: ft_r,
        robot: robot_r,
        command: cmd_w,
        command_ready: bridge::rt::Waker::none(),
        log: log_w,
        operator_stop: Arc::new(AtomicBool::new(false)),
    };
    let limits = SawyerLimits::from_config(&SafetyConfig::default(), PERIOD);
    let mut lp = TransportLoop::new(
        TransportController::new(TransportParams::default()),
        SawyerSupervisor::new(limits),
        PERIOD,
        None,
    );
    let flags = RobotFlags {
        enabled: true,
        stopped: false,
        error: false,
    };
    let home = TransportParams::default().q0;
    let mut deadline = monotonic_ns();
    let wrench = WrenchSample {
        wrench: [6.0, 4.0, 0.0, 0.0, 0.0, 0.1],
        error_status: None,
    };
    let mut records = Vec::new();
    for i in 0..6 {
        deadline += PERIOD;
        let now = monotonic_ns();
        ft_w.publish(now, wrench);
        // Cycle 3 finds no new joint state.
        if i != 3 {
            robot_w.publish(
                now,
                RobotSample {
                    q: home,
                    dq: [0.0; 7],
                    flags,
                },
            );
        }
        lp.step(
            &mut io,
            Wake {
                deadline_ns: deadline,
                lateness_ns: 1_000,
                missed_periods: 0,
            },
        );
        while let Some(r) = log_r.pop() {
            records.push(r);
        }
    }
    assert_eq!(records.len(), 6);
    assert_eq!(lp.held_cycles(), 1);
    let (before, held, after) = (&records[2], &records[3], &records[4]);
    assert!(before.output.is_some() && after.output.is_some());
    assert!(
        held.output.is_none(),
        "the controller did not step on the repeated state"
    );
    let previous: [f64; 7] = before.output.unwrap().dq_command.into();
    assert_eq!(held.sent, Some(previous), "the last command is held");
    assert!(previous.iter().any(|v| *v != 0.0), "the controller acted");
    assert!(
        (after.dt - 0.04).abs() < 1e-9,
        "the next step covers both periods: {}",
        after.dt
    );
    assert!((before.dt - 0.02).abs() < 1e-9);
    assert!(cmd_r.latest().seq >= 6, "a command every cycle");
}
