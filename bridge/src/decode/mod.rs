//! `bridge decode <wire> <hex>`: any captured frame to JSON, for reading captures and bug reports.

mod fci;
mod netft;
mod sawyer;
mod xbus;

pub use xbus::{frame_json, item_json};

use anyhow::{Context, Result};
use clap::ValueEnum;

/// A wire whose frames `bridge decode` understands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Wire {
    /// FCI v5 RobotState datagram (2373 B, f64).
    Fci5State,
    /// FCI v10 RobotState datagram (1377 B, f32).
    Fci10State,
    /// FCI v5 RobotCommand datagram (370 B).
    Fci5Command,
    /// FCI v10 RobotCommand datagram (371 B).
    Fci10Command,
    /// FCI TCP message: 12-byte header plus payload (`--version`, `--direction`).
    FciTcp,
    /// Franka Hand TCP message: 10-byte header plus payload (`--direction`).
    GripperTcp,
    /// Franka Hand UDP state (23 B).
    GripperState,
    /// Net F/T RDT request (8 or 14 B).
    NetftRequest,
    /// Net F/T RDT datagram: one or more 36-byte records.
    NetftRdt,
    /// Net F/T TCP 49151 READCALINFO reply (24 B).
    NetftCalinfo,
    /// Net F/T TCP 49151 READFT reply (16 B).
    NetftReadft,
    /// Net F/T CAN frame: `--can-id` and the data bytes.
    NetftCan,
    /// Xsens Xbus frame(s), MTData2 decoded.
    Xbus,
    /// Sawyer-style UDP datagram (protobuf envelope).
    Sawyer,
}

/// Which side sent a request/response style message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Direction {
    /// Client to device (request).
    Request,
    /// Device to client (response).
    Response,
}

/// Where Xbus bytes come from: sets the framing limits (`protocol::xbus::FramerLimits`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
pub enum XbusSource {
    /// A live serial port: payloads up to 2048 bytes.
    #[default]
    Port,
    /// A recording (`.mtb`): also 0x98 log blocks up to 65 535 bytes.
    File,
}

/// Options some wires need besides the bytes.
#[derive(Debug, Clone, Copy, Default)]
pub struct Options {
    /// FCI research-interface version (5 or 10) for `fci-tcp`.
    pub version: Option<u16>,
    /// Request or response, for TCP wires.
    pub direction: Option<Direction>,
    /// CAN identifier for `netft-can`.
    pub can_id: Option<u32>,
    /// Framing limits for `xbus` (default: a live port).
    pub xbus_source: XbusSource,
}

/// Parses hex with optional whitespace, `:` or `0x` separators.
pub fn parse_hex(text: &str) -> Result<Vec<u8>> {
    let cleaned: String = text
        .replace("0x", "")
        .replace("0X", "")
        .chars()
        .filter(|c| !c.is_whitespace() && *c != ':' && *c != ',')
        .collect();
    hex::decode(&cleaned).context("input is not valid hex")
}

/// Decodes `bytes` as `wire` into JSON.
pub fn decode(wire: Wire, bytes: &[u8], opts: Options) -> Result<serde_json::Value> {
    match wire {
        Wire::Fci5State
        | Wire::Fci10State
        | Wire::Fci5Command
        | Wire::Fci10Command
        | Wire::FciTcp
        | Wire::GripperTcp
        | Wire::GripperState => fci::decode(wire, bytes, opts),
        Wire::NetftRequest
        | Wire::NetftRdt
        | Wire::NetftCalinfo
        | Wire::NetftReadft
        | Wire::NetftCan => netft::decode(wire, bytes, opts),
        Wire::Xbus => xbus::decode(wire, bytes, opts),
        Wire::Sawyer => sawyer::decode(wire, bytes, opts),
    }
}
