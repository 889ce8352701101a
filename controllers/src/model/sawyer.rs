//! Rethink Sawyer: forward kinematics and geometric Jacobians of `right_hand`, from the official
//! URDF (`RethinkRobotics/sawyer_robot` `sawyer_base.urdf.xacro`, `gazebo:=false`), with the
//! literal numbers of the URDF so results match the reference to ~1e-12.
//!
//! Base frame = `base` (= `right_arm_base_link`, identity mount). `head_pan` is not part of the
//! arm chain. Joint 6 has a ±270° range and is never wrapped.

use std::sync::LazyLock;

use nalgebra::{Isometry3, Matrix4};

use super::chain::{self, Chain, Xf};
use super::{Jacobian, JointLimits, Joints};

/// Arm joint names, in the order of every [`Joints`] value of this module.
pub const JOINT_NAMES: [&str; 7] = [
    "right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6",
];

/// Intera's named pose `neutral` (rad), `named_poses.yaml`.
pub const NEUTRAL: [f64; 7] = [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161];

/// `right_hand` offset along `right_l6`'s z axis (m).
pub const HAND_OFFSET: f64 = 0.0245;

/// Acceleration limits of the Sawyer *simulator* (`sawyer_gazebo/config/acceleration_limits.yaml`,
/// rad/s²). The real robot publishes its own; these are not part of [`limits`].
pub const SIM_ACCELERATION_LIMITS: [f64; 7] = [10.0, 8.0, 10.0, 10.0, 12.0, 12.0, 12.0];

/// The URDF's literal π/2 in joint origins (deliberately not `FRAC_PI_2`: the reference values
/// were computed from the literal).
#[allow(clippy::approx_constant)]
const HALF_PI_URDF: f64 = 1.57079632679;
/// The URDF's literal π in `right_j6`'s origin yaw.
#[allow(clippy::approx_constant)]
const PI_URDF: f64 = 3.1416;
/// The URDF's literal π/2 in the `right_hand` yaw.
#[allow(clippy::approx_constant)]
const HALF_PI_HAND_URDF: f64 = 1.570796;

/// The chain base → right_l6 and the fixed right_l6 → right_hand transform.
struct SawyerChain {
    chain: Chain,
    hand: Xf,
}

static CHAIN: LazyLock<SawyerChain> = LazyLock::new(|| SawyerChain {
    chain: Chain {
        origins: [
            // right_arm_mount (identity) · right_j0
            Xf::urdf([0.0, 0.0, 0.08], [0.0, 0.0, 0.0]),
            Xf::urdf([0.081, 0.05, 0.237], [-HALF_PI_URDF, HALF_PI_URDF, 0.0]),
            Xf::urdf([0.0, -0.14, 0.1425], [HALF_PI_URDF, 0.0, 0.0]),
            Xf::urdf([0.0, -0.042, 0.26], [-HALF_PI_URDF, 0.0, 0.0]),
            Xf::urdf([0.0, -0.125, -0.1265], [HALF_PI_URDF, 0.0, 0.0]),
            Xf::urdf([0.0, 0.031, 0.275], [-HALF_PI_URDF, 0.0, 0.0]),
            // The −0.17453 rad pitch is the 10° tilted wrist flange.
            Xf::urdf([0.0, -0.11, 0.1053], [-HALF_PI_URDF, -0.17453, PI_URDF]),
        ],
    },
    hand: Xf::urdf([0.0, 0.0, HAND_OFFSET], [0.0, 0.0, HALF_PI_HAND_URDF]),
});

/// Official URDF limits: position, velocity (rad/s) and effort (Nm). No acceleration or
/// torque-rate limit is published in the URDF (see [`SIM_ACCELERATION_LIMITS`]).
pub fn limits() -> JointLimits {
    JointLimits {
        q_min: Joints::from_column_slice(&[
            -3.0503, -3.8095, -3.0426, -3.0439, -2.9761, -2.9761, -4.7124,
        ]),
        q_max: Joints::from_column_slice(&[3.0503, 2.2736, 3.0426, 3.0439, 2.9761, 2.9761, 4.7124]),
        dq_max: Joints::from_column_slice(&[1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545]),
        ddq_max: None,
        tau_max: Joints::from_column_slice(&[80.0, 80.0, 40.0, 40.0, 9.0, 9.0, 9.0]),
        dtau_max: None,
    }
}

fn hand_xf(q: &Joints) -> ([Xf; 7], Xf) {
    let c = &*CHAIN;
    let f = c.chain.frames(q);
    let t = f[6].mul(&c.hand);
    (f, t)
}

/// Base-to-link transforms of `right_l0` .. `right_l6`.
pub fn link_poses(q: &Joints) -> [Isometry3<f64>; 7] {
    let f = CHAIN.chain.frames(q);
    let mut out = [Isometry3::identity(); 7];
    for (o, x) in out.iter_mut().zip(f.iter()) {
        *o = x.to_isometry();
    }
    out
}

/// Pose of `right_hand` in `base`.
pub fn forward_kinematics(q: &Joints) -> Isometry3<f64> {
    hand_xf(q).1.to_isometry()
}

/// Pose of `right_hand` in `base` as a homogeneous 4×4 matrix.
pub fn forward_kinematics_matrix(q: &Joints) -> Matrix4<f64> {
    let t = hand_xf(q).1;
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&t.r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t.p);
    m
}

/// Geometric Jacobian of the `right_hand` origin, base axes.
pub fn jacobian_base(q: &Joints) -> Jacobian {
    let (f, t) = hand_xf(q);
    chain::jacobian_of_point(&f, &t.p)
}

/// Geometric Jacobian of the `right_hand` origin expressed in `right_hand` axes
/// (`blockdiag(Rᵀ, Rᵀ)·J_base`; paper B's tool Jacobian J_n).
pub fn jacobian_tool(q: &Joints) -> Jacobian {
    let (f, t) = hand_xf(q);
    chain::jacobian_in_frame(&chain::jacobian_of_point(&f, &t.p), &t.r)
}

/// Pose, base-axes Jacobian and tool-axes Jacobian of a tool frame rigidly attached to
/// `right_hand` (e.g. a force sensor or gripper tip), given as its pose in `right_hand`.
pub fn tool_kinematics(
    q: &Joints,
    hand_to_tool: &Isometry3<f64>,
) -> (Isometry3<f64>, Jacobian, Jacobian) {
    let (f, hand) = hand_xf(q);
    let tool = hand.mul(&Xf {
        r: hand_to_tool.rotation.to_rotation_matrix().into_inner(),
        p: hand_to_tool.translation.vector,
    });
    let jb = chain::jacobian_of_point(&f, &tool.p);
    let jt = chain::jacobian_in_frame(&jb, &tool.r);
    (tool.to_isometry(), jb, jt)
}

/// Pose, base-axes Jacobian and tool-axes Jacobian from one forward-kinematics pass.
pub fn kinematics(q: &Joints) -> (Isometry3<f64>, Jacobian, Jacobian) {
    let (f, t) = hand_xf(q);
    let jb = chain::jacobian_of_point(&f, &t.p);
    let jt = chain::jacobian_in_frame(&jb, &t.r);
    (t.to_isometry(), jb, jt)
}
