//! Simulated Panda for the closed-loop tests of paper A: the Gaz et al. rigid-body model with the
//! Franka Hand, an unknown point payload at the TCP and the Gaz friction model. Like the real
//! robot, it adds the gravity of the nominal arm + hand (not of the payload) to the commanded
//! torque. Integrated by semi-implicit Euler.

#![allow(dead_code)]

use controllers::model::Joints;
use controllers::model::RigidBodyInertia;
use controllers::model::panda::{Frame, Panda, Payload};

/// The Panda "ready" configuration from Franka's examples.
pub const Q_READY: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// The simulated robot.
pub struct SimPanda {
    /// Ground truth: arm + hand (+ payload when attached).
    pub truth: Panda,
    /// What the robot's own gravity compensation knows: arm + hand.
    pub nominal: Panda,
    pub q: Joints,
    pub dq: Joints,
}

impl SimPanda {
    pub fn new(q: Joints) -> Self {
        Self {
            truth: Panda::new(true),
            nominal: Panda::new(true),
            q,
            dq: Joints::zeros(),
        }
    }

    /// Attaches a point mass at the TCP (`Some(kg)`) or removes it (`None`).
    pub fn set_payload(&mut self, mass: Option<f64>) {
        self.truth.set_payload(mass.map(|m| Payload {
            body: RigidBodyInertia::point_mass(m, [0.0, 0.0, 0.0]),
            frame: Frame::Tcp,
        }));
    }

    /// One step of length `dt` under the commanded (gravity-free) torque `tau`.
    pub fn step(&mut self, tau: &Joints, dt: f64) {
        let m = self.truth.mass_matrix(&self.q);
        let bias = self.truth.rnea(&self.q, &self.dq, &Joints::zeros());
        let g_robot = self.nominal.gravity(&self.q);
        let friction = Panda::friction(&self.dq);
        let rhs = tau + g_robot - bias - friction;
        let ddq = m.cholesky().expect("M is SPD").solve(&rhs);
        self.dq += ddq * dt;
        self.q += self.dq * dt;
    }
}
