//! Golden tests for the FCI arm codec: byte vectors, sizes, ids and field offsets copied from
//! the verified spec (franka_fci.md §2.2–2.9).

use protocol::fci::*;

fn h(s: &str) -> Vec<u8> {
    hex::decode(s.replace(' ', "")).unwrap()
}

fn f64_at(b: &[u8], off: usize) -> f64 {
    f64::from_le_bytes(b[off..off + 8].try_into().unwrap())
}

fn f32_at(b: &[u8], off: usize) -> f32 {
    f32::from_le_bytes(b[off..off + 4].try_into().unwrap())
}

#[test]
fn connect_payload_0a00_52d9_is_version_10_port_55634() {
    // [RUN] payload seen from pylibfranka 0.21.3; Connect is id 0 with command_id 0.
    let msg = h("00000000 00000000 10000000 0a00 52d9");
    let (header, req) = Request::decode(Version::V10, &msg).unwrap();
    assert_eq!(
        header,
        Header {
            command: 0,
            command_id: 0,
            size: 16
        }
    );
    assert_eq!(
        req,
        Request::Connect(ConnectRequest {
            version: 10,
            udp_port: 55634
        })
    );
    let (_, c) = ConnectRequest::decode_message(&msg).unwrap();
    assert_eq!(c.version, 10);
    assert_eq!(Version::from_u16(c.version).unwrap(), Version::V10);
    // Encoding gives the same bytes back.
    assert_eq!(req.to_vec(Version::V10, 0).unwrap(), msg);
}

#[test]
fn connect_response_is_15_bytes_status_then_version() {
    let resp = Response::Connect(ConnectResponse {
        status: ConnectStatus::Success,
        version: 5,
    });
    let bytes = resp.to_vec(Version::V5, 0).unwrap();
    assert_eq!(bytes, h("00000000 00000000 0f000000 00 0500"));
    let reject = Response::Connect(ConnectResponse {
        status: ConnectStatus::IncompatibleLibraryVersion,
        version: 5,
    });
    assert_eq!(
        reject.to_vec(Version::V10, 0).unwrap(),
        h("00000000 00000000 0f000000 01 0500")
    );
}

#[test]
fn header_is_little_endian_command_id_size() {
    let hd = Header {
        command: 0x0403_0201,
        command_id: 0x0807_0605,
        size: 0x0c0b_0a09,
    };
    assert_eq!(hd.to_bytes().to_vec(), h("01020304 05060708 090a0b0c"));
    assert_eq!(Header::decode(&hd.to_bytes()).unwrap(), hd);
}

fn all_requests(v: Version) -> Vec<Request> {
    let mut out = vec![
        Request::Connect(ConnectRequest {
            version: v.as_u16(),
            udp_port: 1,
        }),
        Request::Move(MoveRequest::torque_control(v)),
        Request::StopMove,
        Request::SetCollisionBehavior(SetCollisionBehaviorRequest {
            lower_torque_thresholds_acceleration: [20.0; 7],
            upper_torque_thresholds_acceleration: [20.0; 7],
            lower_torque_thresholds_nominal: [10.0; 7],
            upper_torque_thresholds_nominal: [10.0; 7],
            lower_force_thresholds_acceleration: [20.0; 6],
            upper_force_thresholds_acceleration: [20.0; 6],
            lower_force_thresholds_nominal: [10.0; 6],
            upper_force_thresholds_nominal: [10.0; 6],
        }),
        Request::SetJointImpedance([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0]),
        Request::SetCartesianImpedance([3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0]),
        Request::SetGuidingMode(SetGuidingModeRequest {
            guiding_mode: [true; 6],
            nullspace: false,
        }),
        Request::SetEeToK([0.0; 16]),
        Request::SetNeToEe([0.0; 16]),
        Request::SetLoad(SetLoadRequest {
            m_load: 0.0,
            f_x_cload: [0.0; 3],
            i_load: [0.0; 9],
        }),
        Request::AutomaticErrorRecovery,
    ];
    if v == Version::V5 {
        out.push(Request::GetCartesianLimit(GetCartesianLimitRequest {
            id: 0,
        }));
        out.push(Request::SetFilters(SetFiltersRequest {
            joint_position_filter_frequency: 1000.0,
            joint_velocity_filter_frequency: 1000.0,
            cartesian_position_filter_frequency: 1000.0,
            cartesian_velocity_filter_frequency: 1000.0,
            controller_filter_frequency: 1000.0,
        }));
    }
    if v != Version::V10 {
        out.push(Request::LoadModelLibrary(LoadModelLibraryRequest {
            architecture: Architecture::X64,
            system: System::Linux,
        }));
    }
    if v >= Version::V8 {
        out.push(Request::GetRobotModel);
    }
    out
}

/// (kind, v5 id, v10 id, v5 total size, v10 total size).
type SpecRow = (CommandKind, Option<u32>, Option<u32>, usize, usize);

#[test]
fn request_sizes_and_ids_match_spec_2_4() {
    // (kind, v5 id, v10 id, v5 size, v10 size) from §2.4 and the [RUN]/[MOCK] header sizes.
    let table: &[SpecRow] = &[
        (CommandKind::Connect, Some(0), Some(0), 16, 16),
        (CommandKind::Move, Some(1), Some(1), 68, 125),
        (CommandKind::StopMove, Some(2), Some(2), 12, 12),
        (CommandKind::GetCartesianLimit, Some(3), None, 16, 0),
        (
            CommandKind::SetCollisionBehavior,
            Some(4),
            Some(3),
            428,
            428,
        ),
        (CommandKind::SetJointImpedance, Some(5), Some(4), 68, 68),
        (CommandKind::SetCartesianImpedance, Some(6), Some(5), 60, 60),
        (CommandKind::SetGuidingMode, Some(7), Some(6), 19, 19),
        (CommandKind::SetEeToK, Some(8), Some(7), 140, 140),
        (CommandKind::SetNeToEe, Some(9), Some(8), 140, 140),
        (CommandKind::SetLoad, Some(10), Some(9), 116, 116),
        (CommandKind::SetFilters, Some(11), None, 52, 0),
        (
            CommandKind::AutomaticErrorRecovery,
            Some(12),
            Some(10),
            12,
            12,
        ),
        (CommandKind::LoadModelLibrary, Some(13), None, 14, 0),
        (CommandKind::GetRobotModel, None, Some(11), 0, 12),
    ];
    for &(kind, id5, id10, size5, size10) in table {
        assert_eq!(kind.id(Version::V5), id5, "{kind:?} v5 id");
        assert_eq!(kind.id(Version::V10), id10, "{kind:?} v10 id");
        for (v, size, id) in [(Version::V5, size5, id5), (Version::V10, size10, id10)] {
            let Some(id) = id else { continue };
            let req = all_requests(v)
                .into_iter()
                .find(|r| r.kind() == kind)
                .unwrap();
            let bytes = req.to_vec(v, 7).unwrap();
            assert_eq!(bytes.len(), size, "{kind:?} {v:?} size");
            let hd = Header::decode(&bytes).unwrap();
            assert_eq!((hd.command, hd.command_id, hd.size as usize), (id, 7, size));
        }
    }
}

#[test]
fn v6_to_v9_id_columns() {
    use CommandKind as K;
    for v in [Version::V6, Version::V7] {
        assert_eq!(K::SetCollisionBehavior.id(v), Some(3));
        assert_eq!(K::AutomaticErrorRecovery.id(v), Some(10));
        assert_eq!(K::LoadModelLibrary.id(v), Some(11));
        assert_eq!(K::GetRobotModel.id(v), None);
        assert_eq!(K::GetCartesianLimit.id(v), None);
    }
    for v in [Version::V8, Version::V9] {
        assert_eq!(K::LoadModelLibrary.id(v), Some(11));
        assert_eq!(K::GetRobotModel.id(v), Some(12));
    }
    assert_eq!(K::from_id(Version::V10, 11).unwrap(), K::GetRobotModel);
    assert_eq!(K::from_id(Version::V9, 11).unwrap(), K::LoadModelLibrary);
    assert_eq!(K::from_id(Version::V5, 13).unwrap(), K::LoadModelLibrary);
    assert!(matches!(
        K::from_id(Version::V10, 12),
        Err(FciError::UnknownCommand {
            version: 10,
            command: 12
        })
    ));
}

#[test]
fn v5_communication_test_id_sequence() {
    // [RUN] v5 communication_test: 0 Connect, 1 SetCollisionBehavior, 2 SetJointImpedance,
    // 3 SetCartesianImpedance, 4 Move, 5 SetCollisionBehavior, 6 Move.
    let v = Version::V5;
    let reqs = all_requests(v);
    let pick = |k: CommandKind| reqs.iter().find(|r| r.kind() == k).unwrap().clone();
    let seq = [
        CommandKind::Connect,
        CommandKind::SetCollisionBehavior,
        CommandKind::SetJointImpedance,
        CommandKind::SetCartesianImpedance,
        CommandKind::Move,
        CommandKind::SetCollisionBehavior,
        CommandKind::Move,
    ];
    let mut stream = Vec::new();
    for (i, k) in seq.iter().enumerate() {
        stream.extend(pick(*k).to_vec(v, i as u32).unwrap());
    }
    // Feed byte by byte through the framer; the messages come back in order with their ids.
    let mut framer = TcpFramer::new(4096);
    let mut got = Vec::new();
    for b in &stream {
        assert_eq!(framer.push(std::slice::from_ref(b)), 1);
        while let Some(m) = framer.next_message().unwrap() {
            let (hd, req) = Request::decode(v, m.bytes).unwrap();
            got.push((hd.command, hd.command_id, req.kind()));
        }
    }
    let expected: Vec<_> = seq
        .iter()
        .enumerate()
        .map(|(i, k)| (k.id(v).unwrap(), i as u32, *k))
        .collect();
    assert_eq!(got, expected);
    assert_eq!(framer.buffered(), 0);
}

#[test]
fn v10_id_sequence_connect_getrobotmodel_move_aer_stopmove() {
    // [RUN] v10: Connect=0, GetRobotModel=1, Move=2, AutomaticErrorRecovery=3, StopMove=4.
    let v = Version::V10;
    let seq = [
        (
            Request::Connect(ConnectRequest {
                version: 10,
                udp_port: 55634,
            }),
            0u32,
        ),
        (Request::GetRobotModel, 11),
        (Request::Move(MoveRequest::torque_control(v)), 1),
        (Request::AutomaticErrorRecovery, 10),
        (Request::StopMove, 2),
    ];
    for (i, (req, cmd)) in seq.iter().enumerate() {
        let bytes = req.to_vec(v, i as u32).unwrap();
        let hd = Header::decode(&bytes).unwrap();
        assert_eq!((hd.command, hd.command_id), (*cmd, i as u32));
    }
}

#[test]
fn move_torque_control_bytes_v5_and_v10() {
    // v5 torque-only: controller 2 + motion generator 1; deviations (10.0, 3.12, 2π) twice.
    let dev = {
        let mut d = Vec::new();
        for x in [10.0f64, 3.12, 2.0 * std::f64::consts::PI] {
            d.extend(x.to_le_bytes());
        }
        d
    };
    assert_eq!(hex::encode(&dev[..8]), "0000000000002440");
    let v5 = Request::Move(MoveRequest::torque_control(Version::V5))
        .to_vec(Version::V5, 4)
        .unwrap();
    let mut expect = h("01000000 04000000 44000000 02000000 01000000");
    expect.extend(&dev);
    expect.extend(&dev);
    assert_eq!(v5, expect);
    // v10 torque-only: controller 2 + motion generator 4 (kNone), async false, 7 zero velocities.
    let v10 = Request::Move(MoveRequest::torque_control(Version::V10))
        .to_vec(Version::V10, 2)
        .unwrap();
    let mut expect = h("01000000 02000000 7d000000 02000000 04000000");
    expect.extend(&dev);
    expect.extend(&dev);
    expect.push(0);
    expect.extend([0u8; 56]);
    assert_eq!(v10, expect);
}

#[test]
fn response_sizes() {
    let v = Version::V5;
    let cases: Vec<(Response, usize)> = vec![
        (Response::Move(MoveStatus::MotionStarted), 13),
        (Response::StopMove(StopMoveStatus::Success), 13),
        (
            Response::GetCartesianLimit(GetCartesianLimitResponse {
                status: SetterStatus::Success,
                object_world_size: [0.0; 3],
                object_frame: [0.0; 16],
                object_activation: false,
            }),
            12 + 154,
        ),
        (Response::SetCollisionBehavior(SetterStatus::Success), 13),
        (
            Response::AutomaticErrorRecovery(AutomaticErrorRecoveryStatus::Success),
            13,
        ),
        (
            Response::LoadModelLibrary(LoadModelLibraryResponse {
                status: LoadModelLibraryStatus::Success,
                library: vec![0x7f, b'E', b'L', b'F'],
            }),
            13 + 4,
        ),
        (
            Response::LoadModelLibrary(LoadModelLibraryResponse {
                status: LoadModelLibraryStatus::Error,
                library: vec![],
            }),
            13,
        ),
    ];
    for (resp, size) in cases {
        let bytes = resp.to_vec(v, 3).unwrap();
        assert_eq!(bytes.len(), size, "{resp:?}");
        assert_eq!(Response::decode(v, &bytes).unwrap().1, resp);
    }
    let urdf = "<robot name=\"fr3\"/>";
    let resp = Response::GetRobotModel(GetRobotModelResponse {
        status: GetRobotModelStatus::Success,
        urdf: urdf.into(),
    });
    let bytes = resp.to_vec(Version::V10, 1).unwrap();
    assert_eq!(bytes.len(), 13 + urdf.len());
    assert_eq!(&bytes[..13], h("0b000000 01000000 20000000 00").as_slice());
    assert_eq!(&bytes[13..], urdf.as_bytes());
}

#[test]
fn status_codes_per_version() {
    use MoveStatus as M;
    assert_eq!(M::ReflexAborted.code(Version::V5), Some(6));
    assert_eq!(M::ReflexAborted.code(Version::V10), Some(8));
    assert_eq!(M::Aborted.code(Version::V5), Some(9));
    assert_eq!(M::Aborted.code(Version::V10), Some(11));
    assert_eq!(
        M::PreemptedDueToActivatedSafetyFunctions.code(Version::V5),
        None
    );
    assert_eq!(
        M::from_code(Version::V5, 3).unwrap(),
        M::CommandNotPossibleRejected
    );
    assert_eq!(
        M::from_code(Version::V10, 3).unwrap(),
        M::PreemptedDueToActivatedSafetyFunctions
    );
    assert!(matches!(
        M::from_code(Version::V5, 10),
        Err(FciError::UnknownStatus { code: 10, .. })
    ));
    assert_eq!(
        M::from_code(Version::V10, 10).unwrap(),
        M::InputErrorAborted
    );
    // The ReflexAborted response bytes differ by version.
    let v5 = Response::Move(M::ReflexAborted)
        .to_vec(Version::V5, 1)
        .unwrap();
    let v10 = Response::Move(M::ReflexAborted)
        .to_vec(Version::V10, 1)
        .unwrap();
    assert_eq!(v5, h("01000000 01000000 0d000000 06"));
    assert_eq!(v10, h("01000000 01000000 0d000000 08"));
    assert!(matches!(
        Response::Move(M::CommandRejectedDueToActivatedSafetyFunctions).to_vec(Version::V5, 1),
        Err(FciError::StatusNotInVersion { .. })
    ));

    assert_eq!(StopMoveStatus::ReflexAborted.code(Version::V5), Some(3));
    assert_eq!(StopMoveStatus::ReflexAborted.code(Version::V10), Some(4));
    assert_eq!(
        SetterStatus::RejectedDueToSafety.code(Version::V10),
        Some(3)
    );
    assert_eq!(SetterStatus::RejectedDueToSafety.code(Version::V5), None);
    assert_eq!(
        AutomaticErrorRecoveryStatus::ManualErrorRecoveryRequiredRejected.code(Version::V5),
        Some(2)
    );
    assert_eq!(
        AutomaticErrorRecoveryStatus::ManualErrorRecoveryRequiredRejected.code(Version::V10),
        Some(3)
    );
    assert_eq!(
        AutomaticErrorRecoveryStatus::Aborted.code(Version::V10),
        Some(6)
    );
    assert_eq!(LoadModelLibraryStatus::Error.code(Version::V5), Some(1));
    assert_eq!(
        GetRobotModelStatus::RejectedDueToSafety.code(Version::V10),
        Some(2)
    );
}

#[test]
fn modes_move_vs_state_differ_by_one() {
    for (m, s) in [
        (MoveMotionGeneratorMode::JointPosition, 1u8),
        (MoveMotionGeneratorMode::JointVelocity, 2),
        (MoveMotionGeneratorMode::CartesianPosition, 3),
        (MoveMotionGeneratorMode::CartesianVelocity, 4),
        (MoveMotionGeneratorMode::None, 5),
    ] {
        let mv = m.code(Version::V10).unwrap();
        assert_eq!(u32::from(s), mv + 1);
        assert_eq!(m.state_mode().code(Version::V10), Some(s));
    }
    assert_eq!(MoveMotionGeneratorMode::None.code(Version::V5), None);
    assert_eq!(MoveMotionGeneratorMode::None.code(Version::V7), Some(4));
    assert!(!MotionGeneratorMode::None.is_running());
    assert!(!MotionGeneratorMode::Idle.is_running());
    assert!(MotionGeneratorMode::JointVelocity.is_running());
    assert_eq!(MoveControllerMode::ExternalController.code(), 2);
    assert_eq!(
        MoveControllerMode::ExternalController.state_mode().code(),
        2
    );
    assert_eq!(RobotMode::Reflex.code(), 4);
    assert_eq!(RobotMode::AutomaticErrorRecovery.code(), 6);
    assert_eq!(ControllerMode::Other.code(), 3);
}

#[test]
fn error_bits_have_libfranka_names() {
    assert_eq!(ERROR_NAMES[25], "communication_constraints_violation");
    assert_eq!(ERROR_NAMES[32], "controller_torque_discontinuity");
    assert_eq!(ERROR_NAMES[34], "tau_j_range_violation");
    assert_eq!(ERROR_NAMES[0], "joint_position_limits_violation");
    assert_eq!(ERROR_NAMES[40], "base_acceleration_invalid_reading");
    assert_eq!(ErrorFlag::CommunicationConstraintsViolation.index(), 25);
    assert_eq!(
        ErrorFlag::ControllerTorqueDiscontinuity.name(),
        "controller_torque_discontinuity"
    );
    let e = Errors::empty().with(ErrorFlag::CommunicationConstraintsViolation);
    assert_eq!(
        e.names().collect::<Vec<_>>(),
        ["communication_constraints_violation"]
    );
    assert_eq!(
        serde_json::to_string(&e).unwrap(),
        r#"["communication_constraints_violation"]"#
    );
    let back: Errors = serde_json::from_str(r#"["communication_constraints_violation"]"#).unwrap();
    assert_eq!(back, e);
    assert!(serde_json::from_str::<Errors>(r#"["no_such_error"]"#).is_err());
    assert_eq!(Errors::count(Version::V5), 41);
    assert_eq!(Errors::count(Version::V10), 41);

    // Bit 25 in a decoded v5 state's reflex_reason (offset 2323 + 25).
    let mut bytes = RobotState::default().to_vec(Version::V5).unwrap();
    bytes[2323 + 25] = 1;
    bytes[2282 + 32] = 1;
    let s = RobotState::decode(Version::V5, &bytes).unwrap();
    assert!(
        s.reflex_reason
            .contains(ErrorFlag::CommunicationConstraintsViolation)
    );
    assert_eq!(s.reflex_reason.bits(), 1 << 25);
    assert!(s.errors.contains(ErrorFlag::ControllerTorqueDiscontinuity));
}

/// (row, count, v5 offset, v10 offset) of every float field, from the spec §2.6 table.
const STATE_FLOATS: &[(usize, usize, usize, usize)] = &[
    (1, 16, 8, 8),
    (2, 16, 136, 72),
    (3, 16, 264, 136),
    (4, 16, 392, 200),
    (5, 16, 520, 264),
    (6, 16, 648, 328),
    (7, 1, 776, 392),
    (8, 9, 784, 396),
    (9, 3, 856, 432),
    (10, 1, 880, 444),
    (11, 9, 888, 448),
    (12, 3, 960, 484),
    (13, 2, 984, 496),
    (14, 2, 1000, 504),
    (15, 7, 1016, 512),
    (16, 7, 1072, 540),
    (17, 7, 1128, 568),
    (18, 7, 1184, 596),
    (19, 7, 1240, 624),
    (20, 7, 1296, 652),
    (21, 7, 1352, 680),
    (22, 7, 1408, 708),
    (23, 7, 1464, 736),
    (24, 6, 1520, 764),
    (25, 7, 1568, 788),
    (26, 6, 1624, 816),
    (27, 7, 1672, 840),
    (28, 6, 1728, 868),
    (29, 6, 1776, 892),
    (30, 6, 1824, 916),
    (31, 3, 1872, 940),
    (32, 2, 1896, 952),
    (33, 2, 1912, 960),
    (34, 2, 1928, 968),
    (35, 16, 1944, 976),
    (36, 6, 2072, 1040),
    (37, 6, 2120, 1064),
    (38, 7, 2168, 1088),
    (39, 7, 2224, 1116),
    (47, 1, 2365, 1373),
];

fn fill(a: &mut [f64], row: usize) {
    for (i, x) in a.iter_mut().enumerate() {
        *x = (row * 1000 + i) as f64;
    }
}

/// A state whose element i of table row r holds r·1000 + i (exact in f32).
fn marked_state() -> RobotState {
    let mut s = RobotState {
        message_id: 0x0102_0304_0506_0708,
        ..Default::default()
    };
    fill(&mut s.o_t_ee, 1);
    fill(&mut s.o_t_ee_d, 2);
    fill(&mut s.f_t_ee, 3);
    fill(&mut s.ee_t_k, 4);
    fill(&mut s.f_t_ne, 5);
    fill(&mut s.ne_t_ee, 6);
    fill(std::slice::from_mut(&mut s.m_ee), 7);
    fill(&mut s.i_ee, 8);
    fill(&mut s.f_x_cee, 9);
    fill(std::slice::from_mut(&mut s.m_load), 10);
    fill(&mut s.i_load, 11);
    fill(&mut s.f_x_cload, 12);
    fill(&mut s.elbow, 13);
    fill(&mut s.elbow_d, 14);
    fill(&mut s.tau_j, 15);
    fill(&mut s.tau_j_d, 16);
    fill(&mut s.dtau_j, 17);
    fill(&mut s.q, 18);
    fill(&mut s.q_d, 19);
    fill(&mut s.dq, 20);
    fill(&mut s.dq_d, 21);
    fill(&mut s.ddq_d, 22);
    fill(&mut s.joint_contact, 23);
    fill(&mut s.cartesian_contact, 24);
    fill(&mut s.joint_collision, 25);
    fill(&mut s.cartesian_collision, 26);
    fill(&mut s.tau_ext_hat_filtered, 27);
    fill(&mut s.o_f_ext_hat_k, 28);
    fill(&mut s.k_f_ext_hat_k, 29);
    fill(&mut s.o_dp_ee_d, 30);
    fill(&mut s.o_ddp_o, 31);
    fill(&mut s.elbow_c, 32);
    fill(&mut s.delbow_c, 33);
    fill(&mut s.ddelbow_c, 34);
    fill(&mut s.o_t_ee_c, 35);
    fill(&mut s.o_dp_ee_c, 36);
    fill(&mut s.o_ddp_ee_c, 37);
    fill(&mut s.theta, 38);
    fill(&mut s.dtheta, 39);
    for (j, a) in s.accelerometer_top.iter_mut().enumerate() {
        for (k, x) in a.iter_mut().enumerate() {
            *x = (40_000 + j * 3 + k) as f64;
        }
    }
    for (j, a) in s.accelerometer_bottom.iter_mut().enumerate() {
        for (k, x) in a.iter_mut().enumerate() {
            *x = (41_000 + j * 3 + k) as f64;
        }
    }
    s.motion_generator_mode = MotionGeneratorMode::CartesianVelocity;
    s.controller_mode = ControllerMode::ExternalController;
    s.errors = Errors::empty()
        .with(ErrorFlag::JointPositionLimitsViolation)
        .with(ErrorFlag::BaseAccelerationInvalidReading);
    s.reflex_reason = Errors::empty().with(ErrorFlag::CommunicationConstraintsViolation);
    s.robot_mode = RobotMode::AutomaticErrorRecovery;
    s.control_command_success_rate = 47_000.0;
    s
}

#[test]
fn robot_state_v5_layout_matches_spec_offsets() {
    let s = marked_state();
    let mut no_accel = s.clone();
    no_accel.accelerometer_top = [[0.0; 3]; 6];
    no_accel.accelerometer_bottom = [[0.0; 3]; 6];
    let b = s.to_vec(Version::V5).unwrap();
    assert_eq!(b.len(), 2373);
    assert_eq!(&b[..8], &0x0102_0304_0506_0708u64.to_le_bytes());
    for &(row, count, off, _) in STATE_FLOATS {
        for i in 0..count {
            assert_eq!(
                f64_at(&b, off + 8 * i),
                (row * 1000 + i) as f64,
                "row {row} elem {i}"
            );
        }
    }
    assert_eq!(b[2280], 4, "motion_generator_mode");
    assert_eq!(b[2281], 2, "controller_mode");
    assert_eq!(
        &b[2282..2323].iter().map(|&x| x as usize).sum::<usize>(),
        &2
    );
    assert_eq!((b[2282], b[2282 + 40]), (1, 1));
    assert_eq!(b[2323 + 25], 1);
    assert_eq!(b[2364], 6, "robot_mode");
    // v5 has no accelerometers: they decode as zeros.
    assert_eq!(RobotState::decode(Version::V5, &b).unwrap(), no_accel);
    // v6–v9 share the v5 layout.
    for v in [Version::V6, Version::V7, Version::V8, Version::V9] {
        assert_eq!(s.to_vec(v).unwrap(), b);
    }
}

#[test]
fn robot_state_v10_layout_matches_spec_offsets() {
    let s = marked_state();
    let b = s.to_vec(Version::V10).unwrap();
    assert_eq!(b.len(), 1377);
    for &(row, count, _, off) in STATE_FLOATS {
        for i in 0..count {
            assert_eq!(
                f32_at(&b, off + 4 * i),
                (row * 1000 + i) as f32,
                "row {row} elem {i}"
            );
        }
    }
    for i in 0..18 {
        assert_eq!(f32_at(&b, 1144 + 4 * i), (40_000 + i) as f32);
        assert_eq!(f32_at(&b, 1216 + 4 * i), (41_000 + i) as f32);
    }
    assert_eq!(b[1288], 4, "motion_generator_mode");
    assert_eq!(b[1289], 2, "controller_mode");
    assert_eq!((b[1290], b[1290 + 40]), (1, 1));
    assert_eq!(b[1331 + 25], 1);
    assert_eq!(b[1372], 6, "robot_mode");
    assert_eq!(RobotState::decode(Version::V10, &b).unwrap(), s);
}

#[test]
fn robot_state_v10_narrows_to_f32() {
    let s = RobotState {
        q: [0.1; 7],
        ..Default::default()
    };
    let d = RobotState::decode(Version::V10, &s.to_vec(Version::V10).unwrap()).unwrap();
    assert_eq!(d.q[0], f64::from(0.1f32));
    assert_ne!(d.q[0], 0.1);
    let too_big = RobotState {
        m_ee: 1e300,
        ..Default::default()
    };
    assert_eq!(
        too_big.to_vec(Version::V10),
        Err(FciError::NotRepresentable { field: "m_ee" })
    );
    assert!(too_big.to_vec(Version::V5).is_ok());
}

#[test]
fn robot_command_layout_and_sizes() {
    let mut c = RobotCommand::torques(42, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    c.motion.q_c = [11.0; 7];
    c.motion.dq_c = [12.0; 7];
    c.motion.o_t_ee_c = [13.0; 16];
    c.motion.o_dp_ee_c = [14.0; 6];
    c.motion.elbow_c = [15.0; 2];
    c.motion.valid_elbow = true;
    c.motion.motion_generation_finished = true;
    let v5 = c.to_vec(Version::V5).unwrap();
    assert_eq!(v5.len(), 370);
    assert_eq!(&v5[..8], &42u64.to_le_bytes());
    assert_eq!(f64_at(&v5, 8), 11.0);
    assert_eq!(f64_at(&v5, 64), 12.0);
    assert_eq!(f64_at(&v5, 120), 13.0);
    assert_eq!(f64_at(&v5, 248), 14.0);
    assert_eq!(f64_at(&v5, 296), 15.0);
    assert_eq!((v5[312], v5[313]), (1, 1));
    for j in 0..7 {
        assert_eq!(f64_at(&v5, 314 + 8 * j), (j + 1) as f64);
    }
    c.control.torque_command_finished = true;
    let v10 = c.to_vec(Version::V10).unwrap();
    assert_eq!(v10.len(), 371);
    assert_eq!(&v10[..370], &v5[..]);
    assert_eq!(v10[370], 1);
    assert_eq!(RobotCommand::decode(Version::V10, &v10).unwrap(), c);
    assert_eq!(RobotCommand::size(Version::V6), 370);
    assert_eq!(RobotCommand::size(Version::V7), 371);
    assert_eq!(
        c.to_vec(Version::V5),
        Err(FciError::FieldNotInVersion {
            field: "torque_command_finished",
            version: 5
        })
    );
    let mut fixed = [0u8; COMMAND_MAX_SIZE];
    assert_eq!(c.encode_into(Version::V10, &mut fixed).unwrap(), 371);
    assert_eq!(fixed.to_vec(), v10);
}

#[test]
fn zero_torque_command_v5_bytes() {
    // A zero-torque "float" command answering state 7: id, then 368 zero bytes.
    let bytes = RobotCommand::torques(7, [0.0; 7])
        .to_vec(Version::V5)
        .unwrap();
    let mut expect = vec![0u8; 370];
    expect[0] = 7;
    assert_eq!(bytes, expect);
}

#[test]
fn framer_rejects_small_and_huge_sizes() {
    let mut f = TcpFramer::new(1024);
    f.push(&h("00000000 00000000 0b000000"));
    assert_eq!(
        f.next_message(),
        Err(FciError::SizeBelowHeader {
            size: 11,
            header_len: 12
        })
    );
    // The error is sticky until reset.
    assert!(f.next_message().is_err());
    f.reset();
    f.push(&h("00000000 00000000 01040000"));
    assert_eq!(
        f.next_message(),
        Err(FciError::MessageTooLarge {
            size: 1025,
            max: 1024
        })
    );
    f.reset();
    // A partial message waits; a complete one is returned.
    let msg = Request::StopMove.to_vec(Version::V5, 9).unwrap();
    assert_eq!(f.push(&msg[..5]), 5);
    assert_eq!(f.next_message(), Ok(None));
    f.push(&msg[5..]);
    let m = f.next_message().unwrap().unwrap();
    assert_eq!(m.bytes, msg.as_slice());
    assert!(m.payload().is_empty());
}

#[test]
fn framer_buffer_is_bounded() {
    let mut f = TcpFramer::new(64);
    let msg = Request::SetCartesianImpedance([1.0; 6])
        .to_vec(Version::V5, 0)
        .unwrap(); // 60 B
    let mut stream = Vec::new();
    for _ in 0..5 {
        stream.extend(&msg);
    }
    let mut input = stream.as_slice();
    let mut count = 0;
    while !input.is_empty() {
        let n = f.push(input);
        assert!(f.buffered() <= 64);
        input = &input[n..];
        while let Some(m) = f.next_message().unwrap() {
            assert_eq!(m.bytes, msg.as_slice());
            count += 1;
        }
    }
    assert_eq!(count, 5);
}
