//! One simulated, seeded, deterministic world: the Panda with its gripper and payloads
//! ([`panda`]), the Sawyer with its joint-velocity servo and tool load ([`sawyer`]) and the scripted
//! human ([`operator`], optionally turning its hand as a recording did: [`hand_replay`]). Pure simulation: no sockets, no clocks, no threads; time advances only
//! through the `step` calls, so the same seed and the same inputs give bit-identical outputs.
//!
//! The device emulators in `drivers`-based code read the state out of these types and feed the
//! commands they receive back in. See `docs/world.md` for fidelity and limits.

pub mod hand_replay;
pub mod operator;
pub mod panda;
pub mod rng;
pub mod sawyer;

pub use controllers::model::{Joints, RigidBodyInertia};

/// A wrench `[fx fy fz tx ty tz]` (N, N·m) in the axes the function says.
pub type Wrench = nalgebra::SVector<f64, 6>;

/// Gravity acceleration in the world (robot base) frame, m/s²; the value the robot models use.
pub const GRAVITY: [f64; 3] = controllers::model::panda::GRAVITY;

/// [`GRAVITY`] as a vector.
pub fn gravity_vector() -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(GRAVITY[0], GRAVITY[1], GRAVITY[2])
}
