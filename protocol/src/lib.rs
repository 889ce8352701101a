//! Sans-IO codecs for every wire the bridge speaks.
//!
//! No sockets, no clocks, no async: typed messages, `encode` into a caller's buffer and
//! `decode(&[u8]) -> Result<_, Error>`, plus incremental framers for byte streams.
//! Bytes from a wire never panic a decoder: every failure is a typed error.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod fci;
pub mod netft;
pub mod ros1;
pub mod sawyer;
pub mod xbus;
