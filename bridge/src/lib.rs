//! The bridge's library: everything the `bridge` binary does, so that tests can call it.

pub mod bitcompare;
pub mod capture;
pub mod capture_serial;
pub mod config;
pub mod decode;
pub mod emulate_cmd;
pub mod emulate_sensors;
pub mod error_text;
pub mod experiment;
pub mod hand_recording;
pub mod inspect;
pub mod model_cmd;
pub mod plot;
pub mod recover_cmd;
pub mod rt;
pub mod safety;
pub mod sim_cmd;
pub mod xsens_cmd;
pub mod xsens_import;
