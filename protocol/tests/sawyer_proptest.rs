//! Property tests: decode(encode(x)) == x for every Sawyer datagram body.

use proptest::prelude::*;
use protocol::sawyer::datagram::Body;
use protocol::sawyer::*;

fn finite() -> impl Strategy<Value = f64> {
    prop::num::f64::NORMAL | prop::num::f64::ZERO | prop::num::f64::SUBNORMAL
}

/// 1..=7 distinct arm joint names in random order.
fn names() -> impl Strategy<Value = Vec<String>> {
    (Just(JOINT_NAMES.to_vec()).prop_shuffle(), 1usize..=7)
        .prop_map(|(all, k)| all.into_iter().take(k).map(str::to_owned).collect())
}

fn array(n: usize, required: bool) -> BoxedStrategy<Vec<f64>> {
    let full = prop::collection::vec(finite(), n);
    if required {
        full.boxed()
    } else {
        prop_oneof![Just(Vec::new()), full].boxed()
    }
}

fn joint_command() -> impl Strategy<Value = JointCommand> {
    (names(), 1i32..=4).prop_flat_map(|(names, mode)| {
        let n = names.len();
        (
            Just(names),
            Just(mode),
            array(n, mode == 1 || mode == 4),
            array(n, mode == 2 || mode == 4),
            array(n, mode == 4),
            array(n, mode == 3),
        )
            .prop_map(|(names, mode, position, velocity, acceleration, effort)| {
                JointCommand {
                    mode,
                    names,
                    position,
                    velocity,
                    acceleration,
                    effort,
                }
            })
    })
}

fn joint_state() -> impl Strategy<Value = JointState> {
    prop::collection::vec(Just(()), 0..=7)
        .prop_flat_map(|v| {
            let n = v.len();
            (
                Just(
                    JOINT_NAMES[..n]
                        .iter()
                        .map(|s| s.to_string())
                        .collect::<Vec<_>>(),
                ),
                array(n, false),
                array(n, false),
                array(n, false),
            )
        })
        .prop_map(|(names, position, velocity, effort)| JointState {
            names,
            position,
            velocity,
            effort,
        })
}

fn robot_state() -> impl Strategy<Value = RobotState> {
    (any::<[bool; 6]>(), 0i32..=3, 0i32..=4).prop_map(|(b, button, source)| RobotState {
        homed: b[0],
        ready: b[1],
        enabled: b[2],
        stopped: b[3],
        error: b[4],
        low_voltage: b[5],
        estop_button: button,
        estop_source: source,
    })
}

fn body() -> impl Strategy<Value = Body> {
    prop_oneof![
        joint_command().prop_map(Body::JointCommand),
        joint_state().prop_map(Body::JointState),
        robot_state().prop_map(Body::RobotState),
        Just(Body::Enable(EnableRequest {})),
        Just(Body::Disable(DisableRequest {})),
        Just(Body::Reset(ResetRequest {})),
        Just(Body::Stop(StopRequest {})),
        (0.0f64..=10.0).prop_map(|t| Body::SetCommandTimeout(SetCommandTimeout { timeout_s: t })),
        (1u32..=800).prop_map(|r| Body::SetPublishRate(SetPublishRate { rate_hz: r })),
        (0.0f64..=1.0).prop_map(|r| Body::SetSpeedRatio(SetSpeedRatio { ratio: r })),
    ]
}

fn datagram() -> impl Strategy<Value = Datagram> {
    (any::<u64>(), any::<u64>(), any::<i64>(), body()).prop_map(|(sequence, mono, wall, body)| {
        Datagram {
            sequence,
            sent: Some(Timestamp {
                monotonic_ns: mono,
                wall_clock_ns: wall,
            }),
            body: Some(body),
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]

    #[test]
    fn datagram_round_trip(d in datagram()) {
        let bytes = encode_datagram_to_vec(&d).unwrap();
        prop_assert!(bytes.len() <= MAX_DATAGRAM_LEN);
        prop_assert_eq!(decode_datagram(&bytes), Ok(d));
    }

    #[test]
    fn encode_into_buffer_matches_vec(d in datagram()) {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let n = encode_datagram(&d, &mut buf).unwrap();
        prop_assert_eq!(&buf[..n], &encode_datagram_to_vec(&d).unwrap()[..]);
    }
}
