//! Async endpoints on tokio for both roles of every wire: the bridge's side (client of the
//! Franka and Sawyer, reader of the MTw and Net F/T) and the device side used by the emulators.
//! Transport only; all encoding and decoding lives in `protocol`.

pub mod clock;
pub mod franka;
pub mod link;
pub mod netft;
pub mod netft_can;
pub mod realtime;
pub mod sawyer;
pub mod tap;
pub mod xsens;
