//! Franka Emika Panda: Craig modified-DH kinematics, geometric Jacobians, and rigid-body dynamics
//! from the physically feasible parameters of Gaz et al., "Dynamic Identification of the Franka
//! Emika Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based Optimization"
//! (RA-L 2019), as shipped in franka_ros / example-robot-data.
//!
//! Frames: base = `panda_link0`; link frames 1..7 are the Craig DH frames (= URDF `panda_linkN`);
//! [`Frame::Flange`] = `panda_link8`, 0.107 m along link 7's z; [`Frame::Hand`] = `panda_hand`,
//! the flange rotated by −π/4 about z; [`Frame::Tcp`] = `panda_hand_tcp`, 0.1034 m along the
//! hand's z (libfranka's default `F_T_EE` for the Franka Hand). The Hand and TCP frames are
//! defined geometrically whether or not the hand's mass is modelled.

use std::f64::consts::FRAC_1_SQRT_2;

use nalgebra::{Isometry3, Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

use super::chain::{self, Chain, Xf};
use super::{Jacobian, JointLimits, JointMatrix, Joints, OriginInertia, RigidBodyInertia};

/// Joint names as in the URDF and libfranka.
pub const JOINT_NAMES: [&str; 7] = [
    "panda_joint1",
    "panda_joint2",
    "panda_joint3",
    "panda_joint4",
    "panda_joint5",
    "panda_joint6",
    "panda_joint7",
];

/// Gravity acceleration in the base frame (m/s²), the value used by the reference model.
pub const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// Flange (`panda_link8`) offset along link 7's z axis (m).
pub const FLANGE_OFFSET: f64 = 0.107;

/// TCP offset along the Franka Hand's z axis (m), libfranka's default `F_T_EE` translation.
pub const TCP_OFFSET: f64 = 0.1034;

/// Mass of the Franka Hand without fingers (kg).
pub const HAND_MASS: f64 = 0.73;

/// Mass of one finger of the Franka Hand (kg).
pub const FINGER_MASS: f64 = 0.015;

/// Jerk limits (rad/s³) from the FCI "Limits for Panda" table.
pub const DDDQ_MAX: [f64; 7] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];

/// Gaz et al. Table I friction parameter φ1 (Nm) per joint.
pub const FRICTION_PHI1: [f64; 7] = [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489];
/// Gaz et al. Table I friction parameter φ2 (s/rad) per joint.
pub const FRICTION_PHI2: [f64; 7] = [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336];
/// Gaz et al. Table I friction parameter φ3 (rad/s) per joint.
pub const FRICTION_PHI3: [f64; 7] = [
    0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526,
];

/// A frame rigidly attached to the last link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Frame {
    /// `panda_link8`: the flange, 0.107 m along link 7's z, axes of link 7.
    Flange,
    /// `panda_hand`: at the flange, rotated by −π/4 about z.
    Hand,
    /// `panda_hand_tcp`: 0.1034 m along the hand's z (between the fingertips).
    Tcp,
}

impl Frame {
    /// The frame's pose in link 7's frame.
    fn in_link7(self) -> Xf {
        let flange = Xf::translation(0.0, 0.0, FLANGE_OFFSET);
        // Rz(-π/4) with exact cos/sin.
        let hand_rot = Xf {
            r: Matrix3::new(
                FRAC_1_SQRT_2,
                FRAC_1_SQRT_2,
                0.0,
                -FRAC_1_SQRT_2,
                FRAC_1_SQRT_2,
                0.0,
                0.0,
                0.0,
                1.0,
            ),
            p: Vector3::zeros(),
        };
        match self {
            Frame::Flange => flange,
            Frame::Hand => flange.mul(&hand_rot),
            Frame::Tcp => flange
                .mul(&hand_rot)
                .mul(&Xf::translation(0.0, 0.0, TCP_OFFSET)),
        }
    }
}

/// An extra rigid load attached to the last link (e.g. a grasped object), with its centre of
/// mass and inertia (about the CoM) expressed in `frame`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Payload {
    /// The load's inertial parameters, in `frame`'s axes and origin.
    pub body: RigidBodyInertia,
    /// The frame the CoM and inertia are expressed in.
    pub frame: Frame,
}

/// The Panda model: kinematics plus the Gaz et al. feasible dynamic parameters, optionally with
/// the Franka Hand (0.73 kg, fingers 2 × 0.015 kg locked closed) and an extra payload.
#[derive(Debug, Clone, PartialEq)]
pub struct Panda {
    with_hand: bool,
    payload: Option<Payload>,
    chain: Chain,
    /// Link inertias about their frame origins; link 7 includes hand and payload.
    bodies: [OriginInertia; 7],
}

/// One modified-DH row (Craig): Rx(α)·Tx(a)·Tz(d), with sin α and cos α given exactly.
fn dh(a: f64, d: f64, sin_alpha: f64, cos_alpha: f64) -> Xf {
    Xf {
        r: Matrix3::new(
            1.0, 0.0, 0.0, 0.0, cos_alpha, -sin_alpha, 0.0, sin_alpha, cos_alpha,
        ),
        p: Vector3::new(a, -sin_alpha * d, cos_alpha * d),
    }
}

/// The Panda's DH chain (spec table, franka docs `dh-parameters.csv`).
fn panda_chain() -> Chain {
    Chain {
        origins: [
            dh(0.0, 0.333, 0.0, 1.0),
            dh(0.0, 0.0, -1.0, 0.0),
            dh(0.0, 0.316, 1.0, 0.0),
            dh(0.0825, 0.0, 1.0, 0.0),
            dh(-0.0825, 0.384, -1.0, 0.0),
            dh(0.0, 0.0, 1.0, 0.0),
            dh(0.088, 0.0, 1.0, 0.0),
        ],
    }
}

/// Gaz et al. feasible parameters p̂ (supplementary Tables VIII and IX; franka_ros
/// `inertial.yaml`), links 1..7 in their DH frames. Link 1's c_z is not identifiable; the
/// franka_ros value −0.04762 is used.
pub fn link_inertias() -> [RigidBodyInertia; 7] {
    [
        RigidBodyInertia::new(
            4.970684,
            [3.875e-3, 2.081e-3, -0.04762],
            [
                7.0337e-1, -1.3900e-4, 6.7720e-3, 7.0661e-1, 1.9169e-2, 9.1170e-3,
            ],
        ),
        RigidBodyInertia::new(
            0.646926,
            [-3.141e-3, -2.872e-2, 3.495e-3],
            [
                7.9620e-3, -3.9250e-3, 1.0254e-2, 2.8110e-2, 7.0400e-4, 2.5995e-2,
            ],
        ),
        RigidBodyInertia::new(
            3.228604,
            [2.7518e-2, 3.9252e-2, -6.6502e-2],
            [
                3.7242e-2, -4.7610e-3, -1.1396e-2, 3.6155e-2, -1.2805e-2, 1.0830e-2,
            ],
        ),
        RigidBodyInertia::new(
            3.587895,
            [-5.317e-2, 1.04419e-1, 2.7454e-2],
            [
                2.5853e-2, 7.7960e-3, -1.3320e-3, 1.9552e-2, 8.6410e-3, 2.8323e-2,
            ],
        ),
        RigidBodyInertia::new(
            1.225946,
            [-1.1953e-2, 4.1065e-2, -3.8437e-2],
            [
                3.5549e-2, -2.1170e-3, -4.0370e-3, 2.9474e-2, 2.2900e-4, 8.6270e-3,
            ],
        ),
        RigidBodyInertia::new(
            1.666555,
            [6.0149e-2, -1.4117e-2, -1.0517e-2],
            [
                1.9640e-3, 1.0900e-4, -1.1580e-3, 4.3540e-3, 3.4100e-4, 5.4330e-3,
            ],
        ),
        RigidBodyInertia::new(
            0.735522,
            [1.0517e-2, -4.252e-3, 6.1597e-2],
            [
                1.2516e-2, -4.2800e-4, -1.1960e-3, 1.0027e-2, -7.4100e-4, 4.8150e-3,
            ],
        ),
    ]
}

/// The Franka Hand body (franka_ros `inertial.yaml`) in the hand frame, without fingers.
pub fn hand_inertia() -> RigidBodyInertia {
    RigidBodyInertia::new(
        HAND_MASS,
        [-0.01, 0.0, 0.03],
        [0.001, 0.0, 0.0, 0.0025, 0.0, 0.0017],
    )
}

/// One finger of the Franka Hand in the hand frame, closed (finger joint at 0): its origin is
/// 0.0584 m along the hand's z.
pub fn finger_inertia() -> RigidBodyInertia {
    RigidBodyInertia::new(
        FINGER_MASS,
        [0.0, 0.0, 0.0584],
        [2.375e-6, 0.0, 0.0, 2.375e-6, 0.0, 7.5e-7],
    )
}

impl Panda {
    /// A Panda with (`true`) or without the Franka Hand's mass, and no payload.
    pub fn new(with_hand: bool) -> Self {
        let mut p = Self {
            with_hand,
            payload: None,
            chain: panda_chain(),
            bodies: [OriginInertia::zero(); 7],
        };
        p.rebuild_bodies();
        p
    }

    /// Whether the Franka Hand's mass is part of the dynamics.
    pub fn with_hand(&self) -> bool {
        self.with_hand
    }

    /// The extra payload, if any.
    pub fn payload(&self) -> Option<&Payload> {
        self.payload.as_ref()
    }

    /// Attach (`Some`) or remove (`None`) an extra payload. No allocation; cheap enough to call
    /// at grasp and release.
    pub fn set_payload(&mut self, payload: Option<Payload>) {
        self.payload = payload;
        self.rebuild_bodies();
    }

    /// Builder form of [`Panda::set_payload`].
    pub fn with_payload(mut self, payload: Payload) -> Self {
        self.set_payload(Some(payload));
        self
    }

    fn rebuild_bodies(&mut self) {
        let links = link_inertias();
        for (b, l) in self.bodies.iter_mut().zip(links.iter()) {
            *b = OriginInertia::from_body(l);
        }
        let mut last = self.bodies[6];
        if self.with_hand {
            let h = Frame::Hand.in_link7();
            let hand = OriginInertia::from_body(&hand_inertia());
            let finger = OriginInertia::from_body(&finger_inertia());
            last = last
                .add(&hand.expressed_in_parent(&h.r, &h.p))
                .add(&finger.expressed_in_parent(&h.r, &h.p))
                .add(&finger.expressed_in_parent(&h.r, &h.p));
        }
        if let Some(pl) = &self.payload {
            let f = pl.frame.in_link7();
            last = last.add(&OriginInertia::from_body(&pl.body).expressed_in_parent(&f.r, &f.p));
        }
        self.bodies[6] = last;
    }

    /// FCI joint limits ("Limits for Panda"; torque-rate 1000 Nm/s is the one hard requirement
    /// in torque control).
    pub fn limits() -> JointLimits {
        JointLimits {
            q_min: Joints::from_column_slice(&[
                -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
            ]),
            q_max: Joints::from_column_slice(&[
                2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973,
            ]),
            dq_max: Joints::from_column_slice(&[2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]),
            ddq_max: Some(Joints::from_column_slice(&[
                15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0,
            ])),
            tau_max: Joints::from_column_slice(&[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]),
            dtau_max: Some(Joints::from_element(1000.0)),
        }
    }

    /// Base-to-link transforms of link frames 1..7 (`panda_link1..7`).
    pub fn link_poses(&self, q: &Joints) -> [Isometry3<f64>; 7] {
        let f = self.chain.frames(q);
        let mut out = [Isometry3::identity(); 7];
        for (o, x) in out.iter_mut().zip(f.iter()) {
            *o = x.to_isometry();
        }
        out
    }

    fn frame_xf(&self, q: &Joints, frame: Frame) -> ([Xf; 7], Xf) {
        let f = self.chain.frames(q);
        let t = f[6].mul(&frame.in_link7());
        (f, t)
    }

    /// Pose of `frame` in the base frame.
    pub fn pose(&self, q: &Joints, frame: Frame) -> Isometry3<f64> {
        self.frame_xf(q, frame).1.to_isometry()
    }

    /// Pose of `frame` in the base frame as a homogeneous 4×4 matrix.
    pub fn pose_matrix(&self, q: &Joints, frame: Frame) -> Matrix4<f64> {
        let t = self.frame_xf(q, frame).1;
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&t.r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t.p);
        m
    }

    /// Geometric Jacobian of `frame`'s origin in base axes (libfranka `zeroJacobian`).
    pub fn jacobian(&self, q: &Joints, frame: Frame) -> Jacobian {
        let (f, t) = self.frame_xf(q, frame);
        chain::jacobian_of_point(&f, &t.p)
    }

    /// Geometric Jacobian of `frame`'s origin expressed in `frame`'s own axes
    /// (`blockdiag(Rᵀ, Rᵀ)·J_base`; libfranka `bodyJacobian`).
    pub fn jacobian_tool(&self, q: &Joints, frame: Frame) -> Jacobian {
        let (f, t) = self.frame_xf(q, frame);
        chain::jacobian_in_frame(&chain::jacobian_of_point(&f, &t.p), &t.r)
    }

    /// Pose and base-axes Jacobian of `frame` from one forward-kinematics pass.
    pub fn pose_and_jacobian(&self, q: &Joints, frame: Frame) -> (Isometry3<f64>, Jacobian) {
        let (f, t) = self.frame_xf(q, frame);
        (t.to_isometry(), chain::jacobian_of_point(&f, &t.p))
    }

    /// Pose, base-axes Jacobian and own-axes Jacobian of an arbitrary end-effector frame given
    /// by its pose in the flange frame (libfranka's `F_T_EE`, e.g. a custom tool).
    pub fn tool_kinematics(
        &self,
        q: &Joints,
        flange_to_tool: &Isometry3<f64>,
    ) -> (Isometry3<f64>, Jacobian, Jacobian) {
        let (f, flange) = self.frame_xf(q, Frame::Flange);
        let tool = flange.mul(&Xf {
            r: flange_to_tool.rotation.to_rotation_matrix().into_inner(),
            p: flange_to_tool.translation.vector,
        });
        let jb = chain::jacobian_of_point(&f, &tool.p);
        let jt = chain::jacobian_in_frame(&jb, &tool.r);
        (tool.to_isometry(), jb, jt)
    }

    /// Joint-space inertia matrix M(q) (composite rigid body algorithm), symmetric positive
    /// definite.
    pub fn mass_matrix(&self, q: &Joints) -> JointMatrix {
        chain::crba(&self.chain, &self.bodies, q)
    }

    /// Gravity torques g(q) for gravity (0, 0, −9.81) m/s² in the base frame.
    pub fn gravity(&self, q: &Joints) -> Joints {
        let z = Joints::zeros();
        chain::rnea(&self.chain, &self.bodies, q, &z, &z, &gravity_vector())
    }

    /// Coriolis and centrifugal torques C(q, dq)·dq (RNEA with zero gravity and acceleration).
    pub fn coriolis(&self, q: &Joints, dq: &Joints) -> Joints {
        let z = Joints::zeros();
        chain::rnea(&self.chain, &self.bodies, q, dq, &z, &Vector3::zeros())
    }

    /// C(q, dq)·v for the Christoffel-symbol Coriolis matrix (the factorisation for which
    /// Ṁ − 2C is skew-symmetric), with C(q, dq)·dq = [`Panda::coriolis`].
    ///
    /// The Coriolis vector c(q, dq) is a quadratic form in dq whose symmetric coefficients are
    /// the Christoffel symbols Γ_ijk, so polarisation gives the bilinear form exactly:
    /// C(q, dq)·v = Σ_jk Γ_ijk dq_k v_j = ½·(c(dq + v) − c(dq) − c(v)). Three RNEA passes.
    pub fn coriolis_product(&self, q: &Joints, dq: &Joints, v: &Joints) -> Joints {
        (self.coriolis(q, &(dq + v)) - self.coriolis(q, dq) - self.coriolis(q, v)) * 0.5
    }

    /// The Christoffel-symbol Coriolis matrix C(q, dq): C(q, dq)·dq = [`Panda::coriolis`] and
    /// Ṁ − 2C is skew-symmetric. 15 RNEA passes; prefer [`Panda::coriolis_product`] when only
    /// C·v is needed.
    pub fn coriolis_matrix(&self, q: &Joints, dq: &Joints) -> JointMatrix {
        let c_dq = self.coriolis(q, dq);
        let mut m = JointMatrix::zeros();
        for j in 0..7 {
            let mut e = Joints::zeros();
            e[j] = 1.0;
            let col = (self.coriolis(q, &(dq + e)) - c_dq - self.coriolis(q, &e)) * 0.5;
            m.set_column(j, &col);
        }
        m
    }

    /// Full inverse dynamics τ = M(q)·ddq + C(q, dq)·dq + g(q) (recursive Newton–Euler).
    pub fn rnea(&self, q: &Joints, dq: &Joints, ddq: &Joints) -> Joints {
        chain::rnea(&self.chain, &self.bodies, q, dq, ddq, &gravity_vector())
    }

    /// Inverse dynamics under an arbitrary base-frame gravity vector (m/s²).
    pub fn rnea_with_gravity(
        &self,
        q: &Joints,
        dq: &Joints,
        ddq: &Joints,
        gravity: &Vector3<f64>,
    ) -> Joints {
        chain::rnea(&self.chain, &self.bodies, q, dq, ddq, gravity)
    }

    /// Forward dynamics ddq = M(q)⁻¹·(τ − C(q, dq)·dq − g(q)) by Cholesky factorisation.
    /// Returns `None` only if M(q) is not numerically positive definite (non-finite input).
    pub fn forward_dynamics(&self, q: &Joints, dq: &Joints, tau: &Joints) -> Option<Joints> {
        let m = self.mass_matrix(q);
        let bias = self.rnea(q, dq, &Joints::zeros());
        m.cholesky().map(|c| c.solve(&(tau - bias)))
    }

    /// Joint friction torques, Gaz et al. (RA-L 2019) sigmoid model with their Table I values:
    /// τ_f,j = φ1/(1 + e^(−φ2(dq + φ3))) − φ1/(1 + e^(−φ2·φ3)), so that τ_f(0) = 0.
    pub fn friction(dq: &Joints) -> Joints {
        Joints::from_fn(|j, _| {
            let (p1, p2, p3) = (FRICTION_PHI1[j], FRICTION_PHI2[j], FRICTION_PHI3[j]);
            p1 / (1.0 + (-p2 * (dq[j] + p3)).exp()) - p1 / (1.0 + (-p2 * p3).exp())
        })
    }
}

/// [`GRAVITY`] as a vector.
fn gravity_vector() -> Vector3<f64> {
    Vector3::new(GRAVITY[0], GRAVITY[1], GRAVITY[2])
}
