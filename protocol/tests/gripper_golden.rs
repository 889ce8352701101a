//! Golden tests for the Franka Hand gripper protocol v3 (franka_gripper.md §1.3–1.5).

use protocol::fci::FciError;
use protocol::fci::gripper::*;

fn h(s: &str) -> Vec<u8> {
    hex::decode(s.replace(' ', "")).unwrap()
}

#[test]
fn connect_request_bytes_from_libfranka() {
    // [MOCK] bytes: version 3, udp_port 42622.
    let msg = h("0000 00000000 0e000000 0300 7ea6");
    let (hd, req) = Request::decode(&msg).unwrap();
    assert_eq!(
        hd,
        Header {
            command: 0,
            command_id: 0,
            size: 14
        }
    );
    assert_eq!(
        req,
        Request::Connect {
            version: 3,
            udp_port: 42622
        }
    );
    assert_eq!(req.to_vec(0).unwrap(), msg);
}

#[test]
fn grasp_wire_order_is_width_eps_inner_eps_outer_speed_force() {
    // [MOCK] grasp(0.02, speed 0.05, force 20, eps 0.005, 0.005) from libfranka 0.21.3, id 3.
    let mut msg = h("0200 03000000 32000000");
    for x in [0.02f64, 0.005, 0.005, 0.05, 20.0] {
        msg.extend(x.to_le_bytes());
    }
    let req = Request::Grasp(GraspRequest {
        width: 0.02,
        epsilon_inner: 0.005,
        epsilon_outer: 0.005,
        speed: 0.05,
        force: 20.0,
    });
    assert_eq!(req.to_vec(3).unwrap(), msg);
    assert_eq!(Request::decode(&msg).unwrap().1, req);
    // Asymmetric values catch a swapped order.
    let odd = Request::Grasp(GraspRequest {
        width: 1.0,
        epsilon_inner: 2.0,
        epsilon_outer: 3.0,
        speed: 4.0,
        force: 5.0,
    });
    let b = odd.to_vec(0).unwrap();
    for (i, x) in [1.0f64, 2.0, 3.0, 4.0, 5.0].iter().enumerate() {
        assert_eq!(&b[10 + 8 * i..18 + 8 * i], &x.to_le_bytes());
    }
}

#[test]
fn request_and_response_sizes() {
    let reqs = [
        (
            Request::Connect {
                version: 3,
                udp_port: 1,
            },
            14usize,
            0u16,
        ),
        (Request::Homing, 10, 1),
        (
            Request::Grasp(GraspRequest {
                width: 0.0,
                epsilon_inner: 0.005,
                epsilon_outer: 0.005,
                speed: 0.1,
                force: 60.0,
            }),
            50,
            2,
        ),
        (
            Request::Move {
                width: 0.08,
                speed: 0.1,
            },
            26,
            3,
        ),
        (Request::Stop, 10, 4),
    ];
    for (req, size, id) in reqs {
        let b = req.to_vec(5).unwrap();
        assert_eq!(b.len(), size, "{req:?}");
        assert_eq!(
            Header::decode(&b).unwrap(),
            Header {
                command: id,
                command_id: 5,
                size: size as u32
            }
        );
    }
    assert_eq!(
        Response::Connect {
            status: ConnectStatus::Success,
            version: 3
        }
        .to_vec(0)
        .unwrap(),
        h("0000 00000000 0e000000 0000 0300")
    );
    assert_eq!(
        Response::Homing(Status::Success).to_vec(1).unwrap(),
        h("0100 01000000 0c000000 0000")
    );
    assert_eq!(
        Response::Grasp(Status::Unsuccessful).to_vec(2).unwrap(),
        h("0200 02000000 0c000000 0200")
    );
    assert_eq!(
        Response::Move(Status::Aborted).to_vec(3).unwrap(),
        h("0300 03000000 0c000000 0300")
    );
    assert_eq!(
        Response::Stop(Status::Fail).to_vec(4).unwrap(),
        h("0400 04000000 0c000000 0100")
    );
}

#[test]
fn status_codes() {
    assert_eq!(Status::from_code(0).unwrap(), Status::Success);
    assert_eq!(Status::from_code(1).unwrap(), Status::Fail);
    assert_eq!(Status::from_code(2).unwrap(), Status::Unsuccessful);
    assert_eq!(Status::from_code(3).unwrap(), Status::Aborted);
    assert!(matches!(
        Status::from_code(4),
        Err(FciError::UnknownStatus { code: 4, .. })
    ));
    assert!(matches!(
        Response::decode(&h("0100 01000000 0c000000 ffff")),
        Err(FciError::UnknownStatus { code: 65535, .. })
    ));
    assert!(matches!(
        Response::decode(&h("0000 00000000 0e000000 0200 0300")),
        Err(FciError::UnknownStatus { code: 2, .. })
    ));
}

#[test]
fn response_size_11_is_rejected() {
    // libfranka throws "Incorrect TCP message size." for a Homing reply of size 11.
    assert!(matches!(
        Response::decode(&h("0100 01000000 0b000000 00")),
        Err(FciError::WrongSize {
            expected: 2,
            actual: 1,
            ..
        })
    ));
}

#[test]
fn gripper_state_layout_23_bytes() {
    let s = GripperState {
        message_id: 1234,
        width: 0.081,
        max_width: 0.082,
        is_grasped: true,
        temperature: 30,
    };
    let b = s.to_bytes().unwrap();
    let mut expect = 1234u32.to_le_bytes().to_vec();
    expect.extend(0.081f64.to_le_bytes());
    expect.extend(0.082f64.to_le_bytes());
    expect.push(1);
    expect.extend(30u16.to_le_bytes());
    assert_eq!(b.to_vec(), expect);
    assert_eq!(b.len(), 23);
    assert_eq!(GripperState::decode(&b).unwrap(), s);
    assert!(matches!(
        GripperState::decode(&b[..22]),
        Err(FciError::WrongSize {
            expected: 23,
            actual: 22,
            ..
        })
    ));
    assert!(matches!(
        GripperState::decode(&[0u8; 30]),
        Err(FciError::WrongSize {
            expected: 23,
            actual: 30,
            ..
        })
    ));
    let mut bad = b;
    bad[20] = 2;
    assert!(matches!(
        GripperState::decode(&bad),
        Err(FciError::InvalidBool {
            field: "is_grasped",
            value: 2
        })
    ));
    let mut nan = b;
    nan[4..12].copy_from_slice(&f64::NAN.to_le_bytes());
    assert_eq!(
        GripperState::decode(&nan),
        Err(FciError::NonFinite { field: "width" })
    );
}

#[test]
fn framer_splits_a_gripper_session() {
    let msgs = [
        Request::Connect {
            version: 3,
            udp_port: 42622,
        }
        .to_vec(0)
        .unwrap(),
        Request::Homing.to_vec(1).unwrap(),
        Request::Move {
            width: 0.04,
            speed: 0.1,
        }
        .to_vec(2)
        .unwrap(),
        Request::Stop.to_vec(3).unwrap(),
    ];
    let stream: Vec<u8> = msgs.concat();
    let mut f = GripperFramer::new(MAX_MESSAGE);
    let mut out = Vec::new();
    for chunk in stream.chunks(7) {
        let mut input = chunk;
        while !input.is_empty() {
            let n = f.push(input);
            input = &input[n..];
            while let Some(m) = f.next_message().unwrap() {
                out.push(m.bytes.to_vec());
            }
        }
    }
    assert_eq!(out, msgs.to_vec());
    let mut f = GripperFramer::new(MAX_MESSAGE);
    f.push(&h("0100 00000000 09000000"));
    assert_eq!(
        f.next_message(),
        Err(FciError::SizeBelowHeader {
            size: 9,
            header_len: 10
        })
    );
}
