//! The `bridge run` configuration: one TOML file, read through serde and validated at start.
//!
//! Every error names the file, the field (dotted path, e.g. `realtime.period_ms`) and the
//! reason, so an operator can fix it without reading code:
//! `configs/x.toml: realtime.period_ms: must be between 1 and 1000 ms, got 0`.

use std::fmt;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

use controllers::handover::HandoverParams;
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
    /// Franka Panda over FCI (paper A's handover).
    Franka(FrankaConfig),
}

/// `[robot.sawyer]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SawyerConfig {
    /// `"udp"` (the project's interface, default) or `"ros1"` (Intera's ROS 1 topics).
    #[serde(default)]
    pub transport: SawyerTransport,
    /// UDP address of the robot-side relay (or the emulator), `ip:port` (transport udp).
    #[serde(default)]
    pub address: Option<SocketAddr>,
    /// The robot's ROS master, `http://ROBOT:11311/` (transport ros1).
    #[serde(default)]
    pub master_uri: Option<String>,
    /// The address the robot reaches this PC at (ROS_IP; transport ros1). The node's servers
    /// bind `local`'s address.
    #[serde(default)]
    pub ros_ip: Option<String>,
    /// Intera versions accepted (`HLR_VERSION_STRING` prefixes; transport ros1).
    #[serde(default = "default_intera_versions")]
    pub accept_intera_versions: Vec<String>,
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

/// How the bridge talks to the Sawyer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SawyerTransport {
    /// The project's protobuf UDP interface (`docs/sawyer-udp.md`).
    #[default]
    Udp,
    /// Intera 5.3's ROS 1 topics, the bridge being a ROS node (`docs/protocols/ros1.md`).
    Ros1,
}

fn default_intera_versions() -> Vec<String> {
    drivers::sawyer::ros1_client::SUPPORTED_VERSIONS
        .iter()
        .map(|s| (*s).to_owned())
        .collect()
}

/// Which FCI research-interface version `bridge run` speaks to the Franka.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "VersionSetting", into = "VersionSetting")]
pub enum FrankaVersion {
    /// v5 (Panda, robot system ≥ 4.2.1).
    V5,
    /// v10 (FR3, robot system ≥ 5.9.0).
    V10,
    /// Try v10, fall back to the robot's version.
    Auto,
}

/// The TOML spelling of [`FrankaVersion`]: `5`, `10` or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum VersionSetting {
    /// `5` or `10`.
    Number(i64),
    /// `"auto"` (or `"5"`, `"10"`).
    Name(String),
}

impl TryFrom<VersionSetting> for FrankaVersion {
    type Error = String;
    fn try_from(v: VersionSetting) -> Result<Self, String> {
        match v {
            VersionSetting::Number(5) => Ok(Self::V5),
            VersionSetting::Number(10) => Ok(Self::V10),
            VersionSetting::Name(s) if s == "5" => Ok(Self::V5),
            VersionSetting::Name(s) if s == "10" => Ok(Self::V10),
            VersionSetting::Name(s) if s == "auto" => Ok(Self::Auto),
            other => Err(format!("version must be 5, 10 or \"auto\", got {other:?}")),
        }
    }
}

impl From<FrankaVersion> for VersionSetting {
    fn from(v: FrankaVersion) -> Self {
        match v {
            FrankaVersion::V5 => Self::Number(5),
            FrankaVersion::V10 => Self::Number(10),
            FrankaVersion::Auto => Self::Name("auto".into()),
        }
    }
}

impl From<FrankaVersion> for drivers::franka::VersionChoice {
    fn from(v: FrankaVersion) -> Self {
        match v {
            FrankaVersion::V5 => Self::V5,
            FrankaVersion::V10 => Self::V10,
            FrankaVersion::Auto => Self::Auto,
        }
    }
}

/// `[robot.franka]`: the Panda over FCI, torque control at the robot's 1 kHz.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrankaConfig {
    /// The robot's address: `ip`, `host` or `ip:port` (FCI TCP port, default 1337).
    pub address: String,
    /// Research-interface version: `5`, `10` or `"auto"`.
    #[serde(default = "franka_auto")]
    pub version: FrankaVersion,
    /// Drive the Franka Hand for the grasp and release (paper A §IV).
    #[serde(default = "yes")]
    pub gripper: bool,
    /// The Hand's address (`ip:port`); default the robot's host on port 1338.
    pub gripper_address: Option<String>,
    /// Limit the torque rate to 1000 Nm/s against `tau_J_d` (libfranka's default; keep on).
    #[serde(default = "yes")]
    pub rate_limit: bool,
    /// libfranka's low-pass cutoff on the commanded torque (Hz); ≥ 1000 disables it.
    #[serde(default = "default_cutoff")]
    pub cutoff_frequency_hz: f64,
    /// UDP state timeout (ms): no robot state for this long ends the run.
    #[serde(default = "default_udp_timeout")]
    pub udp_timeout_ms: f64,
}

/// `[sensors]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsConfig {
    /// The wrist force/torque sensor.
    pub netft: Option<NetFtConfig>,
    /// The operator's Xsens MTw Awinda station (paper A).
    pub mtw: Option<MtwConfig>,
}

/// Awinda master: station (AW-A2) or USB dongle (AW-DNG2); both speak the same Xbus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MtwMode {
    /// Awinda station.
    Station,
    /// Awinda USB dongle.
    Dongle,
}

/// `[sensors.mtw]`: the operator's hand orientation from an Awinda station (paper A eq. 18).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MtwConfig {
    /// Serial port of the station (or an emulator's pty link).
    pub port: String,
    /// Baud rate.
    #[serde(default = "default_mtw_baud")]
    pub baud: u32,
    /// Station or dongle.
    #[serde(default = "station")]
    pub mode: MtwMode,
    /// Radio channel 11–25.
    #[serde(default = "default_mtw_channel")]
    pub channel: u8,
    /// MTws to wait for (1–32).
    #[serde(default = "one")]
    pub mtws: usize,
    /// Update rate (Hz); omitted: the highest the MTw count allows.
    pub rate_hz: Option<u16>,
    /// Device id of the MTw on the hand (e.g. `0x00B41000`); omitted: the first that reports.
    pub hand_device_id: Option<u32>,
    /// Seconds to wait for the MTws to join.
    #[serde(default = "default_join_timeout")]
    pub join_timeout_s: f64,
    /// Seconds to keep trying to open the station and start measuring before `bridge run`
    /// gives up (exit code 2, the port and what to check said once); 0: keep trying.
    #[serde(default = "default_mtw_start_timeout")]
    pub start_timeout_s: f64,
    /// Paper A eq. (18) calibration: live samples of the hand MTw, taken while the operator
    /// holds the calibration pose, before the current orientation becomes the reference.
    #[serde(default = "default_calibration_samples")]
    pub calibration_samples: u32,
    /// Fuse the magnetometer in VQF (heading from magnetic north).
    #[serde(default = "yes")]
    pub use_magnetometer: bool,
}

/// How the Net F/T is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetFtTransport {
    /// RDT over UDP (calibration over TCP).
    Udp,
    /// Polled short data over CAN (Net F/T manual §15) through SocketCAN; see [`NetFtCanConfig`].
    Can,
}

/// `[sensors.netft]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetFtConfig {
    /// Transport: `udp` (RDT) or `can` (needs `[sensors.netft.can]`).
    pub transport: NetFtTransport,
    /// The sensor's IP address (factory default 192.168.1.1). Required for `udp`; with `can`,
    /// optional: when set and `[sensors.netft.can]` gives no calibration, READCALINFO is read
    /// from it over TCP.
    pub address: Option<IpAddr>,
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
    /// Zero the reading once at start, before the loop runs (UDP: software bias; CAN: the
    /// device's bias command).
    #[serde(default = "yes")]
    pub bias_on_start: bool,
    /// `[sensors.netft.can]`: the CAN side, with `transport = "can"`.
    pub can: Option<NetFtCanConfig>,
}

/// `[sensors.netft.can]`: the Net F/T on a SocketCAN interface. "CAN Bus" must be selected on
/// the sensor's Communications page; base id and bit rate come from its DIP switches (the
/// interface's bit rate is set with `ip link`, see docs/operations.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetFtCanConfig {
    /// SocketCAN interface (`can0`, or `vcan0` for the emulator).
    pub interface: String,
    /// The sensor's base identifier (DIP switches; 11-bit, `base + 6` ≤ 0x7FF).
    pub base_id: u32,
    /// Short-data requests per second (one at a time: a new request aborts a reply in flight).
    #[serde(default = "default_can_poll_hz")]
    pub poll_hz: u32,
    /// Time to wait for both reply frames before the request counts as timed out (ms); a reply
    /// after it is still that request's sample, up to the horizon ([`Self::horizon_ms`]).
    #[serde(default = "default_can_reply_timeout_ms")]
    pub reply_timeout_ms: f64,
    /// Counts per force unit of the 32-bit data (READCALINFO `countsPerForce`, the web page's
    /// cfgcpf); omitted: READCALINFO over TCP from `address`.
    pub counts_per_force: Option<u32>,
    /// Counts per torque unit (`countsPerTorque`, cfgcpt).
    pub counts_per_torque: Option<u32>,
    /// READCALINFO's `scaleFactors` (Fx..Tz): a short-data count is value × counts-per-unit /
    /// scale factor (as READFT's; **inferred** for CAN).
    pub scale_factors: Option<[u16; 6]>,
    /// Force unit of the calibration (default `N`).
    #[serde(default = "newton")]
    pub force_unit: protocol::netft::ForceUnit,
    /// Torque unit of the calibration (default `NM`).
    #[serde(default = "newton_metre")]
    pub torque_unit: protocol::netft::TorqueUnit,
}

impl NetFtCanConfig {
    /// How long an unanswered request is waited for before it is given up and the next one
    /// sent (ms): the F/T age budget `netft_max_age_ms` less one poll period and two reply
    /// timeouts, the most that keeps a lost request from ageing the F/T data past the budget
    /// (the sample before it: up to a timeout old and a poll period before the request; the
    /// next one: a horizon later and up to a timeout in coming). The longest wait the budget
    /// allows, because the device must answer within it for its replies to be attributed
    /// right: a real box answers in well under a millisecond, the emulator in the TCG VM in up
    /// to tens of milliseconds (docs/netft.md, "Late replies").
    pub fn horizon_ms(&self, netft_max_age_ms: f64) -> f64 {
        netft_max_age_ms - 1000.0 / f64::from(self.poll_hz) - 2.0 * self.reply_timeout_ms
    }

    /// The calibration and scale factors given in the file, when all three are.
    pub fn calibration(&self) -> Option<(protocol::netft::Calibration, [u16; 6])> {
        let cal = protocol::netft::Calibration::new(
            f64::from(self.counts_per_force?),
            f64::from(self.counts_per_torque?),
            self.force_unit,
            self.torque_unit,
        )
        .ok()?;
        Some((cal, self.scale_factors?))
    }
}

/// Which controller runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum ControllerConfig {
    /// Paper B's cooperative transport; every [`TransportParams`] field may be overridden,
    /// the rest keep paper B §8.2 (experiment 1).
    Transport(TransportParams),
    /// Paper A's handover (DNN-AISM); every [`HandoverParams`] field may be overridden, the rest
    /// keep the paper's §VI values.
    Handover(HandoverParams),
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
    /// Hand-orientation (MTw) age beyond which the handover HOLDS its reference (ms).
    pub imu_max_age_ms: f64,
    /// Hand-orientation age beyond which the hold becomes a safe stop (ms).
    pub imu_stop_age_ms: f64,
    /// Limits and safe stop of the Franka (used with `[robot.franka]`).
    pub franka: FrankaSafetyConfig,
}

/// `[safety.franka]`: Panda limits (Franka "Limits for Panda") and the joint-damping safe stop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrankaSafetyConfig {
    /// Lower joint limits (rad).
    pub position_lower_rad: [f64; 7],
    /// Upper joint limits (rad).
    pub position_upper_rad: [f64; 7],
    /// Joint velocity limits (rad/s), scaled by `safety.velocity_limit_scale`.
    pub velocity_limit_rad_s: [f64; 7],
    /// Largest commanded |torque| per joint (N·m), gravity excluded.
    pub torque_limit_nm: [f64; 7],
    /// Torque-rate limit the sent torque is held to (N·m/s; the robot's is 1000).
    pub torque_rate_limit_nm_s: f64,
    /// Safe stop: joint damping `τ = −K_d q̇` (N·m·s/rad per joint).
    pub damping_nm_s_rad: [f64; 7],
    /// The damping ends (motion finished, robot idles) once every |q̇| is below this (rad/s)...
    pub stop_velocity_rad_s: f64,
    /// ... or after this long (s).
    pub stop_timeout_s: f64,
}

impl Default for FrankaSafetyConfig {
    fn default() -> Self {
        use drivers::franka::physics as p;
        Self {
            position_lower_rad: p::Q_MIN,
            position_upper_rad: p::Q_MAX,
            velocity_limit_rad_s: p::DQ_MAX,
            torque_limit_nm: p::TAU_MAX,
            torque_rate_limit_nm_s: p::DTAU_MAX,
            damping_nm_s_rad: [10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 1.0],
            stop_velocity_rad_s: 0.02,
            stop_timeout_s: 2.0,
        }
    }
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
            imu_max_age_ms: 100.0,
            imu_stop_age_ms: 1000.0,
            franka: FrankaSafetyConfig::default(),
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
fn one() -> usize {
    1
}
fn franka_auto() -> FrankaVersion {
    FrankaVersion::Auto
}
fn default_cutoff() -> f64 {
    drivers::franka::rate_limit::DEFAULT_CUTOFF_FREQUENCY
}
fn default_udp_timeout() -> f64 {
    100.0
}
fn default_mtw_baud() -> u32 {
    921_600
}
fn station() -> MtwMode {
    MtwMode::Station
}
fn default_mtw_channel() -> u8 {
    19
}
fn default_join_timeout() -> f64 {
    10.0
}
fn default_mtw_start_timeout() -> f64 {
    20.0
}
fn default_calibration_samples() -> u32 {
    100
}
fn default_can_poll_hz() -> u32 {
    1000
}
fn default_can_reply_timeout_ms() -> f64 {
    5.0
}
fn newton() -> protocol::netft::ForceUnit {
    protocol::netft::ForceUnit::N
}
fn newton_metre() -> protocol::netft::TorqueUnit {
    protocol::netft::TorqueUnit::NM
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
    match c.experiment()? {
        Experiment::Transport(t) => validate_transport(c, t),
        Experiment::Handover(h) => {
            validate_franka(c, h)?;
            validate_common(c)
        }
    }
}

/// Checks of `[robot.sawyer]`, `[sensors.netft]` and `[controller.transport]`.
fn validate_transport(c: &Config, t: TransportSetup<'_>) -> Result<(), Invalid> {
    let (s, n, p) = (t.sawyer, t.netft, t.params);
    match s.transport {
        SawyerTransport::Udp if s.address.is_none() => {
            return Err(bad(
                "robot.sawyer.address",
                "transport = \"udp\" needs the relay's address, e.g. \"192.168.1.10:45000\"".into(),
            ));
        }
        SawyerTransport::Ros1 => {
            let uri = s.master_uri.as_deref().unwrap_or_default();
            if !uri.starts_with("http://") {
                return Err(bad(
                    "robot.sawyer.master_uri",
                    format!(
                        "transport = \"ros1\" needs the robot's ROS_MASTER_URI, e.g. \"http://192.168.1.10:11311/\", got {uri:?}"
                    ),
                ));
            }
            if s.ros_ip.as_deref().is_none_or(str::is_empty) {
                return Err(bad(
                    "robot.sawyer.ros_ip",
                    "transport = \"ros1\" needs the address the robot reaches this PC at (ROS_IP)"
                        .into(),
                ));
            }
            if s.joint_state_rate_hz > u32::from(u16::MAX) {
                return Err(bad(
                    "robot.sawyer.joint_state_rate_hz",
                    "must fit a UInt16".into(),
                ));
            }
        }
        SawyerTransport::Udp => {}
    }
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
    validate_netft(n)?;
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
    validate_common(c)?;
    if let Some(can) = c.sensors.netft.as_ref().and_then(|n| n.can.as_ref())
        && c.sensors.netft.as_ref().map(|n| n.transport) == Some(NetFtTransport::Can)
        && can.horizon_ms(c.safety.netft_max_age_ms) < can.reply_timeout_ms
    {
        return Err(bad(
            "safety.netft_max_age_ms",
            format!(
                "with the Net F/T on CAN the budget must leave a horizon of at least one reply timeout after one poll period and two reply timeouts ({} ms for poll_hz {} and reply_timeout_ms {}), got {}",
                1000.0 / f64::from(can.poll_hz) + 3.0 * can.reply_timeout_ms,
                can.poll_hz,
                can.reply_timeout_ms,
                c.safety.netft_max_age_ms
            ),
        ));
    }
    // T_s is the loop period (paper B §8.2 ii); the controller's integrators step by at most T_s.
    let period_s = c.realtime.period_ms / 1000.0;
    if (p.ts - period_s).abs() > 1e-9 {
        return Err(bad(
            "controller.transport.ts",
            format!(
                "must equal the loop period realtime.period_ms ({period_s} s), got {} s",
                p.ts
            ),
        ));
    }
    Ok(())
}

fn validate_netft(n: &NetFtConfig) -> Result<(), Invalid> {
    if let Some(r) = n.rate_hz
        && !(1..=7000).contains(&r)
    {
        return Err(bad(
            "sensors.netft.rate_hz",
            format!("must be 1..=7000 Hz, got {r}"),
        ));
    }
    match n.transport {
        NetFtTransport::Udp => {
            if n.address.is_none() {
                return Err(bad(
                    "sensors.netft.address",
                    "the sensor's IP address is required with transport = \"udp\"".into(),
                ));
            }
            if n.can.is_some() {
                return Err(bad(
                    "sensors.netft.can",
                    "only used with transport = \"can\"".into(),
                ));
            }
        }
        NetFtTransport::Can => {
            let Some(can) = &n.can else {
                return Err(bad(
                    "sensors.netft.can",
                    "transport = \"can\" needs [sensors.netft.can] (interface, base_id)".into(),
                ));
            };
            if can.interface.is_empty() || can.interface.len() >= 16 {
                return Err(bad(
                    "sensors.netft.can.interface",
                    format!(
                        "must be an interface name of 1–15 characters, got {:?}",
                        can.interface
                    ),
                ));
            }
            if can.base_id + 6 > 0x7FF {
                return Err(bad(
                    "sensors.netft.can.base_id",
                    format!(
                        "base_id + 6 must be an 11-bit id (≤ 0x7FF), got {:#x}",
                        can.base_id
                    ),
                ));
            }
            if !(1..=4000).contains(&can.poll_hz) {
                return Err(bad(
                    "sensors.netft.can.poll_hz",
                    format!(
                        "must be 1..=4000 Hz (3 frames per sample at ≤ 1 Mbit/s), got {}",
                        can.poll_hz
                    ),
                ));
            }
            if !(can.reply_timeout_ms.is_finite()
                && can.reply_timeout_ms > 0.0
                && can.reply_timeout_ms <= 1000.0)
            {
                return Err(bad(
                    "sensors.netft.can.reply_timeout_ms",
                    format!("must be in (0, 1000] ms, got {}", can.reply_timeout_ms),
                ));
            }
            let given = [
                can.counts_per_force.is_some(),
                can.counts_per_torque.is_some(),
                can.scale_factors.is_some(),
            ];
            if given.contains(&true) && given.contains(&false) {
                return Err(bad(
                    "sensors.netft.can",
                    "give counts_per_force, counts_per_torque and scale_factors together, or none (then READCALINFO is read from address)".into(),
                ));
            }
            if given == [true; 3] && can.calibration().is_none() {
                return Err(bad(
                    "sensors.netft.can.counts_per_force",
                    "counts per unit must be positive".into(),
                ));
            }
            if can.scale_factors.is_some_and(|sf| sf.contains(&0)) {
                return Err(bad(
                    "sensors.netft.can.scale_factors",
                    "every scale factor must be positive".into(),
                ));
            }
            if given == [false; 3] && n.address.is_none() {
                return Err(bad(
                    "sensors.netft.can",
                    "no calibration: give counts_per_force, counts_per_torque and scale_factors, or the sensor's address to read READCALINFO from".into(),
                ));
            }
        }
    }
    Ok(())
}

fn finite_positive_joints(field: &str, v: &[f64; 7]) -> Result<(), Invalid> {
    match v.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
        Some(j) => Err(bad(
            field,
            format!("joint {j}: must be a positive number, got {}", v[j]),
        )),
        None => Ok(()),
    }
}

/// Checks of `[robot.franka]`, `[sensors.mtw]`, `[controller.handover]` and `[safety.franka]`.
fn validate_franka(c: &Config, setup: HandoverSetup<'_>) -> Result<(), Invalid> {
    let (f, m, h) = (setup.franka, setup.mtw, setup.params);
    if f.address.trim().is_empty() {
        return Err(bad("robot.franka.address", "must not be empty".into()));
    }
    if !(f.cutoff_frequency_hz.is_finite() && f.cutoff_frequency_hz > 0.0) {
        return Err(bad(
            "robot.franka.cutoff_frequency_hz",
            format!(
                "must be a positive number (≥ 1000 disables the filter), got {}",
                f.cutoff_frequency_hz
            ),
        ));
    }
    if !(f.udp_timeout_ms.is_finite() && (2.0..=1000.0).contains(&f.udp_timeout_ms)) {
        return Err(bad(
            "robot.franka.udp_timeout_ms",
            format!("must be 2..=1000 ms, got {}", f.udp_timeout_ms),
        ));
    }
    if m.port.trim().is_empty() {
        return Err(bad("sensors.mtw.port", "must not be empty".into()));
    }
    if m.baud == 0 {
        return Err(bad("sensors.mtw.baud", "must be positive".into()));
    }
    if !(11..=25).contains(&m.channel) {
        return Err(bad(
            "sensors.mtw.channel",
            format!(
                "the Awinda radio channel must be 11..=25, got {}",
                m.channel
            ),
        ));
    }
    let Some(max_rate) = drivers::xsens::driver::max_update_rate(m.mtws) else {
        return Err(bad(
            "sensors.mtw.mtws",
            format!("must be 1..=32 MTws, got {}", m.mtws),
        ));
    };
    if let Some(r) = m.rate_hz
        && !(1..=max_rate).contains(&r)
    {
        return Err(bad(
            "sensors.mtw.rate_hz",
            format!("{} MTw(s) allow at most {max_rate} Hz, got {r}", m.mtws),
        ));
    }
    positive("sensors.mtw.join_timeout_s", m.join_timeout_s)?;
    if !(m.start_timeout_s.is_finite() && m.start_timeout_s >= 0.0) {
        return Err(bad(
            "sensors.mtw.start_timeout_s",
            format!(
                "must be 0 (keep trying) or a positive number, got {}",
                m.start_timeout_s
            ),
        ));
    }
    if m.calibration_samples == 0 {
        return Err(bad(
            "sensors.mtw.calibration_samples",
            "must be at least 1 (paper A eq. 18 needs a calibration pose)".into(),
        ));
    }
    for (name, v) in [
        ("nu", h.nu),
        ("pinv_damping", h.pinv_damping),
        ("max_reference_step", h.max_reference_step),
        ("position_tolerance", h.position_tolerance),
        ("orientation_tolerance", h.orientation_tolerance),
        ("reach_dwell", h.reach_dwell),
        ("joint_tolerance", h.joint_tolerance),
        ("place_dwell", h.place_dwell),
        ("gripper_timeout", h.gripper_timeout),
        ("imu_max_age", h.imu_max_age),
        ("grasp_width", h.grasp_width),
        ("grasp_epsilon", h.grasp_epsilon),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(
                &format!("controller.handover.{name}"),
                format!("must be a finite non-negative number, got {v}"),
            ));
        }
    }
    if h.hand_position
        .iter()
        .chain(h.q_place.iter())
        .any(|x| !x.is_finite())
        || h.r_calib.iter().flatten().any(|x| !x.is_finite())
    {
        return Err(bad(
            "controller.handover",
            "hand_position, q_place and r_calib must be finite".into(),
        ));
    }
    let s = &c.safety;
    positive("safety.imu_max_age_ms", s.imu_max_age_ms)?;
    if !(s.imu_stop_age_ms.is_finite() && s.imu_stop_age_ms > s.imu_max_age_ms) {
        return Err(bad(
            "safety.imu_stop_age_ms",
            format!(
                "must exceed safety.imu_max_age_ms ({} ms: hold first, then stop), got {}",
                s.imu_max_age_ms, s.imu_stop_age_ms
            ),
        ));
    }
    let fs = &s.franka;
    finite_positive_joints(
        "safety.franka.velocity_limit_rad_s",
        &fs.velocity_limit_rad_s,
    )?;
    finite_positive_joints("safety.franka.torque_limit_nm", &fs.torque_limit_nm)?;
    finite_positive_joints("safety.franka.damping_nm_s_rad", &fs.damping_nm_s_rad)?;
    for j in 0..7 {
        let (lo, hi) = (fs.position_lower_rad[j], fs.position_upper_rad[j]);
        if !(lo.is_finite() && hi.is_finite() && lo + 2.0 * s.position_margin_rad < hi) {
            return Err(bad(
                "safety.franka.position_lower_rad",
                format!("joint {j}: lower {lo} + 2 × margin must stay below upper {hi}"),
            ));
        }
    }
    if !(fs.torque_rate_limit_nm_s > 0.0 && fs.torque_rate_limit_nm_s <= 1000.0) {
        return Err(bad(
            "safety.franka.torque_rate_limit_nm_s",
            format!(
                "must be in (0, 1000] N·m/s (the robot's limit), got {}",
                fs.torque_rate_limit_nm_s
            ),
        ));
    }
    positive("safety.franka.stop_velocity_rad_s", fs.stop_velocity_rad_s)?;
    positive("safety.franka.stop_timeout_s", fs.stop_timeout_s)?;
    Ok(())
}

/// Real-time, safety and capture checks shared by every robot.
fn validate_common(c: &Config) -> Result<(), Invalid> {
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

/// The experiment of a validated configuration: one of the two robot, sensor and controller
/// combinations `bridge` runs. A Sawyer with the handover controller cannot be expressed.
#[derive(Debug, Clone, Copy)]
pub enum Experiment<'a> {
    /// Paper B's cooperative transport: a Sawyer, the wrist Net F/T, the transport controller.
    Transport(TransportSetup<'a>),
    /// Paper A's handover: a Franka Panda, the MTw station, the handover controller.
    Handover(HandoverSetup<'a>),
}

/// What the transport experiment runs on.
#[derive(Debug, Clone, Copy)]
pub struct TransportSetup<'a> {
    /// `[robot.sawyer]`.
    pub sawyer: &'a SawyerConfig,
    /// `[sensors.netft]`.
    pub netft: &'a NetFtConfig,
    /// `[controller.transport]`.
    pub params: &'a TransportParams,
}

/// What the handover experiment runs on.
#[derive(Debug, Clone, Copy)]
pub struct HandoverSetup<'a> {
    /// `[robot.franka]`.
    pub franka: &'a FrankaConfig,
    /// `[sensors.mtw]`.
    pub mtw: &'a MtwConfig,
    /// `[controller.handover]`.
    pub params: &'a HandoverParams,
}

impl Config {
    /// The transport experiment's setup, or why this configuration is not one.
    pub fn transport_setup(&self) -> Result<TransportSetup<'_>, String> {
        match self.experiment() {
            Ok(Experiment::Transport(t)) => Ok(t),
            Ok(Experiment::Handover(_)) => Err(
                "the configuration describes paper A's handover ([robot.franka]), not the transport"
                    .into(),
            ),
            Err((field, reason)) => Err(format!("{field}: {reason}")),
        }
    }

    /// The handover experiment's setup, or why this configuration is not one.
    pub fn handover_setup(&self) -> Result<HandoverSetup<'_>, String> {
        match self.experiment() {
            Ok(Experiment::Handover(h)) => Ok(h),
            Ok(Experiment::Transport(_)) => Err(
                "the configuration describes paper B's transport ([robot.sawyer]), not the handover"
                    .into(),
            ),
            Err((field, reason)) => Err(format!("{field}: {reason}")),
        }
    }
}

impl LoadedConfig {
    /// The typed experiment (see [`Config::experiment`]), its error naming this file.
    pub fn experiment(&self) -> Result<Experiment<'_>, ConfigError> {
        self.config
            .experiment()
            .map_err(|(field, reason)| ConfigError {
                file: self.path.clone(),
                field,
                reason,
            })
    }
}

impl Config {
    /// The Sawyer settings (validation guarantees the robot is a Sawyer).
    pub fn sawyer(&self) -> Option<&SawyerConfig> {
        match &self.robot {
            RobotConfig::Sawyer(s) => Some(s),
            RobotConfig::Franka(_) => None,
        }
    }

    /// The transport parameters, if the controller is the transport.
    pub fn transport(&self) -> Option<&TransportParams> {
        match &self.controller {
            ControllerConfig::Transport(p) => Some(p),
            ControllerConfig::Handover(_) => None,
        }
    }

    /// The experiment this configuration describes, or the field that makes its combination of
    /// robot, sensors and controller one that `bridge` does not run.
    pub fn experiment(&self) -> Result<Experiment<'_>, (String, String)> {
        match (&self.robot, &self.controller) {
            (RobotConfig::Sawyer(sawyer), ControllerConfig::Transport(params)) => {
                let Some(netft) = &self.sensors.netft else {
                    return Err(bad(
                        "sensors.netft",
                        "the transport controller needs the wrist force/torque sensor".into(),
                    ));
                };
                Ok(Experiment::Transport(TransportSetup {
                    sawyer,
                    netft,
                    params,
                }))
            }
            (RobotConfig::Franka(franka), ControllerConfig::Handover(params)) => {
                let Some(mtw) = &self.sensors.mtw else {
                    return Err(bad(
                        "sensors.mtw",
                        "the handover controller needs the operator's MTw (Awinda station)".into(),
                    ));
                };
                Ok(Experiment::Handover(HandoverSetup {
                    franka,
                    mtw,
                    params,
                }))
            }
            (RobotConfig::Sawyer(_), ControllerConfig::Handover(_)) => Err(bad(
                "controller.handover",
                "the handover controller is not supported on [robot.sawyer]; use [robot.franka]"
                    .into(),
            )),
            (RobotConfig::Franka(_), ControllerConfig::Transport(_)) => Err(bad(
                "robot.franka",
                "the transport controller is not supported on the Franka; use \
                 [controller.handover] with [sensors.mtw]"
                    .into(),
            )),
        }
    }

    /// The Franka settings, if the robot is a Franka.
    pub fn franka(&self) -> Option<&FrankaConfig> {
        match &self.robot {
            RobotConfig::Franka(f) => Some(f),
            RobotConfig::Sawyer(_) => None,
        }
    }

    /// The handover parameters, if the controller is the handover.
    pub fn handover(&self) -> Option<&HandoverParams> {
        match &self.controller {
            ControllerConfig::Handover(p) => Some(p),
            ControllerConfig::Transport(_) => None,
        }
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
            Self::Can => "can",
        })
    }
}
