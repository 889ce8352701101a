//! Golden protobuf bytes for the Sawyer-style UDP interface (hand-encoded from
//! `proto/sawyer.proto`), and the validation errors a receiver relies on.

use protocol::sawyer::datagram::Body;
use protocol::sawyer::*;

fn h(s: &str) -> Vec<u8> {
    hex::decode(s.replace(' ', "")).unwrap()
}

fn stamped(sequence: u64, monotonic_ns: u64, wall_clock_ns: i64, body: Body) -> Datagram {
    Datagram {
        sequence,
        sent: Some(Timestamp {
            monotonic_ns,
            wall_clock_ns,
        }),
        body: Some(body),
    }
}

#[test]
fn enable_request_bytes() {
    // 08 01 (sequence 1) | 12 03 08 e8 07 (sent.monotonic_ns 1000) | 6a 00 (enable, field 13).
    let bytes = h("08 01 12 03 08 e8 07 6a 00");
    let d = stamped(1, 1000, 0, Body::Enable(EnableRequest {}));
    assert_eq!(decode_datagram(&bytes), Ok(d.clone()));
    assert_eq!(encode_datagram_to_vec(&d).unwrap(), bytes);
}

#[test]
fn velocity_command_bytes() {
    // 52 16: joint_command (field 10), 22 bytes: mode 2, names ["right_j0"], velocity [0.5].
    let bytes = h("08ac02 12021001 5216 0802 1208 72696768745f6a30 2208 000000000000e03f");
    let d = stamped(
        300,
        0,
        1,
        Body::JointCommand(JointCommand {
            mode: Mode::Velocity as i32,
            names: vec!["right_j0".into()],
            velocity: vec![0.5],
            ..Default::default()
        }),
    );
    assert_eq!(decode_datagram(&bytes), Ok(d.clone()));
    assert_eq!(encode_datagram_to_vec(&d).unwrap(), bytes);
    let mut small = [0u8; 10];
    assert_eq!(
        encode_datagram(&d, &mut small),
        Err(SawyerError::BufferTooSmall {
            needed: bytes.len(),
            available: 10
        })
    );
}

#[test]
fn robot_state_and_settings_bytes() {
    // enabled, estop_button RELEASED (3), estop_source USER (1).
    let bytes = h("0807 1200 6206 1801 3803 4001");
    let d = stamped(
        7,
        0,
        0,
        Body::RobotState(RobotState {
            enabled: true,
            estop_button: EstopButton::Released as i32,
            estop_source: EstopSource::User as i32,
            ..Default::default()
        }),
    );
    assert_eq!(decode_datagram(&bytes), Ok(d.clone()));
    assert_eq!(encode_datagram_to_vec(&d).unwrap(), bytes);

    // set_publish_rate (field 18, key 0x92 0x01) 800 Hz.
    let bytes = h("080c 12040801 1001 9201 03 08a006");
    let d = stamped(
        12,
        1,
        1,
        Body::SetPublishRate(SetPublishRate { rate_hz: 800 }),
    );
    assert_eq!(decode_datagram(&bytes), Ok(d.clone()));
    assert_eq!(encode_datagram_to_vec(&d).unwrap(), bytes);
}

#[test]
fn intera_constants() {
    assert_eq!(Mode::Unspecified as i32, 0);
    assert_eq!(Mode::Position as i32, 1);
    assert_eq!(Mode::Velocity as i32, 2);
    assert_eq!(Mode::Torque as i32, 3);
    assert_eq!(Mode::Trajectory as i32, 4);
    assert_eq!(EstopButton::Unpressed as i32, 0);
    assert_eq!(EstopButton::Pressed as i32, 1);
    assert_eq!(EstopButton::Unknown as i32, 2);
    assert_eq!(EstopSource::Fault as i32, 3);
    assert_eq!(EstopSource::Engine as i32, 4);
    assert_eq!(JOINT_NAMES[6], "right_j6");
    assert_eq!(DEFAULT_COMMAND_TIMEOUT_S, 0.2);
    assert_eq!(DEFAULT_PUBLISH_RATE_HZ, 100);
    assert_eq!(MAX_PUBLISH_RATE_HZ, 800);
    assert!((POSITION_LOWER_RAD[1].to_degrees() + 218.3).abs() < 1e-9);
    assert!((POSITION_UPPER_RAD[6].to_degrees() - 270.0).abs() < 1e-9);
}

#[test]
fn descriptor_set_names_the_envelope() {
    let has = |needle: &[u8]| {
        FILE_DESCRIPTOR_SET
            .windows(needle.len())
            .any(|w| w == needle)
    };
    assert!(has(b"hrc.sawyer.v1"));
    assert!(has(b"sawyer.proto"));
    assert!(has(b"Datagram"));
    assert!(has(b"JointCommand"));
    assert_eq!(DATAGRAM_MESSAGE_NAME, "hrc.sawyer.v1.Datagram");
}

fn command(mode: Mode) -> JointCommand {
    JointCommand::for_arm(mode, [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161])
}

fn check(body: Body) -> Result<Datagram, SawyerError> {
    let d = stamped(1, 2, 3, body);
    let bytes = prost::Message::encode_to_vec(&d);
    decode_datagram(&bytes)
}

#[test]
fn validation_errors() {
    use SawyerError as E;
    assert!(check(Body::JointCommand(command(Mode::Position))).is_ok());
    assert_eq!(
        check(Body::JointCommand(command(Mode::Unspecified))),
        Err(E::UnknownMode(0))
    );
    let mut c = command(Mode::Position);
    c.mode = 9;
    assert_eq!(check(Body::JointCommand(c)), Err(E::UnknownMode(9)));
    let mut c = command(Mode::Position);
    c.names.push("right_j0".into());
    c.position.push(0.0);
    assert_eq!(check(Body::JointCommand(c)), Err(E::TooManyJoints(8)));
    let mut c = command(Mode::Position);
    c.names[6] = "head_pan".into();
    assert_eq!(
        check(Body::JointCommand(c)),
        Err(E::UnknownJointName("head_pan".into()))
    );
    let mut c = command(Mode::Position);
    c.names[6] = "right_j0".into();
    assert_eq!(
        check(Body::JointCommand(c)),
        Err(E::DuplicateJointName("right_j0".into()))
    );
    let mut c = command(Mode::Position);
    c.position.pop();
    assert_eq!(
        check(Body::JointCommand(c)),
        Err(E::LengthMismatch {
            field: "position",
            names: 7,
            values: 6
        })
    );
    let mut c = command(Mode::Position);
    c.position[3] = f64::NAN;
    assert_eq!(
        check(Body::JointCommand(c)),
        Err(E::NonFinite {
            field: "position",
            index: 3
        })
    );
    let mut c = command(Mode::Velocity);
    c.velocity.clear();
    assert_eq!(
        check(Body::JointCommand(c)),
        Err(E::MissingField {
            mode: Mode::Velocity,
            field: "velocity"
        })
    );
    assert_eq!(
        check(Body::JointCommand(command(Mode::Trajectory))),
        Err(E::MissingField {
            mode: Mode::Trajectory,
            field: "velocity"
        })
    );
    assert_eq!(
        check(Body::JointCommand(JointCommand {
            mode: Mode::Torque as i32,
            ..Default::default()
        })),
        Err(E::MissingField {
            mode: Mode::Torque,
            field: "names"
        })
    );
    let state = JointState {
        names: arm_joint_names(),
        position: vec![0.0; 7],
        velocity: vec![0.0; 3],
        effort: vec![],
    };
    assert_eq!(
        check(Body::JointState(state)),
        Err(E::LengthMismatch {
            field: "velocity",
            names: 7,
            values: 3
        })
    );
    let rs = RobotState {
        estop_button: 4,
        ..Default::default()
    };
    assert_eq!(check(Body::RobotState(rs)), Err(E::UnknownEstopButton(4)));
    let rs = RobotState {
        estop_source: -1,
        ..Default::default()
    };
    assert_eq!(check(Body::RobotState(rs)), Err(E::UnknownEstopSource(-1)));
    for rate in [0, 801] {
        assert_eq!(
            check(Body::SetPublishRate(SetPublishRate { rate_hz: rate })),
            Err(E::OutOfRange {
                field: "rate_hz",
                value: f64::from(rate)
            })
        );
    }
    assert_eq!(
        check(Body::SetCommandTimeout(SetCommandTimeout {
            timeout_s: -0.1
        })),
        Err(E::OutOfRange {
            field: "timeout_s",
            value: -0.1
        })
    );
    assert_eq!(
        check(Body::SetCommandTimeout(SetCommandTimeout {
            timeout_s: f64::INFINITY
        })),
        Err(E::NonFinite {
            field: "timeout_s",
            index: 0
        })
    );
    assert_eq!(
        check(Body::SetSpeedRatio(SetSpeedRatio { ratio: 1.5 })),
        Err(E::OutOfRange {
            field: "ratio",
            value: 1.5
        })
    );
}

#[test]
fn envelope_errors() {
    assert_eq!(
        decode_datagram(&h("0801 1200")),
        Err(SawyerError::MissingBody)
    );
    assert_eq!(decode_datagram(&[]), Err(SawyerError::MissingTimestamp));
    assert_eq!(
        decode_datagram(&h("0801 6a00")),
        Err(SawyerError::MissingTimestamp)
    );
    assert!(matches!(
        decode_datagram(&[0xff]),
        Err(SawyerError::Protobuf(_))
    ));
    // Truncated: the joint command claims 22 bytes but 21 follow.
    let full = h("08ac02 12021001 5216 0802 1208 72696768745f6a30 2208 000000000000e03f");
    assert!(matches!(
        decode_datagram(&full[..full.len() - 1]),
        Err(SawyerError::Protobuf(_))
    ));
    assert_eq!(
        decode_datagram(&vec![0u8; 1473]),
        Err(SawyerError::Oversized {
            max: 1472,
            actual: 1473
        })
    );
    // Encoding refuses what decoding would refuse.
    let bad = stamped(1, 1, 1, Body::JointCommand(command(Mode::Unspecified)));
    assert_eq!(
        encode_datagram_to_vec(&bad),
        Err(SawyerError::UnknownMode(0))
    );
}

#[test]
fn ordered_reorders_by_name() {
    let names: Vec<String> = JOINT_NAMES.iter().rev().map(|s| s.to_string()).collect();
    let values = [6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0];
    assert_eq!(
        JointCommand::ordered(&names, &values),
        Some([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    );
    assert_eq!(JointCommand::ordered(&names[..6], &values[..6]), None);
}
