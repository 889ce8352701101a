//! The Sawyer-style UDP interface (`protocol::sawyer`, one protobuf `Datagram` per UDP
//! datagram) on tokio: the bridge's [`client`] and the robot [`emulator`], with Intera's
//! semantics ([`state`]) and the arm's dynamics behind [`physics::SawyerPhysics`].
//! Operation is described in `docs/sawyer.md`; the wire in `docs/sawyer-udp.md`.

pub mod client;
pub mod core;
pub mod emulator;
pub mod physics;
pub mod ros1_client;
pub mod ros1_emulator;
pub mod ros1_node;
pub mod session;
pub mod state;

pub use client::{JointSample, SawyerClient, SawyerClientConfig, SawyerClientStats, SawyerEvent};
pub use core::{SawyerCore, SawyerCoreConfig, SawyerCoreStats};
pub use emulator::{SawyerEmulator, SawyerEmulatorConfig, SawyerEmulatorStats};
pub use physics::{
    JointMeasurement, JointTarget, LagArm, LagArmParams, NEUTRAL_POSE, SawyerPhysics,
};
pub use ros1_client::{SawyerRos1Client, SawyerRos1Config, SawyerRos1Error, SawyerRos1Stats};
pub use ros1_emulator::{SawyerRos1Emulator, SawyerRos1EmulatorConfig};
pub use session::{Received, SawyerSession};
pub use state::{Button, RobotStateMachine, RobotStatus, Source};

/// The sender timestamp of a datagram: monotonic ([`crate::netft::mono_ns`]) and wall clock.
pub(crate) fn now_timestamp() -> protocol::sawyer::Timestamp {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
        .unwrap_or(0);
    protocol::sawyer::Timestamp {
        monotonic_ns: crate::netft::sim::mono_ns(),
        wall_clock_ns: wall,
    }
}

/// Seven joint values as a wire array.
pub(crate) fn wire_joints(values: &physics::Joints) -> Vec<f64> {
    values.to_vec()
}
