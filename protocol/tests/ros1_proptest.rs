//! Every ROS 1 decoder on arbitrary and mutated bytes: typed errors, never a panic, bounded
//! memory; encoders round-trip.

use proptest::prelude::*;
use protocol::ros1::http::{self, HttpDecoder};
use protocol::ros1::msg::*;
use protocol::ros1::tcpros::{ConnectionHeader, FrameDecoder, MAX_HEADER_LEN, encode_frame};
use protocol::ros1::wire::Time;
use protocol::ros1::xmlrpc::{self, Value};
use protocol::ros1::{MAX_FRAME_LEN, Ros1Error};

fn any_decode(bytes: &[u8]) {
    let _ = Header::decode(bytes);
    let _ = JointState::decode(bytes);
    let _ = JointCommand::decode(bytes);
    let _ = RobotAssemblyState::decode(bytes);
    let _ = JointLimits::decode(bytes);
    let _ = Float64::decode(bytes);
    let _ = Bool::decode(bytes);
    let _ = Empty::decode(bytes);
    let _ = UInt16::decode(bytes);
    let _ = ConnectionHeader::decode(bytes);
}

fn joint_state() -> impl Strategy<Value = JointState> {
    (
        any::<u32>(),
        any::<u32>(),
        any::<u32>(),
        "[a-z_0-9]{0,12}",
        prop::collection::vec("[a-z_0-9]{0,10}", 0..10),
        prop::collection::vec(any::<f64>(), 0..10),
        prop::collection::vec(-10.0f64..10.0, 0..10),
        prop::collection::vec(-10.0f64..10.0, 0..10),
    )
        .prop_map(
            |(seq, secs, nsecs, frame_id, name, position, velocity, effort)| JointState {
                header: Header {
                    seq,
                    stamp: Time { secs, nsecs },
                    frame_id,
                },
                name,
                position,
                velocity,
                effort,
            },
        )
}

fn joint_command() -> impl Strategy<Value = JointCommand> {
    (
        any::<u32>(),
        any::<i32>(),
        prop::collection::vec("[a-z_0-9]{0,10}", 0..8),
        prop::collection::vec(-5.0f64..5.0, 0..8),
        prop::collection::vec(-5.0f64..5.0, 0..8),
    )
        .prop_map(|(seq, mode, names, position, velocity)| JointCommand {
            header: Header {
                seq,
                ..Header::default()
            },
            mode,
            names,
            position,
            velocity,
            ..JointCommand::default()
        })
}

fn value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        any::<i32>().prop_map(Value::Int),
        any::<bool>().prop_map(Value::Bool),
        "[ -~]{0,16}".prop_map(Value::String),
        (-1e9f64..1e9).prop_map(Value::Double),
    ];
    leaf.prop_recursive(3, 24, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::btree_map("[a-zA-Z_]{1,8}", inner, 0..4).prop_map(Value::Struct),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        any_decode(&bytes);
        let mut f = FrameDecoder::new(256);
        f.extend(&bytes);
        while let Ok(Some(_)) = f.next_frame() {}
        let mut h = HttpDecoder::new();
        h.extend(&bytes);
        let _ = h.decode(true);
        if let Ok(s) = std::str::from_utf8(&bytes) {
            let _ = xmlrpc::decode_call(s);
            let _ = xmlrpc::decode_response(s);
        }
    }

    #[test]
    fn joint_state_round_trips_and_truncation_is_an_error(m in joint_state(), cut in any::<prop::sample::Index>()) {
        let bytes = m.to_bytes();
        let back = JointState::decode(&bytes).unwrap();
        prop_assert_eq!(back.to_bytes(), bytes.clone());
        let n = cut.index(bytes.len());
        let truncated = JointState::decode(&bytes[..n]);
        let is_truncated = matches!(truncated, Err(Ros1Error::Truncated { .. }));
        prop_assert!(is_truncated, "{:?}", truncated);
        let mut extra = bytes.clone();
        extra.push(0);
        prop_assert_eq!(JointState::decode(&extra), Err(Ros1Error::Trailing(1)));
    }

    #[test]
    fn joint_command_round_trips_and_mutations_never_panic(m in joint_command(), flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8)) {
        let bytes = m.to_bytes();
        prop_assert_eq!(JointCommand::decode(&bytes).unwrap(), m);
        let mut bad = bytes.clone();
        for (i, b) in flips {
            let i = i.index(bad.len());
            bad[i] = b;
        }
        if let Ok(c) = JointCommand::decode(&bad) {
            let _ = c.validate();
        }
    }

    #[test]
    fn huge_counts_are_refused_before_allocating(count in 1_000_000u32.., prefix in 0usize..3) {
        // A string[] / float64[] count far beyond the bytes present.
        let mut b = Header::default().to_bytes();
        if prefix > 0 { b.extend_from_slice(&2i32.to_le_bytes()); }
        b.extend_from_slice(&count.to_le_bytes());
        let r = JointCommand::decode(&b);
        let is_truncated = matches!(r, Err(Ros1Error::Truncated { .. }));
        prop_assert!(is_truncated, "{:?}", r);
    }

    #[test]
    fn frames_split_anywhere_reassemble(ms in prop::collection::vec(joint_state(), 1..5), chunk in 1usize..64) {
        let mut stream = Vec::new();
        for m in &ms { encode_frame(m, &mut stream); }
        let mut f = FrameDecoder::messages();
        let mut got = Vec::new();
        for c in stream.chunks(chunk) {
            f.extend(c);
            while let Some(b) = f.next_frame().unwrap() { got.push(JointState::decode(&b).unwrap()); }
        }
        prop_assert!(!f.is_partial());
        prop_assert_eq!(got.len(), ms.len());
    }

    #[test]
    fn oversized_frames_fail_at_the_length(len in (MAX_FRAME_LEN as u32 + 1)..) {
        let mut f = FrameDecoder::messages();
        f.extend(&len.to_le_bytes());
        let r = f.next_frame();
        let is_too_long = matches!(r, Err(Ros1Error::TooLong { .. }));
        prop_assert!(is_too_long);
    }

    #[test]
    fn connection_headers_round_trip(fields in prop::collection::btree_map("[a-z_]{1,12}", "[ -~]{0,40}", 0..8)) {
        let h = ConnectionHeader { fields };
        let bytes = h.encode();
        let n = u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize;
        prop_assert_eq!(n, bytes.len() - 4);
        prop_assert_eq!(ConnectionHeader::decode(&bytes[4..]).unwrap(), h);
    }

    #[test]
    fn xmlrpc_round_trips(method in "[a-zA-Z]{1,16}", params in prop::collection::vec(value(), 0..4)) {
        let xml = xmlrpc::encode_call(&method, &params);
        let (m, p) = xmlrpc::decode_call(&xml).unwrap();
        prop_assert_eq!(m, method);
        prop_assert_eq!(p, params.clone());
        for v in params {
            let r = xmlrpc::decode_response(&xmlrpc::encode_response(&v)).unwrap();
            prop_assert_eq!(r, xmlrpc::Response::Ok(v));
        }
    }

    #[test]
    fn http_split_anywhere(body in "[ -~]{0,300}", chunk in 1usize..50) {
        let req = http::encode_request("h:1", "/RPC2", &body);
        let mut d = HttpDecoder::new();
        let mut got = None;
        for c in req.chunks(chunk) {
            prop_assert!(got.is_none());
            d.extend(c);
            got = d.decode(false).unwrap();
        }
        let m = got.unwrap();
        prop_assert_eq!(m.body_text().unwrap(), body.as_str());
        prop_assert_eq!(m.start_line.as_str(), "POST /RPC2 HTTP/1.1");
    }
}

#[test]
fn hostile_inputs_give_typed_errors() {
    assert!(matches!(
        ConnectionHeader::decode(&[4, 0, 0, 0, b'a', b'b', b'c', b'd']),
        Err(Ros1Error::HeaderField(_))
    ));
    assert!(matches!(
        ConnectionHeader::decode(&vec![0; MAX_HEADER_LEN + 1]),
        Err(Ros1Error::TooLong { .. })
    ));
    let err = ConnectionHeader::from_pairs([("error", "md5sum mismatch")]);
    assert!(matches!(err.check_error(), Err(Ros1Error::PeerError(_))));
    let wrong = ConnectionHeader::from_pairs([("md5sum", "0123"), ("type", JointState::TYPE)]);
    assert!(matches!(
        wrong.check_type::<JointState>(),
        Err(Ros1Error::Mismatch { what: "md5sum", .. })
    ));
    let any = ConnectionHeader::from_pairs([("md5sum", "*"), ("type", "*")]);
    any.check_type::<JointState>().unwrap();
    // A billion-laughs style DTD is refused outright; deep nesting is bounded.
    let dtd = "<?xml version=\"1.0\"?><!DOCTYPE a [<!ENTITY x \"xx\">]><methodCall><methodName>a</methodName></methodCall>";
    assert!(xmlrpc::decode_call(dtd).is_err());
    let deep = format!(
        "<methodResponse><params><param>{}1{}</param></params></methodResponse>",
        "<value><array><data>".repeat(40),
        "</data></array></value>".repeat(40)
    );
    assert!(matches!(
        xmlrpc::decode_response(&deep),
        Err(Ros1Error::Xml(_))
    ));
    let mut d = HttpDecoder::new();
    d.extend(b"HTTP/1.1 200 OK\r\nContent-Length: 99999999\r\n\r\n");
    assert!(matches!(d.decode(false), Err(Ros1Error::TooLong { .. })));
    let mut d = HttpDecoder::new();
    d.extend(b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n");
    assert!(matches!(d.decode(false), Err(Ros1Error::Http(_))));
    let bad_cmd = JointCommand {
        mode: JointCommand::VELOCITY_MODE,
        names: vec!["right_j0".into()],
        velocity: vec![f64::NAN],
        ..JointCommand::default()
    };
    assert!(bad_cmd.validate().is_err());
}

#[test]
fn a_rospy_style_response_decodes() {
    // As Python's xmlrpc.client/server writes them (whitespace, untyped strings, i4).
    let xml = "<?xml version='1.0'?>\n<methodResponse>\n<params>\n<param>\n<value><array><data>\n<value><int>1</int></value>\n<value><string>ready on 127.0.0.1:40000</string></value>\n<value><array><data>\n<value><string>TCPROS</string></value>\n<value>127.0.0.1</value>\n<value><i4>40001</i4></value>\n</data></array></value>\n</data></array></value>\n</param>\n</params>\n</methodResponse>\n";
    let v = xmlrpc::ros_value(xmlrpc::decode_response(xml).unwrap()).unwrap();
    assert_eq!(
        v,
        Value::Array(vec!["TCPROS".into(), "127.0.0.1".into(), Value::Int(40001)])
    );
}
