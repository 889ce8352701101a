//! Xsens over Xbus serial: the bridge's MTi and Awinda station drivers (tokio-serial), the
//! device emulators on a pseudo-terminal, and the Awinda snapshot → IMU → orientation
//! pipeline. Codec types come from `protocol::xbus`. See `docs/xsens.md`.

pub mod awinda;
pub mod cli;
pub mod driver;
pub mod emulator;
pub mod motion;
pub mod orientation;
pub mod pty;
pub mod quat;
pub mod recording;
pub mod station_emulator;
pub mod station_session;
