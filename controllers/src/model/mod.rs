//! Robot models: Franka Panda ([`panda`]) and Rethink Sawyer ([`sawyer`]).
//!
//! Forward kinematics, geometric Jacobians (base and tool axes), and for the Panda the rigid-body
//! dynamics (joint-space inertia by CRBA, gravity and Coriolis by recursive Newton–Euler, Gaz et
//! al. friction). Everything is fixed-size nalgebra, allocation-free and deterministic.
//!
//! Conventions: joint angles in rad; Jacobian rows are `[vx vy vz wx wy wz]`, the linear velocity
//! of the frame origin and the angular velocity, in base axes unless the function says otherwise.

mod chain;
pub mod panda;
pub mod sawyer;

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// One value per joint of a 7-DoF arm (rad, rad/s, rad/s², Nm, ... depending on use).
pub type Joints = SVector<f64, 7>;

/// Geometric Jacobian, rows `[vx vy vz wx wy wz]`, columns joints 1..7.
pub type Jacobian = SMatrix<f64, 6, 7>;

/// Joint-space 7×7 matrix (inertia matrix M(q), Coriolis matrix, gains).
pub type JointMatrix = SMatrix<f64, 7, 7>;

/// Per-joint limits of an arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Lower position limit (rad).
    pub q_min: Joints,
    /// Upper position limit (rad).
    pub q_max: Joints,
    /// Velocity limit, symmetric (rad/s).
    pub dq_max: Joints,
    /// Acceleration limit, symmetric (rad/s²), if the vendor specifies one.
    pub ddq_max: Option<Joints>,
    /// Torque limit, symmetric (Nm).
    pub tau_max: Joints,
    /// Torque-rate limit, symmetric (Nm/s), if the vendor specifies one.
    pub dtau_max: Option<Joints>,
}

impl JointLimits {
    /// True when every joint position lies inside `[q_min, q_max]` (inclusive).
    pub fn position_ok(&self, q: &Joints) -> bool {
        (0..7).all(|i| q[i] >= self.q_min[i] && q[i] <= self.q_max[i])
    }

    /// True when every joint velocity satisfies `|dq| <= dq_max`.
    pub fn velocity_ok(&self, dq: &Joints) -> bool {
        (0..7).all(|i| dq[i].abs() <= self.dq_max[i])
    }

    /// True when every joint torque satisfies `|tau| <= tau_max`.
    pub fn torque_ok(&self, tau: &Joints) -> bool {
        (0..7).all(|i| tau[i].abs() <= self.tau_max[i])
    }

    /// `q` clamped joint by joint into `[q_min, q_max]`.
    pub fn clamp_position(&self, q: &Joints) -> Joints {
        Joints::from_fn(|i, _| q[i].clamp(self.q_min[i], self.q_max[i]))
    }
}

/// Roll-pitch-yaw angles (α, β, γ) of a rotation, R = Rz(γ)·Ry(β)·Rx(α) (fixed axes x, y, z;
/// the URDF / ROS convention). β ∈ [−π/2, π/2], α and γ ∈ (−π, π].
pub fn rpy_from_rotation(r: &Matrix3<f64>) -> Vector3<f64> {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    Vector3::new(roll, pitch, yaw)
}

/// The matrix E(α, β, γ) with ω = E·(α̇, β̇, γ̇): angular velocity in base axes from the rates
/// of the roll-pitch-yaw angles of [`rpy_from_rotation`]. Singular at β = ±π/2.
pub fn rpy_rate_matrix(rpy: &Vector3<f64>) -> Matrix3<f64> {
    let (sb, cb) = rpy.y.sin_cos();
    let (sg, cg) = rpy.z.sin_cos();
    Matrix3::new(cg * cb, -sg, 0.0, sg * cb, cg, 0.0, -sb, 0.0, 1.0)
}

/// Analytic Jacobian with roll-pitch-yaw orientation rows: the linear rows of the geometric
/// base-axes Jacobian `j` and E(rpy)⁻¹·J_ω, so that d(p, α, β, γ)/dt = J_rpy·dq (paper B
/// eq. (2) with the pose p = (position, roll, pitch, yaw)). `None` within `1e-9` of the
/// β = ±π/2 singularity.
pub fn rpy_jacobian(j: &Jacobian, rpy: &Vector3<f64>) -> Option<Jacobian> {
    if rpy.y.cos().abs() < 1e-9 {
        return None;
    }
    let e_inv = rpy_rate_matrix(rpy).try_inverse()?;
    let mut out = *j;
    out.fixed_view_mut::<3, 7>(3, 0)
        .copy_from(&(e_inv * j.fixed_view::<3, 7>(3, 0)));
    Some(out)
}

/// Inertial parameters of one rigid body: mass, centre of mass and inertia about the centre of
/// mass, both expressed in the body's own frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidBodyInertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, axes of the body frame (kg m²).
    pub inertia: Matrix3<f64>,
}

impl RigidBodyInertia {
    /// A body of mass `mass` with its CoM at `com` and inertia `[ixx, ixy, ixz, iyy, iyz, izz]`
    /// about the CoM (the URDF / Gaz et al. order).
    pub fn new(mass: f64, com: [f64; 3], i: [f64; 6]) -> Self {
        Self {
            mass,
            com: Vector3::new(com[0], com[1], com[2]),
            inertia: Matrix3::new(i[0], i[1], i[2], i[1], i[3], i[4], i[2], i[4], i[5]),
        }
    }

    /// A point mass at `com`.
    pub fn point_mass(mass: f64, com: [f64; 3]) -> Self {
        Self::new(mass, com, [0.0; 6])
    }

    /// The zero body (no mass).
    pub fn zero() -> Self {
        Self::point_mass(0.0, [0.0; 3])
    }
}

/// Spatial inertia about a frame origin, the form the recursive algorithms use:
/// mass `m`, first moment `h = m·c` and rotational inertia `i_o` about the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct OriginInertia {
    pub m: f64,
    pub h: Vector3<f64>,
    pub i_o: Matrix3<f64>,
}

impl OriginInertia {
    /// Zero inertia.
    pub fn zero() -> Self {
        Self {
            m: 0.0,
            h: Vector3::zeros(),
            i_o: Matrix3::zeros(),
        }
    }

    /// A body's inertia about its own frame origin (parallel-axis theorem).
    pub fn from_body(b: &RigidBodyInertia) -> Self {
        let c = b.com;
        let cx = c.cross_matrix();
        Self {
            m: b.mass,
            h: c * b.mass,
            i_o: b.inertia - cx * cx * b.mass,
        }
    }

    /// The same inertia expressed in a parent frame in which this frame has rotation `r` and
    /// origin `p`.
    pub fn expressed_in_parent(&self, r: &Matrix3<f64>, p: &Vector3<f64>) -> Self {
        let hr = r * self.h;
        let px = p.cross_matrix();
        let hx = hr.cross_matrix();
        Self {
            m: self.m,
            h: hr + p * self.m,
            i_o: r * self.i_o * r.transpose() - px * px * self.m - px * hx - hx * px,
        }
    }

    /// Sum of two inertias expressed in the same frame.
    pub fn add(&self, o: &Self) -> Self {
        Self {
            m: self.m + o.m,
            h: self.h + o.h,
            i_o: self.i_o + o.i_o,
        }
    }
}
