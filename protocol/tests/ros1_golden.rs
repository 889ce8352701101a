//! The ROS 1 messages serialise byte for byte like Debian's genpy, and their md5sums equal
//! genmsg's (and the values read from the Intera 5.3 sources, spec `intera_ros1.md` §2).
//! Golden file: `data/ros1_golden.txt`, made by `scripts/peers/ros1/golden.py` (how: its
//! first line); `drivers/tests/ros1_interop.rs` regenerates it with genpy and compares.

use protocol::ros1::msg::*;
use protocol::ros1::wire::Time;

const GOLDEN: &str = include_str!("data/ros1_golden.txt");

fn golden(kind: &str, key: &str) -> String {
    GOLDEN
        .lines()
        .filter_map(|l| {
            let mut p = l.splitn(3, ' ');
            match (p.next(), p.next(), p.next()) {
                (Some(k), Some(n), v) if k == kind && n == key => Some(v.unwrap_or("").to_owned()),
                _ => None,
            }
        })
        .next()
        .unwrap_or_else(|| panic!("{kind} {key} missing from the golden file"))
}

fn arm() -> Vec<String> {
    (0..7).map(|i| format!("right_j{i}")).collect()
}

fn check<M: RosMessage + PartialEq + std::fmt::Debug>(name: &str, m: &M) {
    let bytes = m.to_bytes();
    assert_eq!(hex::encode(&bytes), golden("case", name), "{name} bytes");
    assert_eq!(&M::decode(&bytes).unwrap(), m, "{name} round trip");
}

#[test]
fn md5sums_match_genmsg_and_the_intera_sources() {
    // The values of the spec's table (read from intera_common 5.3.0 and computed by genmsg).
    let spec = [
        (
            Header::TYPE,
            Header::MD5SUM,
            "2176decaecbce78abc3b96ef049fabed",
        ),
        (
            JointState::TYPE,
            JointState::MD5SUM,
            "3066dcd76a6cfaef579bd0f34173e9fd",
        ),
        (
            JointCommand::TYPE,
            JointCommand::MD5SUM,
            "c8c85922d297da6209a089a906207e5d",
        ),
        (
            RobotAssemblyState::TYPE,
            RobotAssemblyState::MD5SUM,
            "df79ce5f75a6b23626e9fcdf1cc4d298",
        ),
        (
            JointLimits::TYPE,
            JointLimits::MD5SUM,
            "c4c445eb2c9324525a704c84ca1e7598",
        ),
        (
            Float64::TYPE,
            Float64::MD5SUM,
            "fdb28210bfa9d7c91146260178d9a584",
        ),
        (Bool::TYPE, Bool::MD5SUM, "8b94c1b53db61fb6aed406028ad6332a"),
        (
            Empty::TYPE,
            Empty::MD5SUM,
            "d41d8cd98f00b204e9800998ecf8427e",
        ),
        (
            UInt16::TYPE,
            UInt16::MD5SUM,
            "1df79edf208b629fe6b81923a544552d",
        ),
    ];
    for (ty, ours, expected) in spec {
        assert_eq!(ours, expected, "{ty} against the spec");
        assert_eq!(ours, golden("md5", ty), "{ty} against genmsg");
    }
}

#[test]
fn messages_serialise_like_genpy() {
    check(
        "header",
        &Header {
            seq: 7,
            stamp: Time {
                secs: 1_700_000_000,
                nsecs: 123_456_789,
            },
            frame_id: "base".into(),
        },
    );
    let mut names = arm();
    names.push("head_pan".into());
    check(
        "joint_state",
        &JointState {
            header: Header {
                seq: 42,
                stamp: Time { secs: 5, nsecs: 6 },
                frame_id: String::new(),
            },
            name: names,
            position: (0..8).map(|i| 0.125 * f64::from(i) - 0.5).collect(),
            velocity: (0..8).map(|i| -0.25 * f64::from(i)).collect(),
            effort: (0..8).map(|i| 1.5 * f64::from(i)).collect(),
        },
    );
    check(
        "joint_command_velocity",
        &JointCommand {
            header: Header {
                seq: 0,
                stamp: Time {
                    secs: 1_766_300_000,
                    nsecs: 500_000_000,
                },
                frame_id: String::new(),
            },
            mode: JointCommand::VELOCITY_MODE,
            names: arm(),
            velocity: vec![0.01, -0.02, 0.03, -0.04, 0.05, -0.06, 0.07],
            ..JointCommand::default()
        },
    );
    check(
        "joint_command_position",
        &JointCommand {
            mode: JointCommand::POSITION_MODE,
            names: arm()[..2].to_vec(),
            position: vec![1.0, -1.0],
            ..JointCommand::default()
        },
    );
    check(
        "robot_state",
        &RobotAssemblyState {
            homed: true,
            ready: true,
            enabled: false,
            stopped: true,
            error: false,
            low_voltage: true,
            estop_button: RobotAssemblyState::ESTOP_BUTTON_RELEASED,
            estop_source: RobotAssemblyState::ESTOP_SOURCE_USER,
        },
    );
    check(
        "joint_limits",
        &JointLimits {
            joint_names: arm()[..2].to_vec(),
            position_lower: vec![-3.0, -3.8],
            position_upper: vec![3.0, 2.2],
            velocity: vec![1.74, 1.328],
            accel: vec![10.0, 8.0],
            effort: vec![80.0, 80.0],
        },
    );
    check("float64", &Float64 { data: 0.2 });
    check("bool", &Bool { data: true });
    check("empty", &Empty);
    check("uint16", &UInt16 { data: 500 });
}

#[test]
fn definitions_are_the_comment_free_sources() {
    // The md5sums above are genmsg's over exactly these files (golden.py used them).
    assert!(JointCommand::DEFINITION.starts_with("Header header\nint32 mode\n"));
    assert!(JointCommand::DEFINITION.contains("\nMSG: std_msgs/Header\nuint32 seq\n"));
    assert!(
        RobotAssemblyState::DEFINITION
            .contains("uint8 estop_button\nuint8 ESTOP_BUTTON_UNPRESSED=0\n")
    );
    assert!(!JointState::DEFINITION.contains('#'));
}
