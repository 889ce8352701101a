//! Robustness of the FCI and gripper decoders against untrusted bytes:
//! corpus replay, 10^6 seeded random/mutated inputs per decoder (no panic, and whatever
//! decodes re-encodes byte-identically, asserted inside `protocol::fci::fuzz`), and explicit
//! error variants for truncated, oversized, bad-enum, bad-bool and NaN inputs.

mod common;
use common::{Rng, corpus};

use protocol::fci::gripper;
use protocol::fci::*;

fn tcp_decodes(msg: &[u8]) -> bool {
    Version::ALL
        .iter()
        .any(|&v| Request::decode(v, msg).is_ok() || Response::decode(v, msg).is_ok())
}

fn frames<H: FrameHeader>(data: &[u8], max: usize) -> Vec<Vec<u8>> {
    let mut f = Framer::<H>::new(max);
    f.push(data);
    let mut out = Vec::new();
    while let Some(m) = f.next_message().unwrap() {
        out.push(m.bytes.to_vec());
    }
    assert_eq!(f.buffered(), 0);
    out
}

#[test]
fn corpus_seeds_are_valid_and_replay_cleanly() {
    for s in corpus("fci_state") {
        assert!(
            Version::ALL
                .iter()
                .any(|&v| RobotState::decode(v, &s).is_ok())
        );
        fuzz::state(&s);
    }
    for s in corpus("fci_command") {
        assert!(
            Version::ALL
                .iter()
                .any(|&v| RobotCommand::decode(v, &s).is_ok())
        );
        fuzz::command(&s);
    }
    for s in corpus("fci_tcp") {
        let msgs = frames::<Header>(&s, 1 << 16);
        assert!(!msgs.is_empty());
        assert!(msgs.iter().all(|m| tcp_decodes(m)));
        fuzz::tcp(&s);
    }
    for s in corpus("gripper_tcp") {
        let msgs = frames::<gripper::Header>(&s, gripper::MAX_MESSAGE);
        assert!(!msgs.is_empty());
        assert!(
            msgs.iter().all(
                |m| gripper::Request::decode(m).is_ok() || gripper::Response::decode(m).is_ok()
            )
        );
        fuzz::gripper_tcp(&s);
    }
    for s in corpus("gripper_state") {
        assert!(gripper::GripperState::decode(&s).is_ok());
        fuzz::gripper_state(&s);
    }
}

const ITERATIONS: usize = 1_000_000;

/// Feeds `ITERATIONS` inputs derived from `seeds` to `f`: bit flips, byte sets, truncations,
/// extensions, and random bytes of lengths around the valid sizes. Returns how many inputs
/// were exactly seed-sized (so mutations reached the full decoders).
fn hammer(seed: u64, seeds: &[Vec<u8>], sizes: &[usize], f: fn(&[u8])) -> usize {
    let mut rng = Rng(seed);
    let mut buf: Vec<u8> = Vec::with_capacity(4096);
    let mut full = 0;
    for _ in 0..ITERATIONS {
        buf.clear();
        let base = &seeds[rng.below(seeds.len())];
        match rng.below(8) {
            0..=2 => {
                // 1–4 bit flips of a valid encoding.
                buf.extend_from_slice(base);
                for _ in 0..1 + rng.below(4) {
                    let i = rng.below(buf.len());
                    buf[i] ^= 1 << rng.below(8);
                }
            }
            3 => {
                // Set one byte to an interesting value (enum/bool bytes, NaN/inf exponents).
                buf.extend_from_slice(base);
                let i = rng.below(buf.len());
                buf[i] = [0x00, 0x01, 0x02, 0x07, 0x7f, 0x80, 0xff, 0xf0][rng.below(8)];
            }
            4 => {
                // Truncation.
                let n = rng.below(base.len() + 1);
                buf.extend_from_slice(&base[..n]);
            }
            5 => {
                // Extension with random bytes.
                buf.extend_from_slice(base);
                for _ in 0..1 + rng.below(16) {
                    buf.push(rng.next() as u8);
                }
            }
            6 => {
                // Random bytes, length around a valid size.
                let s = sizes[rng.below(sizes.len())];
                let n = (s + rng.below(7)).saturating_sub(3);
                buf.extend((0..n).map(|_| rng.next() as u8));
            }
            _ => {
                // Two seeds glued together with a random splice point (streams).
                let other = &seeds[rng.below(seeds.len())];
                let cut = rng.below(base.len() + 1);
                buf.extend_from_slice(&base[..cut]);
                buf.extend_from_slice(other);
            }
        }
        if sizes.contains(&buf.len()) {
            full += 1;
        }
        f(&buf);
    }
    full
}

#[test]
fn state_decoder_survives_a_million_inputs() {
    let full = hammer(
        1,
        &corpus("fci_state"),
        &[STATE_SIZE_V5, STATE_SIZE_V10],
        fuzz::state,
    );
    assert!(full > ITERATIONS / 3, "{full}");
}

#[test]
fn command_decoder_survives_a_million_inputs() {
    let full = hammer(
        2,
        &corpus("fci_command"),
        &[COMMAND_SIZE_V5, COMMAND_SIZE_V7],
        fuzz::command,
    );
    assert!(full > ITERATIONS / 3, "{full}");
}

#[test]
fn tcp_decoder_survives_a_million_inputs() {
    hammer(
        3,
        &corpus("fci_tcp"),
        &[12, 13, 15, 16, 19, 68, 125, 140, 428],
        fuzz::tcp,
    );
}

#[test]
fn gripper_tcp_decoder_survives_a_million_inputs() {
    hammer(
        4,
        &corpus("gripper_tcp"),
        &[10, 12, 14, 26, 50],
        fuzz::gripper_tcp,
    );
}

#[test]
fn gripper_state_decoder_survives_a_million_inputs() {
    let full = hammer(
        5,
        &corpus("gripper_state"),
        &[gripper::STATE_SIZE],
        fuzz::gripper_state,
    );
    assert!(full > ITERATIONS / 3, "{full}");
}

fn valid_state(v: Version) -> Vec<u8> {
    RobotState {
        robot_mode: RobotMode::Idle,
        o_ddp_o: [0.0, 0.0, -9.81],
        ..Default::default()
    }
    .to_vec(v)
    .unwrap()
}

#[test]
fn state_errors_are_specific() {
    let v5 = valid_state(Version::V5);
    assert_eq!(
        RobotState::decode(Version::V5, &v5[..2372]),
        Err(FciError::WrongSize {
            what: "RobotState",
            expected: 2373,
            actual: 2372
        })
    );
    let mut long = v5.clone();
    long.push(0);
    assert_eq!(
        RobotState::decode(Version::V5, &long),
        Err(FciError::WrongSize {
            what: "RobotState",
            expected: 2373,
            actual: 2374
        })
    );
    // A v5 datagram is the wrong size for v10 and vice versa ("incorrect object size").
    assert!(matches!(
        RobotState::decode(Version::V10, &v5),
        Err(FciError::WrongSize { expected: 1377, .. })
    ));
    assert!(matches!(
        RobotState::decode(Version::V5, &[]),
        Err(FciError::WrongSize { actual: 0, .. })
    ));

    let mut nan = v5.clone();
    nan[1184..1192].copy_from_slice(&f64::NAN.to_le_bytes()); // q[0]
    assert_eq!(
        RobotState::decode(Version::V5, &nan),
        Err(FciError::NonFinite { field: "q" })
    );
    let mut inf = valid_state(Version::V10);
    inf[512..516].copy_from_slice(&f32::INFINITY.to_le_bytes()); // tau_J[0]
    assert_eq!(
        RobotState::decode(Version::V10, &inf),
        Err(FciError::NonFinite { field: "tau_J" })
    );

    let mut mode = v5.clone();
    mode[2364] = 7;
    assert_eq!(
        RobotState::decode(Version::V5, &mode),
        Err(FciError::InvalidEnum {
            field: "robot_mode",
            value: 7
        })
    );
    let mut mg = v5.clone();
    mg[2280] = 5; // kNone does not exist before v7
    assert_eq!(
        RobotState::decode(Version::V5, &mg),
        Err(FciError::InvalidEnum {
            field: "motion_generator_mode",
            value: 5
        })
    );
    assert_eq!(
        RobotState::decode(Version::V7, &mg)
            .unwrap()
            .motion_generator_mode,
        MotionGeneratorMode::None
    );
    let mut cm = v5.clone();
    cm[2281] = 4;
    assert_eq!(
        RobotState::decode(Version::V5, &cm),
        Err(FciError::InvalidEnum {
            field: "controller_mode",
            value: 4
        })
    );
    let mut b = v5.clone();
    b[2323 + 3] = 2;
    assert_eq!(
        RobotState::decode(Version::V5, &b),
        Err(FciError::InvalidBool {
            field: "reflex_reason",
            value: 2
        })
    );

    let nan_state = RobotState {
        dq: [f64::NAN; 7],
        ..Default::default()
    };
    assert_eq!(
        nan_state.to_vec(Version::V5),
        Err(FciError::NonFinite { field: "dq" })
    );
    let none_v5 = RobotState {
        motion_generator_mode: MotionGeneratorMode::None,
        ..Default::default()
    };
    assert!(matches!(
        none_v5.to_vec(Version::V5),
        Err(FciError::FieldNotInVersion { version: 5, .. })
    ));
    let mut small = [0u8; 100];
    assert_eq!(
        RobotState::default().encode(Version::V10, &mut small),
        Err(FciError::BufferTooSmall {
            needed: 1377,
            available: 100
        })
    );
}

#[test]
fn command_errors_are_specific() {
    let ok = RobotCommand::torques(1, [0.0; 7])
        .to_vec(Version::V10)
        .unwrap();
    assert_eq!(
        RobotCommand::decode(Version::V5, &ok),
        Err(FciError::WrongSize {
            what: "RobotCommand",
            expected: 370,
            actual: 371
        })
    );
    let mut nan = ok.clone();
    nan[314..322].copy_from_slice(&f64::NAN.to_le_bytes());
    assert_eq!(
        RobotCommand::decode(Version::V10, &nan),
        Err(FciError::NonFinite { field: "tau_J_d" })
    );
    let mut b = ok.clone();
    b[370] = 2;
    assert_eq!(
        RobotCommand::decode(Version::V10, &b),
        Err(FciError::InvalidBool {
            field: "torque_command_finished",
            value: 2
        })
    );
    let mut b = ok;
    b[313] = 0xff;
    assert_eq!(
        RobotCommand::decode(Version::V10, &b),
        Err(FciError::InvalidBool {
            field: "motion_generation_finished",
            value: 0xff
        })
    );
    let inf = RobotCommand::torques(1, [f64::INFINITY; 7]);
    assert_eq!(
        inf.to_vec(Version::V5),
        Err(FciError::NonFinite { field: "tau_J_d" })
    );
}

#[test]
fn tcp_errors_are_specific() {
    let v5 = Version::V5;
    let mv = Request::Move(MoveRequest::torque_control(v5))
        .to_vec(v5, 1)
        .unwrap();
    // Header shorter than 12 bytes.
    assert!(matches!(
        Request::decode(v5, &mv[..11]),
        Err(FciError::Truncated {
            needed: 12,
            actual: 11,
            ..
        })
    ));
    // Slice shorter than the header's size field.
    assert_eq!(
        Request::decode(v5, &mv[..67]),
        Err(FciError::SizeMismatch {
            header: 68,
            actual: 67
        })
    );
    // A header that agrees with a short payload: wrong payload size.
    let mut short = mv[..60].to_vec();
    short[8..12].copy_from_slice(&60u32.to_le_bytes());
    assert!(matches!(
        Request::decode(v5, &short),
        Err(FciError::WrongSize {
            expected: 56,
            actual: 48,
            ..
        })
    ));
    // v5 Move bytes are not a valid v10 Move (113-byte payload).
    assert!(matches!(
        Request::decode(Version::V10, &mv),
        Err(FciError::WrongSize { expected: 113, .. })
    ));
    // Bad enums.
    let mut bad = mv.clone();
    bad[12] = 3;
    assert_eq!(
        Request::decode(v5, &bad),
        Err(FciError::InvalidEnum {
            field: "Move.controller_mode",
            value: 3
        })
    );
    let mut bad = mv.clone();
    bad[16] = 4; // kNone is v7+
    assert_eq!(
        Request::decode(v5, &bad),
        Err(FciError::InvalidEnum {
            field: "Move.motion_generator_mode",
            value: 4
        })
    );
    // NaN deviation.
    let mut bad = mv.clone();
    bad[20..28].copy_from_slice(&f64::NAN.to_le_bytes());
    assert!(matches!(
        Request::decode(v5, &bad),
        Err(FciError::NonFinite { .. })
    ));
    // Unknown ids.
    let mut bad = mv.clone();
    bad[0] = 14;
    assert_eq!(
        Request::decode(v5, &bad),
        Err(FciError::UnknownCommand {
            version: 5,
            command: 14
        })
    );
    assert_eq!(
        Request::decode_payload(v5, CommandKind::GetRobotModel, &[]),
        Err(FciError::CommandNotInVersion {
            command: CommandKind::GetRobotModel,
            version: 5
        })
    );
    assert!(matches!(
        Request::GetRobotModel.to_vec(v5, 0),
        Err(FciError::CommandNotInVersion {
            command: CommandKind::GetRobotModel,
            ..
        })
    ));
    // Fields a version cannot carry.
    let mut m = MoveRequest::torque_control(v5);
    m.use_async_motion_generator = true;
    assert!(matches!(
        Request::Move(m).to_vec(v5, 0),
        Err(FciError::FieldNotInVersion { version: 5, .. })
    ));
    // Unknown status.
    let resp = [0x01, 0, 0, 0, 1, 0, 0, 0, 13, 0, 0, 0, 10];
    assert!(matches!(
        Response::decode(v5, &resp),
        Err(FciError::UnknownStatus { code: 10, .. })
    ));
    // Variable payload over the limit, and non-UTF-8 URDF.
    let lib = Response::LoadModelLibrary(LoadModelLibraryResponse {
        status: LoadModelLibraryStatus::Success,
        library: vec![0; 100],
    })
    .to_vec(v5, 0)
    .unwrap();
    assert_eq!(
        Response::decode_with_limit(v5, &lib, 99),
        Err(FciError::MessageTooLarge { size: 100, max: 99 })
    );
    assert!(Response::decode_with_limit(v5, &lib, 100).is_ok());
    let mut urdf = Response::GetRobotModel(GetRobotModelResponse {
        status: GetRobotModelStatus::Success,
        urdf: "ab".into(),
    })
    .to_vec(Version::V10, 0)
    .unwrap();
    urdf[13] = 0xff;
    assert_eq!(
        Response::decode(Version::V10, &urdf),
        Err(FciError::InvalidUtf8)
    );
    // Unsupported versions.
    assert_eq!(Version::from_u16(4), Err(FciError::UnsupportedVersion(4)));
    assert_eq!(Version::from_u16(11), Err(FciError::UnsupportedVersion(11)));
    // Connect with a non-Connect command id.
    let mut c = Request::Connect(ConnectRequest {
        version: 5,
        udp_port: 1,
    })
    .to_vec(v5, 0)
    .unwrap();
    c[0] = 1;
    assert!(matches!(
        ConnectRequest::decode_message(&c),
        Err(FciError::InvalidEnum {
            field: "Connect.command",
            value: 1
        })
    ));
}

#[test]
fn gripper_errors_are_specific() {
    let homing = gripper::Request::Homing.to_vec(0).unwrap();
    let mut bad = homing.clone();
    bad[0] = 5;
    assert_eq!(
        gripper::Request::decode(&bad),
        Err(FciError::UnknownCommand {
            version: 3,
            command: 5
        })
    );
    assert!(matches!(
        gripper::Request::decode(&homing[..9]),
        Err(FciError::Truncated { needed: 10, .. })
    ));
    let mut mv = gripper::Request::Move {
        width: 0.04,
        speed: 0.1,
    }
    .to_vec(1)
    .unwrap();
    mv[10..18].copy_from_slice(&f64::NEG_INFINITY.to_le_bytes());
    assert_eq!(
        gripper::Request::decode(&mv),
        Err(FciError::NonFinite {
            field: "gripper Move"
        })
    );
    assert_eq!(
        gripper::Request::decode(&mv[..25]),
        Err(FciError::SizeMismatch {
            header: 26,
            actual: 25
        })
    );
    let mut f = gripper::GripperFramer::new(gripper::MAX_MESSAGE);
    f.push(&[2, 0, 0, 0, 0, 0, 51, 0, 0, 0]);
    assert_eq!(
        f.next_message(),
        Err(FciError::MessageTooLarge { size: 51, max: 50 })
    );
}
