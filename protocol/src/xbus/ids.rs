//! Message ids, Error (0x42) codes and device-id families.

macro_rules! message_ids {
    ($( $(#[$doc:meta])* $name:ident = $raw:literal ),* $(,)?) => {
        /// An Xbus message id. The reply to message M has id M+1 ("…Ack"); a request without
        /// data is a query and the same id with data is a set. Unknown ids keep their raw value.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
        pub enum MessageId {
            $( $(#[$doc])* $name, )*
            /// An id this codec has no name for.
            Other(u8),
        }

        impl MessageId {
            /// The byte on the wire.
            pub const fn raw(self) -> u8 {
                match self {
                    $( MessageId::$name => $raw, )*
                    MessageId::Other(v) => v,
                }
            }

            /// The id for a wire byte; every byte maps to exactly one value.
            pub const fn from_raw(raw: u8) -> Self {
                match raw {
                    $( $raw => MessageId::$name, )*
                    v => MessageId::Other(v),
                }
            }

            /// Name as used in the Xsens headers, or "Unknown".
            pub const fn name(self) -> &'static str {
                match self {
                    $( MessageId::$name => stringify!($name), )*
                    MessageId::Other(_) => "Unknown",
                }
            }
        }
    };
}

message_ids! {
    /// 0x00: request the device id.
    ReqDid = 0x00,
    /// 0x01: device id reply (u32).
    DeviceId = 0x01,
    /// 0x04: request/set the sampling period (u16).
    SetPeriod = 0x04,
    /// 0x05: period ack.
    SetPeriodAck = 0x05,
    /// 0x0C: request the (legacy) configuration.
    ReqConfiguration = 0x0C,
    /// 0x0D: configuration reply (98 + 20·N bytes).
    Configuration = 0x0D,
    /// 0x0E: restore factory defaults.
    RestoreFactoryDefaults = 0x0E,
    /// 0x0F: restore-factory-defaults ack.
    RestoreFactoryDefaultsAck = 0x0F,
    /// 0x10: go to Measurement state.
    GoToMeasurement = 0x10,
    /// 0x11: GoToMeasurement ack.
    GoToMeasurementAck = 0x11,
    /// 0x12: request the firmware revision.
    ReqFirmwareRevision = 0x12,
    /// 0x13: firmware revision (3 or 11 bytes).
    FirmwareRevision = 0x13,
    /// 0x18: request/set the baud rate (1-byte code).
    SetBaudrate = 0x18,
    /// 0x19: baud rate ack / reply.
    SetBaudrateAck = 0x19,
    /// 0x1C: request the product code.
    ReqProductCode = 0x1C,
    /// 0x1D: product code (ASCII, up to 20 bytes).
    ProductCode = 0x1D,
    /// 0x1E: request the hardware version.
    ReqHardwareVersion = 0x1E,
    /// 0x1F: hardware version (u8 major, u8 minor).
    HardwareVersion = 0x1F,
    /// 0x2C: request/set sync settings (N × 12 bytes).
    SetSyncSettings = 0x2C,
    /// 0x2D: sync settings ack / reply.
    SetSyncSettingsAck = 0x2D,
    /// 0x30: go to Config state.
    GoToConfig = 0x30,
    /// 0x31: GoToConfig ack.
    GoToConfigAck = 0x31,
    /// 0x32: legacy MTData.
    MtData = 0x32,
    /// 0x34: request one data message (polled output).
    ReqData = 0x34,
    /// 0x35: polled data reply.
    ReqDataAck = 0x35,
    /// 0x36: MTData2.
    MtData2 = 0x36,
    /// 0x3C: Awinda: request retransmission.
    ReqRetransmission = 0x3C,
    /// 0x3D: retransmission ack.
    ReqRetransmissionAck = 0x3D,
    /// 0x3E: WakeUp, sent by the device at power-up and after Reset.
    WakeUp = 0x3E,
    /// 0x3F: WakeUpAck from the host; keeps the device in Config state.
    WakeUpAck = 0x3F,
    /// 0x40: reset the device.
    Reset = 0x40,
    /// 0x41: reset ack.
    ResetAck = 0x41,
    /// 0x42: error (1-byte code).
    Error = 0x42,
    /// 0x43: warning.
    Warning = 0x43,
    /// 0x46: Awinda MasterIndication (unsolicited notices).
    MasterIndication = 0x46,
    /// 0x48: request/set option flags (set: u32 set-mask, u32 clear-mask).
    SetOptionFlags = 0x48,
    /// 0x49: option flags ack / reply (u32).
    SetOptionFlagsAck = 0x49,
    /// 0x4E: Awinda end of recording.
    EndOfRecording = 0x4E,
    /// 0x54: Awinda: discard retransmissions.
    DiscardRetransmissions = 0x54,
    /// 0x70: Awinda keep-alive.
    KeepAlive = 0x70,
    /// 0x7C: Awinda: request station options.
    ReqStationOptions = 0x7C,
    /// 0x84: request/set the location id (u16).
    SetLocationId = 0x84,
    /// 0x85: location id ack / reply.
    SetLocationIdAck = 0x85,
    /// 0x88: Awinda: request battery level.
    ReqBatteryLevel = 0x88,
    /// 0x89: battery level reply.
    BatteryLevel = 0x89,
    /// 0x8A: Awinda: request master settings.
    ReqMasterSettings = 0x8A,
    /// 0x8B: master settings (147 bytes).
    MasterSettings = 0x8B,
    /// 0x90: Awinda: request eMTS (calibration) of an MTw.
    ReqEmts = 0x90,
    /// 0x91: eMTS data (1320 bytes, opaque).
    EmtsData = 0x91,
    /// 0xAE: Awinda access-control list.
    AccessControlList = 0xAE,
    /// 0xAF: access-control list ack.
    AccessControlListAck = 0xAF,
    /// 0xB0: Awinda: scan channels.
    ScanChannels = 0xB0,
    /// 0xB1: scan-channels ack.
    ScanChannelsAck = 0xB1,
    /// 0xB2: Awinda: enable the master radio.
    EnableMaster = 0xB2,
    /// 0xB3: enable-master ack.
    EnableMasterAck = 0xB3,
    /// 0xB4: Awinda: disable the master radio.
    DisableMaster = 0xB4,
    /// 0xB5: disable-master ack.
    DisableMasterAck = 0xB5,
    /// 0xB6: Awinda: request the radio channel.
    ReqRadioChannel = 0xB6,
    /// 0xB7: radio channel reply.
    ReqRadioChannelAck = 0xB7,
    /// 0xB8: Awinda: set/request client (MTw) priority.
    SetClientPriority = 0xB8,
    /// 0xB9: client priority ack.
    SetClientPriorityAck = 0xB9,
    /// 0xBA: Awinda: set/request wireless configuration.
    SetWirelessConfig = 0xBA,
    /// 0xBB: wireless configuration ack.
    SetWirelessConfigAck = 0xBB,
    /// 0xBC: Awinda: update bias.
    UpdateBias = 0xBC,
    /// 0xBD: update-bias ack.
    UpdateBiasAck = 0xBD,
    /// 0xBE: Awinda: toggle I/O pins.
    ToggleIoPins = 0xBE,
    /// 0xBF: toggle-I/O-pins ack.
    ToggleIoPinsAck = 0xBF,
    /// 0xA4: reset orientation (u16 code: heading, inclination, alignment, …).
    ResetOrientation = 0xA4,
    /// 0xA5: reset-orientation ack.
    ResetOrientationAck = 0xA5,
    /// 0xC0: request/set output configuration; for Awinda also "GotoOperational".
    SetOutputConfiguration = 0xC0,
    /// 0xC1: output configuration ack (echoes the configuration).
    SetOutputConfigurationAck = 0xC1,
    /// 0xC2: Awinda: set/request transport mode.
    SetTransportMode = 0xC2,
    /// 0xC3: transport-mode ack.
    SetTransportModeAck = 0xC3,
    /// 0xC4: Awinda: accept an MTw.
    AcceptMtw = 0xC4,
    /// 0xC5: accept ack.
    AcceptMtwAck = 0xC5,
    /// 0xC6: Awinda: reject an MTw.
    RejectMtw = 0xC6,
    /// 0xC7: reject ack.
    RejectMtwAck = 0xC7,
    /// 0xC8: Awinda info request (u8 code).
    InfoRequest = 0xC8,
    /// 0xC9: info-request ack.
    InfoRequestAck = 0xC9,
    /// 0xCA: Awinda: request supported frame rates (u16 XDI).
    ReqFrameRates = 0xCA,
    /// 0xCB: frame rates reply (u16 XDI, then rates).
    ReqFrameRatesAck = 0xCB,
    /// 0xCC: Awinda: start recording.
    StartRecording = 0xCC,
    /// 0xCD: start-recording ack.
    StartRecordingAck = 0xCD,
    /// 0xCE: Awinda: stop recording.
    StopRecording = 0xCE,
    /// 0xCF: stop-recording ack.
    StopRecordingAck = 0xCF,
    /// 0xD0: legacy request/set output mode (u16; mtdef.py OutputMode bits).
    SetOutputMode = 0xD0,
    /// 0xD1: output-mode ack / reply.
    SetOutputModeAck = 0xD1,
    /// 0xD2: legacy request/set output settings (u32; MT0100P bit fields).
    SetOutputSettings = 0xD2,
    /// 0xD3: output-settings ack / reply.
    SetOutputSettingsAck = 0xD3,
    /// 0xDA: request/set error mode (u16).
    SetErrorMode = 0xDA,
    /// 0xDB: error-mode ack / reply.
    SetErrorModeAck = 0xDB,
    /// 0xEC: request/set alignment rotation (u8 + 4 floats).
    SetAlignmentRotation = 0xEC,
    /// 0xED: alignment-rotation ack / reply.
    SetAlignmentRotationAck = 0xED,
}

impl MessageId {
    /// The id of the reply to this message (M+1).
    pub const fn ack(self) -> MessageId {
        MessageId::from_raw(self.raw().wrapping_add(1))
    }

    /// GotoOperational is the Awinda name of 0xC0 (same number as SetOutputConfiguration).
    pub const GOTO_OPERATIONAL: MessageId = MessageId::SetOutputConfiguration;
}

impl From<u8> for MessageId {
    fn from(raw: u8) -> Self {
        MessageId::from_raw(raw)
    }
}

impl From<MessageId> for u8 {
    fn from(id: MessageId) -> u8 {
        id.raw()
    }
}

/// An Error (0x42) code. The payload is one byte, so XDA's host-side result values (≥ 256)
/// never travel on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ErrorCode {
    /// 0: OK.
    Ok,
    /// 1: no bus communication.
    NoBus,
    /// 2: InitBus/SetBID not issued.
    BusNotReady,
    /// 3: invalid period.
    InvalidPeriod,
    /// 4: message invalid or not implemented (clients treat it as "unsupported").
    InvalidMessage,
    /// 16–30: Xbus-Master bus scan and timing faults (raw code kept).
    XbusMasterFault(u8),
    /// 32: baud rate out of range.
    BaudRateOutOfRange,
    /// 33: invalid parameter.
    InvalidParameter,
    /// 35: TX buffer full.
    TxBufferFull,
    /// 36: TX buffer overflow.
    TxBufferOverflow,
    /// 37: wireless subsystem failed.
    WirelessFailed,
    /// 40: device error (update firmware).
    DeviceError,
    /// 41: output exceeds bandwidth (baud too low).
    DataOverflow,
    /// 42: sample buffer full during outage.
    BufferOverflow,
    /// 43: external trigger misbehaving.
    ExternalTrigger,
    /// 44: sample order error.
    SampleStreamOrder,
    /// 45: power dip.
    PowerDip,
    /// 46: current limiter.
    PowerOvercurrent,
    /// 47: temperature out of range.
    OverTemperature,
    /// 48: battery low.
    BatteryLow,
    /// 49: filter profile.
    InvalidFilterProfile,
    /// 50: invalid settings in non-volatile memory.
    InvalidStoredSettings,
    /// 51: control request denied.
    AccessDenied,
    /// Any other code.
    Other(u8),
}

impl ErrorCode {
    /// Code for a wire byte.
    pub fn from_raw(v: u8) -> Self {
        use ErrorCode::*;
        match v {
            0 => Ok,
            1 => NoBus,
            2 => BusNotReady,
            3 => InvalidPeriod,
            4 => InvalidMessage,
            16..=30 => XbusMasterFault(v),
            32 => BaudRateOutOfRange,
            33 => InvalidParameter,
            35 => TxBufferFull,
            36 => TxBufferOverflow,
            37 => WirelessFailed,
            40 => DeviceError,
            41 => DataOverflow,
            42 => BufferOverflow,
            43 => ExternalTrigger,
            44 => SampleStreamOrder,
            45 => PowerDip,
            46 => PowerOvercurrent,
            47 => OverTemperature,
            48 => BatteryLow,
            49 => InvalidFilterProfile,
            50 => InvalidStoredSettings,
            51 => AccessDenied,
            v => Other(v),
        }
    }

    /// The wire byte.
    pub fn raw(self) -> u8 {
        use ErrorCode::*;
        match self {
            Ok => 0,
            NoBus => 1,
            BusNotReady => 2,
            InvalidPeriod => 3,
            InvalidMessage => 4,
            XbusMasterFault(v) | Other(v) => v,
            BaudRateOutOfRange => 32,
            InvalidParameter => 33,
            TxBufferFull => 35,
            TxBufferOverflow => 36,
            WirelessFailed => 37,
            DeviceError => 40,
            DataOverflow => 41,
            BufferOverflow => 42,
            ExternalTrigger => 43,
            SampleStreamOrder => 44,
            PowerDip => 45,
            PowerOvercurrent => 46,
            OverTemperature => 47,
            BatteryLow => 48,
            InvalidFilterProfile => 49,
            InvalidStoredSettings => 50,
            AccessDenied => 51,
        }
    }

    /// Human-readable meaning.
    pub fn description(self) -> &'static str {
        use ErrorCode::*;
        match self {
            Ok => "OK",
            NoBus => "no bus communication",
            BusNotReady => "InitBus/SetBID not issued",
            InvalidPeriod => "invalid period",
            InvalidMessage => "message invalid or not implemented",
            XbusMasterFault(_) => "Xbus Master bus scan or timing fault",
            BaudRateOutOfRange => "baud rate out of range",
            InvalidParameter => "invalid parameter",
            TxBufferFull => "TX buffer full",
            TxBufferOverflow => "TX buffer overflow",
            WirelessFailed => "wireless subsystem failed",
            DeviceError => "device error (update firmware)",
            DataOverflow => "output exceeds bandwidth (baud too low)",
            BufferOverflow => "sample buffer full during outage",
            ExternalTrigger => "external trigger misbehaving",
            SampleStreamOrder => "sample order error",
            PowerDip => "power dip",
            PowerOvercurrent => "current limiter",
            OverTemperature => "temperature out of range",
            BatteryLow => "battery low",
            InvalidFilterProfile => "filter profile",
            InvalidStoredSettings => "invalid settings in non-volatile memory",
            AccessDenied => "control request denied",
            Other(_) => "unknown error code",
        }
    }
}

/// A legacy 32-bit Xsens device id (xsdid.h): bits 0x00F00000 are the high type, 0x000F0000
/// the low type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct DeviceId(pub u32);

/// What kind of device a [`DeviceId`] (or a product code) names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum DeviceFamily {
    /// Xbus Master (0x001xxxxx).
    XbusMaster,
    /// Awinda Station (0x0020xxxx, v2 0x0120xxxx; product code "AW-A2").
    AwindaStation,
    /// Awinda USB Dongle (0x0021xxxx, v2 0x0121xxxx; "AW-DNG2", "AW-DNG2-ANT").
    AwindaDongle,
    /// Awinda OEM board (0x0022xxxx).
    AwindaOem,
    /// Awinda SyncStation (0x0023xxxx).
    AwindaSyncStation,
    /// MTi / MTx (0x003xxxxx, except the MTw).
    MtiMtx,
    /// First-generation MTw (0x0034xxxx).
    Mtw,
    /// MTi-G (0x005xxxxx).
    MtiG,
    /// MTi-10 series (0x006xxxxx): MTi-10/20/30 by the 0x0F000000 digit.
    Mti10Series,
    /// MTi-100 series (0x007xxxxx): MTi-100/200/300 by the 0x0F000000 digit.
    Mti100Series,
    /// MTx2 (0x008xxxxx other than 0x0084xxxx).
    Mtx2,
    /// MTw2: 0x0084xxxx (legacy) or 0x00B4xxxx (Awinda MTw2, product code "MTw2").
    Mtw2,
    /// MTi-1 series (MTi-1/2/3/7/8), identified by product code only (64-bit-id era).
    Mti1Series,
    /// MTi-600 series (MTi-610…680), identified by product code only (64-bit-id era).
    Mti600Series,
    /// Broadcast id 0x80000000.
    Broadcast,
    /// Anything else.
    Unknown,
}

impl DeviceId {
    /// The broadcast id.
    pub const BROADCAST: DeviceId = DeviceId(0x8000_0000);
    /// The "Awinda2" flag of master ids.
    pub const AWINDA2_FLAG: u32 = 0x0100_0000;

    /// High type nibble (bits 20–23).
    pub fn type_high(self) -> u8 {
        ((self.0 >> 20) & 0xF) as u8
    }

    /// Low type nibble (bits 16–19).
    pub fn type_low(self) -> u8 {
        ((self.0 >> 16) & 0xF) as u8
    }

    /// The family per xsdid.h.
    pub fn family(self) -> DeviceFamily {
        use DeviceFamily::*;
        if self == Self::BROADCAST {
            return Broadcast;
        }
        match (self.type_high(), self.type_low()) {
            (0x1, _) => XbusMaster,
            (0x2, 0) => AwindaStation,
            (0x2, 1) => AwindaDongle,
            (0x2, 2) => AwindaOem,
            (0x2, 3) => AwindaSyncStation,
            (0x3, 4) => Mtw,
            (0x3, _) => MtiMtx,
            (0x5, _) => MtiG,
            (0x6, _) => Mti10Series,
            (0x7, _) => Mti100Series,
            (0x8, 4) => Mtw2,
            (0x8, _) => Mtx2,
            (0xB, 4) => Mtw2,
            _ => Unknown,
        }
    }

    /// Whether this is an Awinda2 master (flag 0x01000000 on a type-0x2 id).
    pub fn is_awinda2(self) -> bool {
        self.type_high() == 0x2 && self.0 & Self::AWINDA2_FLAG != 0
    }

    /// Whether this is an Awinda station or dongle (any generation).
    pub fn is_awinda_master(self) -> bool {
        self.type_high() == 0x2
    }

    /// Whether this is a wireless MTw (gen 1 or MTw2).
    pub fn is_mtw(self) -> bool {
        matches!(self.family(), DeviceFamily::Mtw | DeviceFamily::Mtw2)
    }
}

impl DeviceFamily {
    /// Family from a product code string (newer XDA identifies devices this way).
    pub fn from_product_code(code: &str) -> DeviceFamily {
        use DeviceFamily::*;
        let code = code.trim_end_matches(['\0', ' ']).trim();
        let upper = code.to_ascii_uppercase();
        if upper.starts_with("AW-A") {
            return AwindaStation;
        }
        if upper.starts_with("AW-DNG") {
            return AwindaDongle;
        }
        if upper.starts_with("MTW2") {
            return Mtw2;
        }
        if upper.starts_with("MTW") {
            return Mtw;
        }
        let Some(rest) = upper.strip_prefix("MTI-") else {
            return Unknown;
        };
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        match (digits.len(), digits.chars().next()) {
            (1, Some(_)) => Mti1Series,
            (2, Some(_)) => Mti10Series,
            (3, Some('6')) => Mti600Series,
            (3, Some(_)) => Mti100Series,
            _ => Unknown,
        }
    }
}

impl core::fmt::Display for DeviceId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:08X}", self.0)
    }
}
