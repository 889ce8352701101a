//! `bridge decode` on the FCI and Franka Hand wires.

use bridge::decode::{Direction, Options, Wire, decode, parse_hex};

fn opts(version: Option<u16>, direction: Option<Direction>) -> Options {
    Options {
        version,
        direction,
        can_id: None,
        ..Options::default()
    }
}

#[test]
fn fci_tcp_connect_v10() {
    let bytes = parse_hex("00000000 00000000 10000000 0a00 52d9").unwrap();
    let v = decode(Wire::FciTcp, &bytes, opts(Some(10), None)).unwrap();
    assert_eq!(v["command"], "Connect");
    assert_eq!(v["direction"], "request");
    assert_eq!(v["header"]["size"], 16);
    assert_eq!(v["message"]["Connect"]["version"], 10);
    assert_eq!(v["message"]["Connect"]["udp_port"], 55634);
}

#[test]
fn fci_tcp_move_response_default_version_5() {
    // Move response ReflexAborted: 6 in v5 (the default version).
    let bytes = parse_hex("01000000 04000000 0d000000 06").unwrap();
    let v = decode(Wire::FciTcp, &bytes, Options::default()).unwrap();
    assert_eq!(v["version"], 5);
    assert_eq!(v["direction"], "response");
    assert_eq!(v["direction_guessed"], true);
    assert_eq!(v["message"]["Move"], "ReflexAborted");
    // The same byte in v10 is StartAtSingularPoseRejected.
    let v10 = decode(
        Wire::FciTcp,
        &bytes,
        opts(Some(10), Some(Direction::Response)),
    )
    .unwrap();
    assert_eq!(v10["message"]["Move"], "StartAtSingularPoseRejected");
}

#[test]
fn fci_state_and_command() {
    let mut state = vec![0u8; 2373];
    state[0] = 9;
    state[2364] = 4; // robot_mode Reflex
    state[2323 + 25] = 1; // reflex_reason communication_constraints_violation
    let v = decode(Wire::Fci5State, &state, Options::default()).unwrap();
    assert_eq!(v["state"]["message_id"], 9);
    assert_eq!(v["state"]["robot_mode"], "Reflex");
    assert_eq!(
        v["state"]["reflex_reason"][0],
        "communication_constraints_violation"
    );
    assert!(decode(Wire::Fci10State, &state, Options::default()).is_err());

    let mut cmd = vec![0u8; 371];
    cmd[370] = 1;
    let v = decode(Wire::Fci10Command, &cmd, Options::default()).unwrap();
    assert_eq!(v["command"]["control"]["torque_command_finished"], true);
    let err = decode(Wire::Fci5Command, &cmd, Options::default()).unwrap_err();
    assert!(format!("{err:#}").contains("expected 370"), "{err:#}");
}

#[test]
fn gripper_wires() {
    let grasp = {
        let mut b = parse_hex("0200 03000000 32000000").unwrap();
        for x in [0.02f64, 0.005, 0.005, 0.05, 20.0] {
            b.extend(x.to_le_bytes());
        }
        b
    };
    let v = decode(Wire::GripperTcp, &grasp, Options::default()).unwrap();
    assert_eq!(v["command"], "Grasp");
    assert_eq!(v["message"]["Grasp"]["speed"], 0.05);
    assert_eq!(v["message"]["Grasp"]["epsilon_inner"], 0.005);
    let resp = parse_hex("0200 03000000 0c000000 0200").unwrap();
    let v = decode(Wire::GripperTcp, &resp, Options::default()).unwrap();
    assert_eq!(v["message"]["Grasp"], "Unsuccessful");

    let mut st = 1234u32.to_le_bytes().to_vec();
    st.extend(0.03f64.to_le_bytes());
    st.extend(0.081f64.to_le_bytes());
    st.push(1);
    st.extend(30u16.to_le_bytes());
    let v = decode(Wire::GripperState, &st, Options::default()).unwrap();
    assert_eq!(v["state"]["is_grasped"], true);
    assert_eq!(v["state"]["temperature"], 30);
    assert!(decode(Wire::GripperState, &st[..22], Options::default()).is_err());
}

#[test]
fn bad_input_gives_clear_errors() {
    let short = parse_hex("01000000 04000000").unwrap();
    let err = decode(Wire::FciTcp, &short, Options::default()).unwrap_err();
    assert!(format!("{err:#}").contains("header"), "{err:#}");
    let mismatch = parse_hex("01000000 04000000 0d000000").unwrap();
    let err = decode(Wire::FciTcp, &mismatch, Options::default()).unwrap_err();
    assert!(format!("{err:#}").contains("13 bytes but 12"), "{err:#}");
    let bad_version = parse_hex("02000000 04000000 0c000000").unwrap();
    assert!(decode(Wire::FciTcp, &bad_version, opts(Some(4), None)).is_err());
    let unknown = parse_hex("0e000000 04000000 0c000000").unwrap();
    let err = decode(Wire::FciTcp, &unknown, Options::default()).unwrap_err();
    assert!(
        format!("{err:#}").contains("unknown command id 14"),
        "{err:#}"
    );
}
