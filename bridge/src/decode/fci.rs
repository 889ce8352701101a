//! `bridge decode` for the `fci` wires.

use super::{Options, Wire};
use anyhow::{Result, bail};

pub(super) fn decode(wire: Wire, _bytes: &[u8], _opts: Options) -> Result<serde_json::Value> {
    bail!("decoding {wire:?} is not available yet")
}
