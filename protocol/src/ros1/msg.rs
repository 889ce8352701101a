//! The ROS 1 messages the bridge exchanges with Intera 5.3, hand-written, with the md5sums
//! `genmsg` computes from their definitions (checked against Debian's `genmsg`/`genpy` output
//! in `protocol/tests/ros1_golden.rs`) and the comment-free definitions sent as TCPROS
//! `message_definition`. The Intera definitions are the files under `protocol/ros1/`.

use super::Ros1Error;
use super::wire::{Reader, Time, Writer};

/// A ROS 1 message type.
pub trait RosMessage: Sized {
    /// `package/Name`.
    const TYPE: &'static str;
    /// The md5sum of the definition (as genmsg computes it).
    const MD5SUM: &'static str;
    /// The full definition with its dependencies (TCPROS `message_definition`).
    const DEFINITION: &'static str;
    /// Serialises the fields.
    fn write(&self, w: &mut Writer<'_>);
    /// Deserialises the fields.
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error>;

    /// Appends the serialised message (without the TCPROS length prefix) to `buf`.
    fn encode(&self, buf: &mut Vec<u8>) {
        self.write(&mut Writer::new(buf));
    }
    /// The serialised message.
    fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }
    /// Decodes exactly one message (trailing bytes are an error).
    fn decode(bytes: &[u8]) -> Result<Self, Ros1Error> {
        let mut r = Reader::new(bytes);
        let m = Self::read(&mut r)?;
        r.finish()?;
        Ok(m)
    }
}

const SEPARATOR: &str =
    "================================================================================\n";

macro_rules! header_dep {
    () => {
        "================================================================================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
    };
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Header {
    /// Sequence number (rospy fills it per publisher).
    pub seq: u32,
    /// Time stamp.
    pub stamp: Time,
    /// Frame.
    pub frame_id: String,
}

impl RosMessage for Header {
    const TYPE: &'static str = "std_msgs/Header";
    const MD5SUM: &'static str = "2176decaecbce78abc3b96ef049fabed";
    const DEFINITION: &'static str = "uint32 seq\ntime stamp\nstring frame_id\n";
    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.seq);
        w.time(self.stamp);
        w.string(&self.frame_id);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self {
            seq: r.u32()?,
            stamp: r.time()?,
            frame_id: r.string()?,
        })
    }
}

/// `sensor_msgs/JointState`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Angles (rad).
    pub position: Vec<f64>,
    /// Velocities (rad/s).
    pub velocity: Vec<f64>,
    /// Efforts (N·m).
    pub effort: Vec<f64>,
}

impl RosMessage for JointState {
    const TYPE: &'static str = "sensor_msgs/JointState";
    const MD5SUM: &'static str = "3066dcd76a6cfaef579bd0f34173e9fd";
    const DEFINITION: &'static str = concat!(
        "Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        header_dep!()
    );
    fn write(&self, w: &mut Writer<'_>) {
        self.header.write(w);
        w.strings(&self.name);
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.effort);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self {
            header: Header::read(r)?,
            name: r.strings()?,
            position: r.f64s()?,
            velocity: r.f64s()?,
            effort: r.f64s()?,
        })
    }
}

/// `intera_core_msgs/JointCommand`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointCommand {
    /// Header (`stamp` = now, as the SDK sets it).
    pub header: Header,
    /// One of the `*_MODE` constants.
    pub mode: i32,
    /// Joint names, `right_j0..right_j6`.
    pub names: Vec<String>,
    /// Angles (rad; position and trajectory modes).
    pub position: Vec<f64>,
    /// Velocities (rad/s; velocity and trajectory modes).
    pub velocity: Vec<f64>,
    /// Accelerations (rad/s²; trajectory mode).
    pub acceleration: Vec<f64>,
    /// Torques (N·m; torque mode).
    pub effort: Vec<f64>,
}

impl JointCommand {
    /// `POSITION_MODE`.
    pub const POSITION_MODE: i32 = 1;
    /// `VELOCITY_MODE`.
    pub const VELOCITY_MODE: i32 = 2;
    /// `TORQUE_MODE`.
    pub const TORQUE_MODE: i32 = 3;
    /// `TRAJECTORY_MODE`.
    pub const TRAJECTORY_MODE: i32 = 4;

    /// Checks what a robot needs: a known mode, names matching the mode's array, finite values.
    pub fn validate(&self) -> Result<(), Ros1Error> {
        let arrays: [(&str, &[f64]); 4] = [
            ("position", &self.position),
            ("velocity", &self.velocity),
            ("acceleration", &self.acceleration),
            ("effort", &self.effort),
        ];
        let used: &[&str] = match self.mode {
            Self::POSITION_MODE => &["position"],
            Self::VELOCITY_MODE => &["velocity"],
            Self::TORQUE_MODE => &["effort"],
            Self::TRAJECTORY_MODE => &["position", "velocity"],
            m => return Err(Ros1Error::Invalid(format!("JointCommand mode {m}"))),
        };
        for (name, values) in arrays {
            if values.iter().any(|v| !v.is_finite()) {
                return Err(Ros1Error::Invalid(format!(
                    "JointCommand {name}: non-finite value"
                )));
            }
            if used.contains(&name) && values.len() != self.names.len() {
                return Err(Ros1Error::Invalid(format!(
                    "JointCommand {name}: {} values for {} names",
                    values.len(),
                    self.names.len()
                )));
            }
        }
        Ok(())
    }
}

impl RosMessage for JointCommand {
    const TYPE: &'static str = "intera_core_msgs/JointCommand";
    const MD5SUM: &'static str = "c8c85922d297da6209a089a906207e5d";
    const DEFINITION: &'static str = concat!(
        include_str!("../../ros1/intera_core_msgs/msg/JointCommand.msg"),
        header_dep!()
    );
    fn write(&self, w: &mut Writer<'_>) {
        self.header.write(w);
        w.i32(self.mode);
        w.strings(&self.names);
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.acceleration);
        w.f64s(&self.effort);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self {
            header: Header::read(r)?,
            mode: r.i32()?,
            names: r.strings()?,
            position: r.f64s()?,
            velocity: r.f64s()?,
            acceleration: r.f64s()?,
            effort: r.f64s()?,
        })
    }
}

/// `intera_core_msgs/RobotAssemblyState`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RobotAssemblyState {
    /// Joints homed.
    pub homed: bool,
    /// Ready.
    pub ready: bool,
    /// Motors enabled.
    pub enabled: bool,
    /// A stop is asserted.
    pub stopped: bool,
    /// An error is present.
    pub error: bool,
    /// Supply voltage low (`lowVoltage`).
    pub low_voltage: bool,
    /// `ESTOP_BUTTON_*`.
    pub estop_button: u8,
    /// `ESTOP_SOURCE_*`.
    pub estop_source: u8,
}

impl RobotAssemblyState {
    /// `ESTOP_BUTTON_UNPRESSED`.
    pub const ESTOP_BUTTON_UNPRESSED: u8 = 0;
    /// `ESTOP_BUTTON_PRESSED`.
    pub const ESTOP_BUTTON_PRESSED: u8 = 1;
    /// `ESTOP_BUTTON_UNKNOWN`.
    pub const ESTOP_BUTTON_UNKNOWN: u8 = 2;
    /// `ESTOP_BUTTON_RELEASED`.
    pub const ESTOP_BUTTON_RELEASED: u8 = 3;
    /// `ESTOP_SOURCE_NONE`.
    pub const ESTOP_SOURCE_NONE: u8 = 0;
    /// `ESTOP_SOURCE_USER`.
    pub const ESTOP_SOURCE_USER: u8 = 1;
    /// `ESTOP_SOURCE_UNKNOWN`.
    pub const ESTOP_SOURCE_UNKNOWN: u8 = 2;
    /// `ESTOP_SOURCE_FAULT`.
    pub const ESTOP_SOURCE_FAULT: u8 = 3;
    /// `ESTOP_SOURCE_ENGINE`.
    pub const ESTOP_SOURCE_ENGINE: u8 = 4;
}

impl RosMessage for RobotAssemblyState {
    const TYPE: &'static str = "intera_core_msgs/RobotAssemblyState";
    const MD5SUM: &'static str = "df79ce5f75a6b23626e9fcdf1cc4d298";
    const DEFINITION: &'static str =
        include_str!("../../ros1/intera_core_msgs/msg/RobotAssemblyState.msg");
    fn write(&self, w: &mut Writer<'_>) {
        for b in [
            self.homed,
            self.ready,
            self.enabled,
            self.stopped,
            self.error,
            self.low_voltage,
        ] {
            w.bool(b);
        }
        w.u8(self.estop_button);
        w.u8(self.estop_source);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self {
            homed: r.bool()?,
            ready: r.bool()?,
            enabled: r.bool()?,
            stopped: r.bool()?,
            error: r.bool()?,
            low_voltage: r.bool()?,
            estop_button: r.u8()?,
            estop_source: r.u8()?,
        })
    }
}

/// `intera_core_msgs/JointLimits`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointLimits {
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Lower angles (rad).
    pub position_lower: Vec<f64>,
    /// Upper angles (rad).
    pub position_upper: Vec<f64>,
    /// Velocity limits (rad/s).
    pub velocity: Vec<f64>,
    /// Acceleration limits (rad/s²).
    pub accel: Vec<f64>,
    /// Effort limits (N·m).
    pub effort: Vec<f64>,
}

impl RosMessage for JointLimits {
    const TYPE: &'static str = "intera_core_msgs/JointLimits";
    const MD5SUM: &'static str = "c4c445eb2c9324525a704c84ca1e7598";
    const DEFINITION: &'static str =
        include_str!("../../ros1/intera_core_msgs/msg/JointLimits.msg");
    fn write(&self, w: &mut Writer<'_>) {
        w.strings(&self.joint_names);
        w.f64s(&self.position_lower);
        w.f64s(&self.position_upper);
        w.f64s(&self.velocity);
        w.f64s(&self.accel);
        w.f64s(&self.effort);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self {
            joint_names: r.strings()?,
            position_lower: r.f64s()?,
            position_upper: r.f64s()?,
            velocity: r.f64s()?,
            accel: r.f64s()?,
            effort: r.f64s()?,
        })
    }
}

/// `std_msgs/Float64`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Float64 {
    /// Value.
    pub data: f64,
}

impl RosMessage for Float64 {
    const TYPE: &'static str = "std_msgs/Float64";
    const MD5SUM: &'static str = "fdb28210bfa9d7c91146260178d9a584";
    const DEFINITION: &'static str = "float64 data\n";
    fn write(&self, w: &mut Writer<'_>) {
        w.f64(self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self { data: r.f64()? })
    }
}

/// `std_msgs/Bool`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Bool {
    /// Value.
    pub data: bool,
}

impl RosMessage for Bool {
    const TYPE: &'static str = "std_msgs/Bool";
    const MD5SUM: &'static str = "8b94c1b53db61fb6aed406028ad6332a";
    const DEFINITION: &'static str = "bool data\n";
    fn write(&self, w: &mut Writer<'_>) {
        w.bool(self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self { data: r.bool()? })
    }
}

/// `std_msgs/Empty`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Empty;

impl RosMessage for Empty {
    const TYPE: &'static str = "std_msgs/Empty";
    const MD5SUM: &'static str = "d41d8cd98f00b204e9800998ecf8427e";
    const DEFINITION: &'static str = "";
    fn write(&self, _w: &mut Writer<'_>) {}
    fn read(_r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self)
    }
}

/// `std_msgs/UInt16`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UInt16 {
    /// Value.
    pub data: u16,
}

impl RosMessage for UInt16 {
    const TYPE: &'static str = "std_msgs/UInt16";
    const MD5SUM: &'static str = "1df79edf208b629fe6b81923a544552d";
    const DEFINITION: &'static str = "uint16 data\n";
    fn write(&self, w: &mut Writer<'_>) {
        w.u16(self.data);
    }
    fn read(r: &mut Reader<'_>) -> Result<Self, Ros1Error> {
        Ok(Self { data: r.u16()? })
    }
}

/// The separator genmsg puts between a definition and each dependency's.
pub const DEFINITION_SEPARATOR: &str = SEPARATOR;
