//! Typed payloads by message id: what a frame's data bytes mean.
//!
//! A request and a set share one id; an empty payload is a query, one with data is a set.
//! [`Payload::decode`] therefore looks at the id and the length.

use super::awinda::{
    self, FrameRates, InfoRequest, MasterIndication, MasterSettings, WirelessConfig,
};
use super::config::{
    self, AlignmentRotation, BaudCode, DeviceConfiguration, FirmwareRevision, HardwareVersion,
    OptionFlags, OutputConfiguration, SyncSetting,
};
use super::{DeviceId, Error, ErrorCode, Frame, MessageId, MtData2};

/// A decoded payload.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Payload {
    /// No data (commands, queries, plain acks).
    Empty,
    /// Device id (0x01), or the MTw id of Accept/RejectMtw (inferred).
    DeviceId(DeviceId),
    /// Product code (0x1D) exactly as sent, padding kept (`config::decode_product_code` trims).
    ProductCode(String),
    /// Hardware version (0x1F).
    HardwareVersion(HardwareVersion),
    /// Firmware revision (0x13).
    FirmwareRevision(FirmwareRevision),
    /// Baud code (0x18 set, 0x19 reply).
    Baudrate(BaudCode),
    /// Output configuration (0xC0 set, 0xC1 echo).
    OutputConfiguration(OutputConfiguration),
    /// Configuration (0x0D).
    Configuration(DeviceConfiguration),
    /// A u16 value: period (0x04/05), error mode (0xDA/DB) or location id (0x84/85).
    U16(u16),
    /// Option flags value (0x49 reply).
    OptionFlags(u32),
    /// Option flags change (0x48 set).
    OptionFlagsChange(OptionFlags),
    /// Sync settings (0x2C/0x2D).
    SyncSettings(Vec<SyncSetting>),
    /// Alignment rotation (0xEC/0xED).
    AlignmentRotation(AlignmentRotation),
    /// MTData2 (0x36).
    MtData2(MtData2),
    /// Error (0x42).
    Error(ErrorCode),
    /// MasterIndication (0x46).
    MasterIndication(MasterIndication),
    /// MasterSettings (0x8B).
    MasterSettings(MasterSettings),
    /// Inferred: radio channel of EnableMaster (0xB2) / ReqRadioChannel reply (0xB7); None = off.
    RadioChannel(Option<u8>),
    /// InfoRequest (0xC8).
    InfoRequest(InfoRequest),
    /// ReqFrameRates request (0xCA): the XDI asked about.
    FrameRatesRequest(u16),
    /// ReqFrameRates reply (0xCB).
    FrameRates(FrameRates),
    /// Inferred: a u8 value (battery level 0x89 in %, client priority 0xB8/B9, transport mode
    /// 0xC2/C3 as 0/1).
    U8(u8),
    /// Inferred: wireless configuration (0xBA/0xBB).
    WirelessConfig(WirelessConfig),
    /// Bytes this codec does not interpret (opaque or unknown messages).
    Raw(Vec<u8>),
}

fn u16_payload(what: &'static str, p: &[u8]) -> Result<u16, Error> {
    match p {
        [a, b] => Ok(u16::from_be_bytes([*a, *b])),
        _ => Err(Error::PayloadLength { what, got: p.len() }),
    }
}

fn u32_payload(what: &'static str, p: &[u8]) -> Result<u32, Error> {
    match p {
        [a, b, c, d] => Ok(u32::from_be_bytes([*a, *b, *c, *d])),
        _ => Err(Error::PayloadLength { what, got: p.len() }),
    }
}

impl Payload {
    /// Decodes the payload of a message with id `id`.
    pub fn decode(id: MessageId, p: &[u8]) -> Result<Payload, Error> {
        use MessageId as M;
        if p.is_empty() && !matches!(id, M::MtData2 | M::Error | M::MasterIndication) {
            return Ok(Payload::Empty);
        }
        Ok(match id {
            M::DeviceId | M::AcceptMtw | M::RejectMtw => {
                Payload::DeviceId(DeviceId(u32_payload(id.name(), p)?))
            }
            M::ProductCode => Payload::ProductCode(config::product_code_exact(p)?),
            M::HardwareVersion => Payload::HardwareVersion(HardwareVersion::decode(p)?),
            M::FirmwareRevision => Payload::FirmwareRevision(FirmwareRevision::decode(p)?),
            M::SetBaudrate | M::SetBaudrateAck => match p {
                [c] => Payload::Baudrate(BaudCode::from_raw(*c)?),
                _ => {
                    return Err(Error::PayloadLength {
                        what: "Baudrate",
                        got: p.len(),
                    });
                }
            },
            M::SetOutputConfiguration | M::SetOutputConfigurationAck => {
                Payload::OutputConfiguration(OutputConfiguration::decode(p)?)
            }
            M::Configuration => Payload::Configuration(DeviceConfiguration::decode(p)?),
            M::SetPeriod
            | M::SetPeriodAck
            | M::SetErrorMode
            | M::SetErrorModeAck
            | M::SetLocationId
            | M::SetLocationIdAck
            | M::ResetOrientation
            | M::SetOutputMode
            | M::SetOutputModeAck => Payload::U16(u16_payload(id.name(), p)?),
            M::SetOutputSettings | M::SetOutputSettingsAck => {
                Payload::OptionFlags(u32_payload(id.name(), p)?)
            }
            M::SetOptionFlags => Payload::OptionFlagsChange(OptionFlags::decode(p)?),
            M::SetOptionFlagsAck => Payload::OptionFlags(u32_payload(id.name(), p)?),
            M::SetSyncSettings | M::SetSyncSettingsAck => {
                Payload::SyncSettings(config::decode_sync_settings(p)?)
            }
            M::SetAlignmentRotation | M::SetAlignmentRotationAck => {
                Payload::AlignmentRotation(AlignmentRotation::decode(p)?)
            }
            M::MtData2 => Payload::MtData2(MtData2::decode(p)?),
            M::Error => match p {
                [c] => Payload::Error(ErrorCode::from_raw(*c)),
                _ => {
                    return Err(Error::PayloadLength {
                        what: "Error",
                        got: p.len(),
                    });
                }
            },
            M::MasterIndication => Payload::MasterIndication(MasterIndication::decode(p)?),
            M::MasterSettings => Payload::MasterSettings(MasterSettings::decode(p)?),
            M::EnableMaster => Payload::RadioChannel(Some(awinda::decode_enable_master(p)?)),
            M::ReqRadioChannelAck => Payload::RadioChannel(awinda::decode_radio_channel(p)?),
            M::InfoRequest => Payload::InfoRequest(InfoRequest::decode(p)?),
            M::ReqFrameRates => Payload::FrameRatesRequest(u16_payload(id.name(), p)?),
            M::ReqFrameRatesAck => Payload::FrameRates(FrameRates::decode(p)?),
            M::BatteryLevel
            | M::SetClientPriority
            | M::SetClientPriorityAck
            | M::SetTransportMode
            | M::SetTransportModeAck => match p {
                [v] => Payload::U8(*v),
                _ => {
                    return Err(Error::PayloadLength {
                        what: id.name(),
                        got: p.len(),
                    });
                }
            },
            M::SetWirelessConfig | M::SetWirelessConfigAck => {
                Payload::WirelessConfig(WirelessConfig::decode(p)?)
            }
            _ => Payload::Raw(p.to_vec()),
        })
    }

    /// Encodes the payload bytes (the inverse of [`Payload::decode`] for the id it came from).
    pub fn to_bytes(&self) -> Result<Vec<u8>, Error> {
        Ok(match self {
            Payload::Empty => Vec::new(),
            Payload::DeviceId(d) => d.0.to_be_bytes().to_vec(),
            Payload::ProductCode(s) => config::encode_product_code(s)?,
            Payload::HardwareVersion(h) => vec![h.major, h.minor],
            Payload::FirmwareRevision(f) => f.to_bytes(),
            Payload::Baudrate(b) => vec![b.raw()],
            Payload::OutputConfiguration(c) => c.to_bytes(),
            Payload::Configuration(c) => c.to_bytes()?,
            Payload::U16(v) => v.to_be_bytes().to_vec(),
            Payload::OptionFlags(v) => v.to_be_bytes().to_vec(),
            Payload::OptionFlagsChange(f) => f.to_bytes().to_vec(),
            Payload::SyncSettings(v) => v.iter().flatten().copied().collect(),
            Payload::AlignmentRotation(a) => a.to_bytes(),
            Payload::MtData2(m) => m.to_bytes()?,
            Payload::Error(c) => vec![c.raw()],
            Payload::MasterIndication(m) => m.to_bytes(),
            Payload::MasterSettings(m) => m.to_bytes()?,
            Payload::RadioChannel(c) => awinda::encode_radio_channel(*c)?.to_vec(),
            Payload::InfoRequest(r) => vec![r.code()],
            Payload::FrameRatesRequest(x) => x.to_be_bytes().to_vec(),
            Payload::FrameRates(f) => f.to_bytes(),
            Payload::U8(v) => vec![*v],
            Payload::WirelessConfig(w) => w.to_bytes().to_vec(),
            Payload::Raw(v) => v.clone(),
        })
    }
}

/// A frame with its payload decoded.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Message {
    /// Bus id.
    pub bus_id: u8,
    /// Message id.
    pub id: MessageId,
    /// Decoded payload.
    pub payload: Payload,
}

impl Message {
    /// Decodes a frame's payload.
    pub fn decode(frame: &Frame) -> Result<Message, Error> {
        Ok(Message {
            bus_id: frame.bus_id,
            id: frame.message_id,
            payload: Payload::decode(frame.message_id, &frame.payload)?,
        })
    }

    /// Builds the frame.
    pub fn to_frame(&self) -> Result<Frame, Error> {
        Ok(Frame::new(self.bus_id, self.id, self.payload.to_bytes()?))
    }
}
