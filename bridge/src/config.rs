//! The `bridge run` configuration: one TOML file, read through serde and validated at start.
//!
//! Every error names the file, the field (dotted path, e.g. `realtime.period_ms`) and the
//! reason, so an operator can fix it without reading code:
//! `configs/x.toml: realtime.period_ms: must be between 1 and 1000 ms, got 0`.

use std::fmt;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

use controllers::transport::TransportParams;
use serde::{Deserialize, Serialize};

/// A configuration error: which file, which field, why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {field}: {reason}")]
pub struct ConfigError {
    /// The configuration file.
    pub file: String,
    /// Dotted path of the offending field (or `<file>` when the file itself is the problem).
    pub field: String,
    /// What is wrong and what is expected.
    pub reason: String,
}

/// The whole configuration of a `bridge run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The robot (exactly one of `[robot.sawyer]`, `[robot.franka]`).
    pub robot: RobotConfig,
    /// The sensors.
    #[serde(default)]
    pub sensors: SensorsConfig,
    /// The controller (exactly one of `[controller.transport]`, ...).
    pub controller: ControllerConfig,
    /// Real-time thread set-up and period.
    #[serde(default)]
    pub realtime: RealtimeConfig,
    /// Safety limits and staleness budgets.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// What is captured and where.
    #[serde(default)]
    pub capture: CaptureConfig,
}

/// Which robot, with its connection settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum RobotConfig {
    /// Rethink Sawyer through the project's UDP interface (paper B).
    Sawyer(SawyerConfig),
    /// Franka Panda over FCI (paper A; not yet driven by `bridge run`).
    Franka(FrankaConfig),
}

/// `[robot.sawyer]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SawyerConfig {
    /// UDP address of the robot-side relay (or the emulator), `ip:port`.
    pub address: SocketAddr,
    /// Local address to bind (`0.0.0.0:0` = any).
    #[serde(default = "any_addr")]
    pub local: SocketAddr,
    /// JointState publish rate asked of the robot (Hz, 1..=800).
    #[serde(default = "default_joint_rate")]
    pub joint_state_rate_hz: u32,
    /// Robot-side command timeout (s, 0 < t ≤ 1): without commands it holds after this.
    #[serde(default = "default_command_timeout")]
    pub command_timeout_s: f64,
    /// Enable the motors at start if the robot is ready but disabled.
    #[serde(default = "yes")]
    pub enable_on_start: bool,
}

/// `[robot.franka]` (reserved: the handover path is not wired into `bridge run` yet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrankaConfig {
    /// The robot's address.
    pub address: IpAddr,
}

/// `[sensors]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsConfig {
    /// The wrist force/torque sensor.
    pub netft: Option<NetFtConfig>,
}

/// How the Net F/T is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetFtTransport {
    /// RDT over UDP (calibration over TCP).
    Udp,
}

/// `[sensors.netft]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetFtConfig {
    /// Transport (only `udp` so far).
    pub transport: NetFtTransport,
    /// The sensor's IP address (factory default 192.168.1.1).
    pub address: IpAddr,
    /// RDT port (49152).
    #[serde(default = "rdt_port")]
    pub rdt_port: u16,
    /// TCP command port, used for the calibration (49151).
    #[serde(default = "tcp_port")]
    pub tcp_port: u16,
    /// HTTP port (80).
    #[serde(default = "http_port")]
    pub http_port: u16,
    /// RDT rate to set through the web interface before streaming (1..=7000 Hz); omitted: leave.
    pub rate_hz: Option<u32>,
    /// Zero the reading (software bias) once at start, before the loop runs.
    #[serde(default = "yes")]
    pub bias_on_start: bool,
}

/// Which controller runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum ControllerConfig {
    /// Paper B's cooperative transport; every [`TransportParams`] field may be overridden,
    /// the rest keep paper B §8.2 (experiment 1).
    Transport(TransportParams),
}

/// `[realtime]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// Core of the RT thread (omit: no pinning).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority 1..=99 (omit: normal scheduler).
    pub priority: Option<i32>,
    /// `mlockall` the process.
    pub lock_memory: bool,
    /// Period of the Sawyer loop (ms); paper B: 20.
    pub period_ms: f64,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            cpu: Some(1),
            priority: Some(80),
            lock_memory: true,
            period_ms: 20.0,
        }
    }
}

/// `[safety]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Oldest acceptable F/T sample (ms).
    pub netft_max_age_ms: f64,
    /// Oldest acceptable robot joint state, in loop periods.
    pub robot_state_max_age_cycles: f64,
    /// Keep this far inside the joint position limits (rad).
    pub position_margin_rad: f64,
    /// Fraction of the joint velocity limits allowed, measured and commanded (0 < s ≤ 1).
    pub velocity_limit_scale: f64,
    /// Time to ramp the commanded velocity to zero at a safe stop (s, ≤ 0.2 for Sawyer).
    pub ramp_down_s: f64,
    /// Lower joint limits (rad); default the Sawyer URDF's.
    pub position_lower_rad: [f64; 7],
    /// Upper joint limits (rad); default the Sawyer URDF's.
    pub position_upper_rad: [f64; 7],
    /// Joint velocity limits (rad/s); default the Sawyer URDF's.
    pub velocity_limit_rad_s: [f64; 7],
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            netft_max_age_ms: 50.0,
            robot_state_max_age_cycles: 3.0,
            position_margin_rad: 0.05,
            velocity_limit_scale: 0.9,
            ramp_down_s: 0.2,
            position_lower_rad: protocol::sawyer::POSITION_LOWER_RAD,
            position_upper_rad: protocol::sawyer::POSITION_UPPER_RAD,
            velocity_limit_rad_s: protocol::sawyer::VELOCITY_LIMIT_RAD_S,
        }
    }
}

/// What the capture records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CaptureChannel {
    /// `/transport/cycle`: every cycle's inputs, outputs and timing (enough for a replay).
    Cycles,
    /// `/transport/signals`: the controller's internal signals (σ, weights, levels).
    Signals,
    /// `/timing`: RT loop percentiles, once per `timing_every_s`.
    Timing,
}

/// `[capture]`. Safety events and the run information are always recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// Directory or file: a directory gets `run-<unix time>.mcap`.
    pub path: PathBuf,
    /// Channels to record.
    pub channels: Vec<CaptureChannel>,
    /// Period of the `/timing` record (s).
    pub timing_every_s: f64,
    /// Compress chunks with zstd.
    pub compress: bool,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            path: PathBuf::from("captures"),
            channels: vec![
                CaptureChannel::Cycles,
                CaptureChannel::Signals,
                CaptureChannel::Timing,
            ],
            timing_every_s: 1.0,
            compress: true,
        }
    }
}

fn any_addr() -> SocketAddr {
    SocketAddr::from(([0, 0, 0, 0], 0))
}
fn default_joint_rate() -> u32 {
    100
}
fn default_command_timeout() -> f64 {
    protocol::sawyer::DEFAULT_COMMAND_TIMEOUT_S
}
fn yes() -> bool {
    true
}
fn rdt_port() -> u16 {
    protocol::netft::RDT_PORT
}
fn tcp_port() -> u16 {
    protocol::netft::TCP_PORT
}
fn http_port() -> u16 {
    protocol::netft::HTTP_PORT
}

/// A configuration with the text it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedConfig {
    /// Where it was read from.
    pub path: String,
    /// The file verbatim (recorded in the capture's RunInfo).
    pub text: String,
    /// The parsed, validated configuration.
    pub config: Config,
}

/// Reads, parses and validates `path`.
pub fn load(path: &Path) -> Result<LoadedConfig, ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: file.clone(),
        field: "<file>".into(),
        reason: format!("cannot read: {e}"),
    })?;
    let config = parse(&file, &text)?;
    Ok(LoadedConfig {
        path: file,
        text,
        config,
    })
}

/// Parses and validates `text`; `file` names it in errors.
pub fn parse(file: &str, text: &str) -> Result<Config, ConfigError> {
    let config: Config = toml::from_str(text).map_err(|e| {
        let (line, field) = e
            .span()
            .map(|s| field_at(text, s.start))
            .unwrap_or((0, "<file>".into()));
        let at = if line > 0 {
            format!(" (line {line})")
        } else {
            String::new()
        };
        ConfigError {
            file: file.to_owned(),
            field,
            reason: format!("{}{at}", e.message().trim()),
        }
    })?;
    validate(&config).map_err(|(field, reason)| ConfigError {
        file: file.to_owned(),
        field,
        reason,
    })?;
    Ok(config)
}

/// The dotted key at byte `offset` of a TOML text: the enclosing `[table]` plus the line's key.
fn field_at(text: &str, offset: usize) -> (usize, String) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or("");
    let line_no = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = text
        .get(line_start..)
        .and_then(|l| l.lines().next())
        .unwrap_or("");
    let table = before
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_owned());
    let trimmed = line.trim();
    let key = if trimmed.starts_with('[') {
        Some(
            trimmed
                .trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_owned(),
        )
    } else {
        trimmed
            .split_once('=')
            .map(|(k, _)| k.trim().to_owned())
            .map(|k| match &table {
                Some(t) => format!("{t}.{k}"),
                None => k,
            })
    };
    (line_no, key.or(table).unwrap_or_else(|| "<file>".into()))
}

type Invalid = (String, String);

fn bad(field: &str, reason: String) -> Invalid {
    (field.to_owned(), reason)
}

fn positive(field: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be a positive number, got {v}")))
    }
}

/// Checks what serde cannot: ranges, consistency, what `bridge run` supports.
pub fn validate(c: &Config) -> Result<(), Invalid> {
    match &c.robot {
        RobotConfig::Sawyer(s) => {
            if !(1..=800).contains(&s.joint_state_rate_hz) {
                return Err(bad(
                    "robot.sawyer.joint_state_rate_hz",
                    format!("must be 1..=800 Hz, got {}", s.joint_state_rate_hz),
                ));
            }
            if !(s.command_timeout_s > 0.0 && s.command_timeout_s <= 1.0) {
                return Err(bad(
                    "robot.sawyer.command_timeout_s",
                    format!("must be in (0, 1] s, got {}", s.command_timeout_s),
                ));
            }
            let period_s = c.realtime.period_ms / 1000.0;
            if s.command_timeout_s <= period_s {
                return Err(bad(
                    "robot.sawyer.command_timeout_s",
                    format!(
                        "must exceed the loop period ({period_s} s), or the robot holds between commands"
                    ),
                ));
            }
        }
        RobotConfig::Franka(_) => {
            return Err(bad(
                "robot.franka",
                "the Franka/handover path is not supported by `bridge run` yet; use [robot.sawyer]"
                    .into(),
            ));
        }
    }
    let ControllerConfig::Transport(p) = &c.controller;
    if c.sensors.netft.is_none() {
        return Err(bad(
            "sensors.netft",
            "the transport controller needs the wrist force/torque sensor".into(),
        ));
    }
    if let Some(n) = &c.sensors.netft
        && let Some(r) = n.rate_hz
        && !(1..=7000).contains(&r)
    {
        return Err(bad(
            "sensors.netft.rate_hz",
            format!("must be 1..=7000 Hz, got {r}"),
        ));
    }
    positive("controller.transport.ts", p.ts)?;
    for (name, v) in [
        ("f_l0", p.f_l0),
        ("f_gamma0", p.f_gamma0),
        ("u1_plus", p.u1_plus),
        ("u2_plus", p.u2_plus),
        ("u3_plus", p.u3_plus),
        ("k3v", p.k3v),
        ("k4v", p.k4v),
        ("k4p", p.k4p),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(
                &format!("controller.transport.{name}"),
                format!("must be a finite non-negative number, got {v}"),
            ));
        }
    }
    if p.q0.iter().any(|x| !x.is_finite()) {
        return Err(bad(
            "controller.transport.q0",
            "every angle must be finite".into(),
        ));
    }

    let rt = &c.realtime;
    if !(rt.period_ms.is_finite() && (1.0..=1000.0).contains(&rt.period_ms)) {
        return Err(bad(
            "realtime.period_ms",
            format!("must be between 1 and 1000 ms, got {}", rt.period_ms),
        ));
    }
    if let Some(pr) = rt.priority
        && !(1..=99).contains(&pr)
    {
        return Err(bad(
            "realtime.priority",
            format!("SCHED_FIFO priority must be 1..=99, got {pr}"),
        ));
    }
    if let Some(cpu) = rt.cpu
        && cpu >= libc::CPU_SETSIZE as usize
    {
        return Err(bad("realtime.cpu", format!("core {cpu} is out of range")));
    }

    let s = &c.safety;
    positive("safety.netft_max_age_ms", s.netft_max_age_ms)?;
    positive(
        "safety.robot_state_max_age_cycles",
        s.robot_state_max_age_cycles,
    )?;
    if !(s.position_margin_rad.is_finite() && s.position_margin_rad >= 0.0) {
        return Err(bad(
            "safety.position_margin_rad",
            format!("must be ≥ 0, got {}", s.position_margin_rad),
        ));
    }
    if !(s.velocity_limit_scale > 0.0 && s.velocity_limit_scale <= 1.0) {
        return Err(bad(
            "safety.velocity_limit_scale",
            format!(
                "must be in (0, 1] (a fraction of the URDF limits), got {}",
                s.velocity_limit_scale
            ),
        ));
    }
    if !(s.ramp_down_s >= 0.0 && s.ramp_down_s <= 0.2) {
        return Err(bad(
            "safety.ramp_down_s",
            format!(
                "Sawyer's safe stop must reach zero within 0.2 s, got {}",
                s.ramp_down_s
            ),
        ));
    }
    for j in 0..7 {
        let (lo, hi, v) = (
            s.position_lower_rad[j],
            s.position_upper_rad[j],
            s.velocity_limit_rad_s[j],
        );
        if !(lo.is_finite() && hi.is_finite() && lo + 2.0 * s.position_margin_rad < hi) {
            return Err(bad(
                "safety.position_lower_rad",
                format!("joint {j}: lower {lo} + 2 × margin must stay below upper {hi}"),
            ));
        }
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(
                "safety.velocity_limit_rad_s",
                format!("joint {j}: must be positive, got {v}"),
            ));
        }
    }
    let cap = &c.capture;
    positive("capture.timing_every_s", cap.timing_every_s)?;
    if cap.path.as_os_str().is_empty() {
        return Err(bad("capture.path", "must not be empty".into()));
    }
    Ok(())
}

impl Config {
    /// The Sawyer settings (validation guarantees the robot is a Sawyer).
    pub fn sawyer(&self) -> Option<&SawyerConfig> {
        match &self.robot {
            RobotConfig::Sawyer(s) => Some(s),
            RobotConfig::Franka(_) => None,
        }
    }

    /// The transport parameters.
    pub fn transport(&self) -> &TransportParams {
        let ControllerConfig::Transport(p) = &self.controller;
        p
    }

    /// The RT thread set-up.
    pub fn rt_config(&self) -> crate::rt::RtConfig {
        crate::rt::RtConfig {
            cpu: self.realtime.cpu,
            priority: self.realtime.priority,
            lock_memory: self.realtime.lock_memory,
            ..crate::rt::RtConfig::default()
        }
    }

    /// The loop period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        (self.realtime.period_ms * 1e6) as u64
    }
}

impl fmt::Display for NetFtTransport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Udp => "udp",
        })
    }
}
