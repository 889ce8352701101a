//! `bridge recover --config FILE`: the operator's recovery after a robot reflex (libfranka's
//! `automaticErrorRecovery`). A Franka that reflexed (e.g. `communication_constraints_violation`
//! after 20 missed commands) keeps its errors and refuses every Move, also for a new
//! connection, until this is sent; `bridge run` refuses to start on a robot that is not idle.

use anyhow::{Context as _, Result, bail};
use drivers::franka::{Client, ClientConfig};
use protocol::fci::RobotMode;
use serde::Serialize;

use crate::config::Config;

/// What the recovery found and left.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecoverReport {
    /// Robot mode before (`"Idle"`, `"Reflex"`, ...).
    pub mode_before: String,
    /// Error flags before.
    pub errors_before: Vec<String>,
    /// Whether AutomaticErrorRecovery was sent (not when the robot was already idle).
    pub recovery_sent: bool,
    /// Robot mode after.
    pub mode_after: String,
    /// Error flags after.
    pub errors_after: Vec<String>,
}

impl RecoverReport {
    /// The robot idles without errors.
    pub fn recovered(&self) -> bool {
        self.mode_after == format!("{:?}", RobotMode::Idle) && self.errors_after.is_empty()
    }

    /// One line for the terminal.
    pub fn summary_text(&self) -> String {
        format!(
            "robot mode {} (errors: {}) → {}{} (errors: {})",
            self.mode_before,
            join(&self.errors_before),
            if self.recovery_sent {
                "automatic error recovery → "
            } else {
                "nothing to recover → "
            },
            self.mode_after,
            join(&self.errors_after)
        )
    }
}

fn join(v: &[String]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// Connects to the configuration's Franka, sends AutomaticErrorRecovery if the robot is not
/// idle, and reports the robot mode before and after.
pub fn recover(cfg: &Config) -> Result<RecoverReport> {
    let Some(f) = cfg.franka() else {
        bail!("bridge recover needs a [robot.franka] configuration");
    };
    let ccfg = ClientConfig {
        version: f.version.into(),
        ..ClientConfig::default()
    };
    let mut client = Client::connect(&f.address, ccfg)
        .with_context(|| format!("connecting to the Franka at {}", f.address))?;
    let names = |e: &protocol::fci::Errors| e.names().map(str::to_owned).collect::<Vec<_>>();
    let before = client
        .read_once()
        .context("reading the robot state")?
        .clone();
    let mut report = RecoverReport {
        mode_before: format!("{:?}", before.robot_mode),
        errors_before: names(&before.errors),
        recovery_sent: false,
        mode_after: format!("{:?}", before.robot_mode),
        errors_after: names(&before.errors),
    };
    if before.robot_mode == RobotMode::Idle && before.errors.is_empty() {
        return Ok(report);
    }
    client
        .automatic_error_recovery()
        .context("automatic error recovery")?;
    report.recovery_sent = true;
    let after = client.read_once().context("reading the robot state")?;
    report.mode_after = format!("{:?}", after.robot_mode);
    report.errors_after = names(&after.errors);
    Ok(report)
}
