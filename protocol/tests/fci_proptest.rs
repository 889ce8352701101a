//! Property tests: decode(encode(x)) == x for every FCI and gripper message type, in every
//! version. v10 RobotState values are drawn exactly representable in f32.

use proptest::prelude::*;
use proptest::sample::Index;
use protocol::fci::gripper;
use protocol::fci::*;

fn version() -> impl Strategy<Value = Version> {
    proptest::sample::select(Version::ALL.to_vec())
}

/// Finite f64, including signed zero, subnormals and extremes.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0e4f64..1.0e4,
        1 => proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO,
        1 => Just(f64::MAX),
        1 => Just(-0.0),
    ]
}

/// Finite f32 widened to f64 (survives the v10 narrowing exactly).
fn f32_exact() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => (-1.0e4f32..1.0e4).prop_map(f64::from),
        1 => (proptest::num::f32::NORMAL | proptest::num::f32::SUBNORMAL | proptest::num::f32::ZERO)
            .prop_map(f64::from),
        1 => Just(f64::from(f32::MAX)),
    ]
}

fn pick<T: Copy>(items: &[T], i: &Index) -> T {
    items[i.index(items.len())]
}

/// Takes floats from a pool, in order.
struct Pool<'a>(std::slice::Iter<'a, f64>);
impl Pool<'_> {
    fn one(&mut self) -> f64 {
        *self.0.next().expect("pool large enough")
    }
    fn arr<const N: usize>(&mut self) -> [f64; N] {
        std::array::from_fn(|_| self.one())
    }
}

const STATE_FLOATS: usize = 330;

fn state_for(v: Version) -> impl Strategy<Value = RobotState> {
    let floats = if v.has_float_state() {
        proptest::collection::vec(f32_exact(), STATE_FLOATS).boxed()
    } else {
        proptest::collection::vec(any_f64(), STATE_FLOATS).boxed()
    };
    (
        floats,
        any::<u64>(),
        any::<[Index; 3]>(),
        any::<u64>(),
        any::<u64>(),
    )
        .prop_map(move |(f, message_id, idx, e, r)| {
            let mut p = Pool(f.iter());
            let mgs: Vec<MotionGeneratorMode> = [
                MotionGeneratorMode::Idle,
                MotionGeneratorMode::JointPosition,
                MotionGeneratorMode::JointVelocity,
                MotionGeneratorMode::CartesianPosition,
                MotionGeneratorMode::CartesianVelocity,
                MotionGeneratorMode::None,
            ]
            .into_iter()
            .filter(|m| m.code(v).is_some())
            .collect();
            let mut s = RobotState {
                message_id,
                o_t_ee: p.arr(),
                o_t_ee_d: p.arr(),
                f_t_ee: p.arr(),
                ee_t_k: p.arr(),
                f_t_ne: p.arr(),
                ne_t_ee: p.arr(),
                m_ee: p.one(),
                i_ee: p.arr(),
                f_x_cee: p.arr(),
                m_load: p.one(),
                i_load: p.arr(),
                f_x_cload: p.arr(),
                elbow: p.arr(),
                elbow_d: p.arr(),
                tau_j: p.arr(),
                tau_j_d: p.arr(),
                dtau_j: p.arr(),
                q: p.arr(),
                q_d: p.arr(),
                dq: p.arr(),
                dq_d: p.arr(),
                ddq_d: p.arr(),
                joint_contact: p.arr(),
                cartesian_contact: p.arr(),
                joint_collision: p.arr(),
                cartesian_collision: p.arr(),
                tau_ext_hat_filtered: p.arr(),
                o_f_ext_hat_k: p.arr(),
                k_f_ext_hat_k: p.arr(),
                o_dp_ee_d: p.arr(),
                o_ddp_o: p.arr(),
                elbow_c: p.arr(),
                delbow_c: p.arr(),
                ddelbow_c: p.arr(),
                o_t_ee_c: p.arr(),
                o_dp_ee_c: p.arr(),
                o_ddp_ee_c: p.arr(),
                theta: p.arr(),
                dtheta: p.arr(),
                motion_generator_mode: pick(&mgs, &idx[0]),
                controller_mode: pick(
                    &[
                        ControllerMode::JointImpedance,
                        ControllerMode::CartesianImpedance,
                        ControllerMode::ExternalController,
                        ControllerMode::Other,
                    ],
                    &idx[1],
                ),
                errors: Errors::from_bits(e),
                reflex_reason: Errors::from_bits(r),
                robot_mode: pick(
                    &[
                        RobotMode::Other,
                        RobotMode::Idle,
                        RobotMode::Move,
                        RobotMode::Guiding,
                        RobotMode::Reflex,
                        RobotMode::UserStopped,
                        RobotMode::AutomaticErrorRecovery,
                    ],
                    &idx[2],
                ),
                control_command_success_rate: p.one(),
                ..Default::default()
            };
            if v.has_float_state() {
                s.accelerometer_top = std::array::from_fn(|_| p.arr());
                s.accelerometer_bottom = std::array::from_fn(|_| p.arr());
            }
            s
        })
}

fn command_for(v: Version) -> impl Strategy<Value = RobotCommand> {
    (
        proptest::collection::vec(any_f64(), 45),
        any::<u64>(),
        any::<[bool; 3]>(),
    )
        .prop_map(move |(f, message_id, b)| {
            let mut p = Pool(f.iter());
            RobotCommand {
                message_id,
                motion: MotionGeneratorCommand {
                    q_c: p.arr(),
                    dq_c: p.arr(),
                    o_t_ee_c: p.arr(),
                    o_dp_ee_c: p.arr(),
                    elbow_c: p.arr(),
                    valid_elbow: b[0],
                    motion_generation_finished: b[1],
                },
                control: ControllerCommand {
                    tau_j_d: p.arr(),
                    torque_command_finished: b[2] && v.has_torque_command_finished(),
                },
            }
        })
}

#[derive(Debug, Clone)]
struct Material {
    floats: Vec<f64>,
    bools: [bool; 8],
    u16s: [u16; 2],
    i: i32,
    idx: [Index; 4],
    bytes: Vec<u8>,
    text: String,
}

fn material() -> impl Strategy<Value = Material> {
    (
        proptest::collection::vec(any_f64(), 60),
        any::<[bool; 8]>(),
        any::<[u16; 2]>(),
        any::<i32>(),
        any::<[Index; 4]>(),
        proptest::collection::vec(any::<u8>(), 0..300),
        ".{0,80}",
    )
        .prop_map(|(floats, bools, u16s, i, idx, bytes, text)| Material {
            floats,
            bools,
            u16s,
            i,
            idx,
            bytes,
            text,
        })
}

fn kinds_in(v: Version) -> Vec<CommandKind> {
    CommandKind::ALL
        .into_iter()
        .filter(|k| k.id(v).is_some())
        .collect()
}

fn make_request(v: Version, m: &Material) -> Request {
    let mut p = Pool(m.floats.iter());
    match pick(&kinds_in(v), &m.idx[0]) {
        CommandKind::Connect => Request::Connect(ConnectRequest {
            version: m.u16s[0],
            udp_port: m.u16s[1],
        }),
        CommandKind::Move => {
            let mgs: Vec<_> = [
                MoveMotionGeneratorMode::JointPosition,
                MoveMotionGeneratorMode::JointVelocity,
                MoveMotionGeneratorMode::CartesianPosition,
                MoveMotionGeneratorMode::CartesianVelocity,
                MoveMotionGeneratorMode::None,
            ]
            .into_iter()
            .filter(|g| g.code(v).is_some())
            .collect();
            let [a, b, c, d, e, f] = p.arr();
            let asyn = v.has_async_move();
            Request::Move(MoveRequest {
                controller_mode: pick(
                    &[
                        MoveControllerMode::JointImpedance,
                        MoveControllerMode::CartesianImpedance,
                        MoveControllerMode::ExternalController,
                    ],
                    &m.idx[1],
                ),
                motion_generator_mode: pick(&mgs, &m.idx[2]),
                maximum_path_deviation: Deviation {
                    translation: a,
                    rotation: b,
                    elbow: c,
                },
                maximum_goal_pose_deviation: Deviation {
                    translation: d,
                    rotation: e,
                    elbow: f,
                },
                use_async_motion_generator: asyn && m.bools[0],
                maximum_velocity: if asyn { p.arr() } else { [0.0; 7] },
            })
        }
        CommandKind::StopMove => Request::StopMove,
        CommandKind::GetCartesianLimit => {
            Request::GetCartesianLimit(GetCartesianLimitRequest { id: m.i })
        }
        CommandKind::SetCollisionBehavior => {
            Request::SetCollisionBehavior(SetCollisionBehaviorRequest {
                lower_torque_thresholds_acceleration: p.arr(),
                upper_torque_thresholds_acceleration: p.arr(),
                lower_torque_thresholds_nominal: p.arr(),
                upper_torque_thresholds_nominal: p.arr(),
                lower_force_thresholds_acceleration: p.arr(),
                upper_force_thresholds_acceleration: p.arr(),
                lower_force_thresholds_nominal: p.arr(),
                upper_force_thresholds_nominal: p.arr(),
            })
        }
        CommandKind::SetJointImpedance => Request::SetJointImpedance(p.arr()),
        CommandKind::SetCartesianImpedance => Request::SetCartesianImpedance(p.arr()),
        CommandKind::SetGuidingMode => Request::SetGuidingMode(SetGuidingModeRequest {
            guiding_mode: [
                m.bools[0], m.bools[1], m.bools[2], m.bools[3], m.bools[4], m.bools[5],
            ],
            nullspace: m.bools[6],
        }),
        CommandKind::SetEeToK => Request::SetEeToK(p.arr()),
        CommandKind::SetNeToEe => Request::SetNeToEe(p.arr()),
        CommandKind::SetLoad => Request::SetLoad(SetLoadRequest {
            m_load: p.one(),
            f_x_cload: p.arr(),
            i_load: p.arr(),
        }),
        CommandKind::SetFilters => Request::SetFilters(SetFiltersRequest {
            joint_position_filter_frequency: p.one(),
            joint_velocity_filter_frequency: p.one(),
            cartesian_position_filter_frequency: p.one(),
            cartesian_velocity_filter_frequency: p.one(),
            controller_filter_frequency: p.one(),
        }),
        CommandKind::AutomaticErrorRecovery => Request::AutomaticErrorRecovery,
        CommandKind::LoadModelLibrary => Request::LoadModelLibrary(LoadModelLibraryRequest {
            architecture: pick(
                &[
                    Architecture::X64,
                    Architecture::X86,
                    Architecture::Arm,
                    Architecture::Arm64,
                ],
                &m.idx[1],
            ),
            system: pick(&[System::Linux, System::Windows], &m.idx[2]),
        }),
        CommandKind::GetRobotModel => Request::GetRobotModel,
    }
}

fn status<T: Copy>(all: &[T], code: impl Fn(T) -> Option<u8>, i: &Index) -> T {
    let valid: Vec<T> = all.iter().copied().filter(|s| code(*s).is_some()).collect();
    pick(&valid, i)
}

fn make_response(v: Version, m: &Material) -> Response {
    let mut p = Pool(m.floats.iter());
    let i = &m.idx[3];
    let setter = || status(SetterStatus::ALL, |s| s.code(v), i);
    match pick(&kinds_in(v), &m.idx[0]) {
        CommandKind::Connect => Response::Connect(ConnectResponse {
            status: status(ConnectStatus::ALL, |s| s.code(v), i),
            version: m.u16s[0],
        }),
        CommandKind::Move => Response::Move(status(MoveStatus::ALL, |s| s.code(v), i)),
        CommandKind::StopMove => Response::StopMove(status(StopMoveStatus::ALL, |s| s.code(v), i)),
        CommandKind::GetCartesianLimit => Response::GetCartesianLimit(GetCartesianLimitResponse {
            status: setter(),
            object_world_size: p.arr(),
            object_frame: p.arr(),
            object_activation: m.bools[0],
        }),
        CommandKind::SetCollisionBehavior => Response::SetCollisionBehavior(setter()),
        CommandKind::SetJointImpedance => Response::SetJointImpedance(setter()),
        CommandKind::SetCartesianImpedance => Response::SetCartesianImpedance(setter()),
        CommandKind::SetGuidingMode => Response::SetGuidingMode(setter()),
        CommandKind::SetEeToK => Response::SetEeToK(setter()),
        CommandKind::SetNeToEe => Response::SetNeToEe(setter()),
        CommandKind::SetLoad => Response::SetLoad(setter()),
        CommandKind::SetFilters => Response::SetFilters(setter()),
        CommandKind::AutomaticErrorRecovery => Response::AutomaticErrorRecovery(status(
            AutomaticErrorRecoveryStatus::ALL,
            |s| s.code(v),
            i,
        )),
        CommandKind::LoadModelLibrary => Response::LoadModelLibrary(LoadModelLibraryResponse {
            status: status(LoadModelLibraryStatus::ALL, |s| s.code(v), i),
            library: m.bytes.clone(),
        }),
        CommandKind::GetRobotModel => Response::GetRobotModel(GetRobotModelResponse {
            status: status(GetRobotModelStatus::ALL, |s| s.code(v), i),
            urdf: m.text.clone(),
        }),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn robot_state_round_trip((v, s) in version().prop_flat_map(|v| (Just(v), state_for(v)))) {
        let bytes = s.to_vec(v).unwrap();
        prop_assert_eq!(bytes.len(), RobotState::size(v));
        prop_assert_eq!(RobotState::decode(v, &bytes).unwrap(), s);
    }

    #[test]
    fn f32_exact_state_round_trips_through_both_layouts(s in state_for(Version::V10)) {
        // The same state (f32-exact values) round-trips through both layouts; v5 has no
        // `None` motion generator and no accelerometers.
        let mut s = s;
        if s.motion_generator_mode == MotionGeneratorMode::None {
            s.motion_generator_mode = MotionGeneratorMode::Idle;
        }
        let back5 = RobotState::decode(Version::V5, &s.to_vec(Version::V5).unwrap()).unwrap();
        let back10 = RobotState::decode(Version::V10, &s.to_vec(Version::V10).unwrap()).unwrap();
        prop_assert_eq!(&back10, &s);
        let mut expect5 = s.clone();
        expect5.accelerometer_top = [[0.0; 3]; 6];
        expect5.accelerometer_bottom = [[0.0; 3]; 6];
        prop_assert_eq!(back5, expect5);
    }

    #[test]
    fn robot_command_round_trip((v, c) in version().prop_flat_map(|v| (Just(v), command_for(v)))) {
        let bytes = c.to_vec(v).unwrap();
        prop_assert_eq!(bytes.len(), RobotCommand::size(v));
        prop_assert_eq!(RobotCommand::decode(v, &bytes).unwrap(), c);
    }

    #[test]
    fn request_round_trip(v in version(), m in material(), id in any::<u32>()) {
        let req = make_request(v, &m);
        let bytes = req.to_vec(v, id).unwrap();
        prop_assert_eq!(bytes.len(), req.encoded_len(v));
        let (h, back) = Request::decode(v, &bytes).unwrap();
        prop_assert_eq!(h.command_id, id);
        prop_assert_eq!(Some(h.command), req.kind().id(v));
        prop_assert_eq!(back, req);
    }

    #[test]
    fn response_round_trip(v in version(), m in material(), id in any::<u32>()) {
        let resp = make_response(v, &m);
        let bytes = resp.to_vec(v, id).unwrap();
        let (h, back) = Response::decode(v, &bytes).unwrap();
        prop_assert_eq!(h.command_id, id);
        prop_assert_eq!(h.size as usize, bytes.len());
        prop_assert_eq!(back, resp);
    }

    #[test]
    fn header_round_trip(command in any::<u32>(), command_id in any::<u32>(), size in 12u32..) {
        let h = Header { command, command_id, size };
        prop_assert_eq!(Header::decode(&h.to_bytes()).unwrap(), h);
    }

    #[test]
    fn framer_reassembles_any_chunking(v in version(), ms in proptest::collection::vec(material(), 1..6), chunk in 1usize..64) {
        let msgs: Vec<Vec<u8>> = ms.iter().enumerate().map(|(i, m)| make_request(v, m).to_vec(v, i as u32).unwrap()).collect();
        let stream = msgs.concat();
        let mut f = TcpFramer::new(1024);
        let mut out = Vec::new();
        for c in stream.chunks(chunk) {
            let mut input = c;
            while !input.is_empty() {
                let n = f.push(input);
                input = &input[n..];
                while let Some(m) = f.next_message().unwrap() {
                    out.push(m.bytes.to_vec());
                }
            }
        }
        prop_assert_eq!(out, msgs);
    }

    #[test]
    fn gripper_request_round_trip(k in 0usize..5, f in proptest::collection::vec(any_f64(), 5), u in any::<[u16; 2]>(), id in any::<u32>()) {
        let req = match k {
            0 => gripper::Request::Connect { version: u[0], udp_port: u[1] },
            1 => gripper::Request::Homing,
            2 => gripper::Request::Grasp(gripper::GraspRequest { width: f[0], epsilon_inner: f[1], epsilon_outer: f[2], speed: f[3], force: f[4] }),
            3 => gripper::Request::Move { width: f[0], speed: f[1] },
            _ => gripper::Request::Stop,
        };
        let bytes = req.to_vec(id).unwrap();
        prop_assert_eq!(gripper::Request::decode(&bytes).unwrap(), (gripper::Header { command: k as u16, command_id: id, size: bytes.len() as u32 }, req));
    }

    #[test]
    fn gripper_response_round_trip(k in 0usize..5, s in 0u16..4, ver in any::<u16>(), id in any::<u32>()) {
        let st = gripper::Status::from_code(s).unwrap();
        let resp = match k {
            0 => gripper::Response::Connect { status: gripper::ConnectStatus::from_code(s % 2).unwrap(), version: ver },
            1 => gripper::Response::Homing(st),
            2 => gripper::Response::Grasp(st),
            3 => gripper::Response::Move(st),
            _ => gripper::Response::Stop(st),
        };
        let bytes = resp.to_vec(id).unwrap();
        prop_assert_eq!(gripper::Response::decode(&bytes).unwrap().1, resp);
    }

    #[test]
    fn gripper_state_round_trip(message_id in any::<u32>(), width in any_f64(), max_width in any_f64(), is_grasped in any::<bool>(), temperature in any::<u16>()) {
        let s = gripper::GripperState { message_id, width, max_width, is_grasped, temperature };
        prop_assert_eq!(gripper::GripperState::decode(&s.to_bytes().unwrap()).unwrap(), s);
    }
}
