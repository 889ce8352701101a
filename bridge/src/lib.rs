//! The bridge's library: everything the `bridge` binary does, so that tests can call it.

pub mod decode;
pub mod emulate_cmd;
