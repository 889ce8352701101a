//! The bridge's library: everything the `bridge` binary does, so that tests can call it.

pub mod capture;
pub mod decode;
pub mod emulate_cmd;
pub mod model_cmd;
pub mod rt;
pub mod sim_cmd;
