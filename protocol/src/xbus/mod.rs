//! Xsens Xbus: frames, the incremental serial framer, message ids, MTData2, MTi configuration
//! payloads and the Awinda master (station/dongle) messages. Sans-IO: bytes in, typed values out.
//!
//! Facts and their provenance: `docs/protocols/xbus.md` and `docs/protocols/awinda.md`.
//! Payloads that no public document gives are marked `/// Inferred:` on the item.

pub mod awinda;
pub mod config;
mod error;
pub mod frame;
pub mod framer;
pub mod fuzz;
pub mod ids;
pub mod message;
pub mod mtdata2;
mod wire;

pub use awinda::{AwindaSnapshot, MasterIndication, MasterSettings};
pub use config::{BaudCode, DeviceConfiguration, OutputConfiguration, OutputSetting};
pub use error::Error;
pub use frame::{BID_MASTER, Frame, FrameRef, MAX_PAYLOAD_LEN, PREAMBLE, checksum, encode_frame};
pub use framer::{FrameSource, Framer, FramerLimits, FramerStats, LOG_BLOCK_MID};
pub use ids::{DeviceFamily, DeviceId, ErrorCode, MessageId};
pub use message::{Message, Payload};
pub use mtdata2::{CoordinateFrame, DataItem, MtData2, Precision, RealFormat};
