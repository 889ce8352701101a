//! Robot-side physics of the emulated arm, stepped at 1 kHz behind the [`FrankaPhysics`] trait.
//!
//! The emulator computes the robot's own compensation (τ_c = τ_d + τ_f + τ_g, Franka docs) and
//! hands τ_c to the physics. [`SimpleJointPhysics`] is a decoupled per-joint model: constant
//! effective inertia per joint, the true gravity of the arm (Gaz et al. feasible parameters,
//! point-mass Newton–Euler) and the Gaz et al. sigmoid friction. The full rigid-body world of a
//! later issue plugs in through the same trait.

/// Number of arm joints.
pub const JOINTS: usize = 7;

/// One vector of joint values.
pub type Joints = [f64; JOINTS];

/// Panda joint position upper limits, rad (Franka "Limits for Panda").
pub const Q_MAX: Joints = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Panda joint position lower limits, rad.
pub const Q_MIN: Joints = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Panda joint velocity limits, rad/s.
pub const DQ_MAX: Joints = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Panda joint acceleration limits, rad/s².
pub const DDQ_MAX: Joints = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Panda joint torque limits, Nm.
pub const TAU_MAX: Joints = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Torque-rate limit enforced by the robot, Nm/s (same for every joint).
pub const DTAU_MAX: f64 = 1000.0;
/// The "ready" pose used by Franka's examples, rad.
pub const Q_READY: Joints = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// Modified (Craig) DH rows of the Panda: (a_{i-1}, d_i, alpha_{i-1}) for joints 1–7.
pub const DH: [(f64, f64, f64); JOINTS] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.316, std::f64::consts::FRAC_PI_2),
    (0.0825, 0.0, std::f64::consts::FRAC_PI_2),
    (-0.0825, 0.384, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.0, std::f64::consts::FRAC_PI_2),
    (0.088, 0.0, std::f64::consts::FRAC_PI_2),
];
/// Flange offset along link 7's z, m.
pub const FLANGE_D: f64 = 0.107;

/// Link masses (kg), Gaz et al. 2019 Table VIII (feasible parameters p̂).
pub const LINK_MASS: Joints = [
    4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522,
];
/// Link centres of mass in their own DH frame (m), Gaz et al. Table VIII (link 1 c_z from
/// franka_ros, since it is not identifiable).
pub const LINK_COM: [[f64; 3]; JOINTS] = [
    [3.875e-3, 2.081e-3, -0.04762],
    [-3.141e-3, -2.872e-2, 3.495e-3],
    [2.7518e-2, 3.9252e-2, -6.6502e-2],
    [-5.317e-2, 1.04419e-1, 2.7454e-2],
    [-1.1953e-2, 4.1065e-2, -3.8437e-2],
    [6.0149e-2, -1.4117e-2, -1.0517e-2],
    [1.0517e-2, -4.252e-3, 6.1597e-2],
];
/// Barycentric inertia tensors (Ixx, Ixy, Ixz, Iyy, Iyz, Izz), kg m², Gaz et al. Table IX.
pub const LINK_INERTIA: [[f64; 6]; JOINTS] = [
    [
        7.0337e-1, -1.3900e-4, 6.7720e-3, 7.0661e-1, 1.9169e-2, 9.1170e-3,
    ],
    [
        7.9620e-3, -3.9250e-3, 1.0254e-2, 2.8110e-2, 7.0400e-4, 2.5995e-2,
    ],
    [
        3.7242e-2, -4.7610e-3, -1.1396e-2, 3.6155e-2, -1.2805e-2, 1.0830e-2,
    ],
    [
        2.5853e-2, 7.7960e-3, -1.3320e-3, 1.9552e-2, 8.6410e-3, 2.8323e-2,
    ],
    [
        3.5549e-2, -2.1170e-3, -4.0370e-3, 2.9474e-2, 2.2900e-4, 8.6270e-3,
    ],
    [
        1.9640e-3, 1.0900e-4, -1.1580e-3, 4.3540e-3, 3.4100e-4, 5.4330e-3,
    ],
    [
        1.2516e-2, -4.2800e-4, -1.1960e-3, 1.0027e-2, -7.4100e-4, 4.8150e-3,
    ],
];
/// Gaz et al. friction φ1 (Nm), Table I.
pub const FRICTION_PHI1: Joints = [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489];
/// Gaz et al. friction φ2 (s/rad), Table I.
pub const FRICTION_PHI2: Joints = [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336];
/// Gaz et al. friction φ3 (rad/s), Table I.
pub const FRICTION_PHI3: Joints = [
    0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526,
];
/// Gravity vector of the base frame, m/s² (`O_ddP_O` in the state).
pub const GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// A 4×4 homogeneous transform, row-major `m[row][col]`.
pub type Transform = [[f64; 4]; 4];

/// Identity transform.
pub const IDENTITY: Transform = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

fn mul(a: &Transform, b: &Transform) -> Transform {
    let mut c = [[0.0; 4]; 4];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// Craig link transform A_i = Rot_x(α) · Trans_x(a) · Rot_z(θ) · Trans_z(d).
pub fn dh_transform(a: f64, d: f64, alpha: f64, theta: f64) -> Transform {
    let (sa, ca) = alpha.sin_cos();
    let (st, ct) = theta.sin_cos();
    [
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Frames 1..7 of the arm and the flange (index 7) in the base frame.
pub fn link_frames(q: &Joints) -> [Transform; JOINTS + 1] {
    let mut out = [IDENTITY; JOINTS + 1];
    let mut t = IDENTITY;
    for (i, &(a, d, alpha)) in DH.iter().enumerate() {
        t = mul(&t, &dh_transform(a, d, alpha, q[i]));
        out[i] = t;
    }
    out[JOINTS] = mul(&t, &dh_transform(0.0, FLANGE_D, 0.0, 0.0));
    out
}

/// Flange pose `O_T_F` composed with `F_T_EE` (both row-major) gives `O_T_EE`.
pub fn end_effector_pose(q: &Joints, f_t_ee: &Transform) -> Transform {
    let frames = link_frames(q);
    mul(&frames[JOINTS], f_t_ee)
}

/// Gravity torques g(q) of the arm (links 1–7 as point masses at their centres of mass), Nm.
/// Sign convention: the torque the joints must produce to hold the arm still.
pub fn gravity_torques(q: &Joints) -> Joints {
    let frames = link_frames(q);
    let mut com = [[0.0; 3]; JOINTS];
    for (i, c) in com.iter_mut().enumerate() {
        let t = &frames[i];
        let l = LINK_COM[i];
        for r in 0..3 {
            c[r] = t[r][0] * l[0] + t[r][1] * l[1] + t[r][2] * l[2] + t[r][3];
        }
    }
    let mut g = [0.0; JOINTS];
    for (j, gj) in g.iter_mut().enumerate() {
        let t = &frames[j];
        let z = [t[0][2], t[1][2], t[2][2]];
        let p = [t[0][3], t[1][3], t[2][3]];
        let mut tau = 0.0;
        for i in j..JOINTS {
            // Force of gravity on link i: m_i * GRAVITY. Joint torque to hold it: -z·(r × F).
            let r = [com[i][0] - p[0], com[i][1] - p[1], com[i][2] - p[2]];
            let f = [
                LINK_MASS[i] * GRAVITY[0],
                LINK_MASS[i] * GRAVITY[1],
                LINK_MASS[i] * GRAVITY[2],
            ];
            let m = [
                r[1] * f[2] - r[2] * f[1],
                r[2] * f[0] - r[0] * f[2],
                r[0] * f[1] - r[1] * f[0],
            ];
            tau -= z[0] * m[0] + z[1] * m[1] + z[2] * m[2];
        }
        *gj = tau;
    }
    g
}

/// Gaz et al. 2019 friction model (Table I): τ_f = φ1/(1+e^{−φ2(dq+φ3)}) − φ1/(1+e^{−φ2 φ3}).
pub fn friction_torques(dq: &Joints) -> Joints {
    let mut f = [0.0; JOINTS];
    for (j, fj) in f.iter_mut().enumerate() {
        let (p1, p2, p3) = (FRICTION_PHI1[j], FRICTION_PHI2[j], FRICTION_PHI3[j]);
        *fj = p1 / (1.0 + (-p2 * (dq[j] + p3)).exp()) - p1 / (1.0 + (-p2 * p3).exp());
    }
    f
}

/// The arm's physics as seen by the emulated robot controller, stepped once per millisecond.
pub trait FrankaPhysics: Send {
    /// Puts the arm at rest at `q`.
    fn reset(&mut self, q: Joints);
    /// Advances by `dt` seconds under the total motor torque `tau_motor` (τ_c).
    fn step(&mut self, tau_motor: &Joints, dt: f64);
    /// Measured joint positions, rad.
    fn q(&self) -> Joints;
    /// Measured joint velocities, rad/s.
    fn dq(&self) -> Joints;
    /// The robot's own gravity model g(q) at the current pose (what it adds to τ_d), Nm.
    fn gravity_compensation(&self) -> Joints;
    /// The robot's own friction model τ_f(dq) at the current velocity, Nm.
    fn friction_compensation(&self) -> Joints;
}

/// Decoupled per-joint physics: `I_j · ddq_j = τ_c,j − g_j(q) − τ_f,j(dq) − b_j · dq_j`,
/// semi-implicit Euler. With the robot's compensation equal to the true g and τ_f, a joint
/// accelerates by `(τ_d − b·dq)/I`.
#[derive(Debug, Clone)]
pub struct SimpleJointPhysics {
    q: Joints,
    dq: Joints,
    /// Effective inertia per joint, kg m².
    pub inertia: Joints,
    /// Unmodelled viscous damping per joint, Nm s/rad.
    pub damping: Joints,
}

impl SimpleJointPhysics {
    /// Arm at rest in `q` with inertias close to the diagonal of M at the ready pose.
    pub fn new(q: Joints) -> Self {
        Self {
            q,
            dq: [0.0; JOINTS],
            inertia: [0.53, 1.55, 0.98, 0.96, 0.2, 0.2, 0.05],
            damping: [0.5; JOINTS],
        }
    }
}

impl Default for SimpleJointPhysics {
    fn default() -> Self {
        Self::new(Q_READY)
    }
}

impl FrankaPhysics for SimpleJointPhysics {
    fn reset(&mut self, q: Joints) {
        self.q = q;
        self.dq = [0.0; JOINTS];
    }

    fn step(&mut self, tau_motor: &Joints, dt: f64) {
        let g = gravity_torques(&self.q);
        let f = friction_torques(&self.dq);
        for j in 0..JOINTS {
            let net = tau_motor[j] - g[j] - f[j] - self.damping[j] * self.dq[j];
            self.dq[j] += net / self.inertia[j] * dt;
            self.q[j] += self.dq[j] * dt;
        }
    }

    fn q(&self) -> Joints {
        self.q
    }

    fn dq(&self) -> Joints {
        self.dq
    }

    fn gravity_compensation(&self) -> Joints {
        gravity_torques(&self.q)
    }

    fn friction_compensation(&self) -> Joints {
        friction_torques(&self.dq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_matches_pinocchio_arm_only_at_ready_and_qc() {
        // Pinocchio 4.1.0 on the example-robot-data URDF, arm only (golden panda.json).
        let ready = [
            0.0,
            -1.7713755491348333,
            -0.6440003196651112,
            18.573590390949526,
            0.6338461854898332,
            1.6936847301040951,
            0.0,
        ];
        let g = gravity_torques(&Q_READY);
        for j in 0..JOINTS {
            assert!(
                (g[j] - ready[j]).abs() < 1e-3,
                "joint {j}: {} vs {}",
                g[j],
                ready[j]
            );
        }
        let qc = [0.1, -0.5, 0.3, -2.0, 0.4, 1.8, -0.6];
        let expected = [
            0.0,
            -8.257744519958703,
            -4.107634573829543,
            18.185796724533628,
            0.74339046665378,
            1.7270844056447814,
            0.006831018685350616,
        ];
        let g = gravity_torques(&qc);
        for j in 0..JOINTS {
            assert!(
                (g[j] - expected[j]).abs() < 1e-3,
                "joint {j}: {} vs {}",
                g[j],
                expected[j]
            );
        }
    }

    #[test]
    fn friction_matches_gaz_reference() {
        let dq = [0.5, -0.5, 1.0, -1.0, 0.1, 0.0, -0.05];
        let expected = [
            0.213076, -0.475355, 0.393763, -0.698375, 0.156863, 0.0, -0.071710,
        ];
        let f = friction_torques(&dq);
        for j in 0..JOINTS {
            assert!((f[j] - expected[j]).abs() < 1e-5, "joint {j}");
        }
    }

    #[test]
    fn flange_at_zero_matches_urdf_link8() {
        let frames = link_frames(&[0.0; JOINTS]);
        let f = frames[JOINTS];
        assert!((f[0][3] - 0.088).abs() < 1e-12);
        assert!((f[2][3] - 0.926).abs() < 1e-12);
        assert!((f[1][1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn compensated_arm_floats_and_torque_accelerates() {
        let mut p = SimpleJointPhysics::default();
        for _ in 0..1000 {
            let g = p.gravity_compensation();
            let f = p.friction_compensation();
            let mut tau = [0.0; JOINTS];
            for j in 0..JOINTS {
                tau[j] = g[j] + f[j];
            }
            p.step(&tau, 1e-3);
        }
        for (j, (q, q0)) in p.q().iter().zip(Q_READY).enumerate() {
            assert!((q - q0).abs() < 1e-9, "drifted on joint {j}");
        }
        let mut tau = p.gravity_compensation();
        tau[0] += 1.0;
        p.step(&tau, 1e-3);
        assert!(p.dq()[0] > 0.0);
    }
}
