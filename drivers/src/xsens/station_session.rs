//! The Awinda station driver's protocol without I/O: the session of
//! [`super::driver::StationDriver`] (GoToConfig, ReqDID, ReqProductCode, ReqFWRev,
//! DisableMaster, EnableMaster, ReqConfiguration polled until the MTws joined,
//! SetOutputConfiguration, GoToMeasurement, then per-MTw MTData2) and its supervision
//! (reconnect with exponential backoff after any loss) as a state machine fed with
//! `(bytes, now)` that yields the bytes to send, [`StationEvent`]s and its next timeout.
//!
//! The shell owns the port: it opens it when [`StationSession::wants_open`] says so and reports
//! [`StationSession::opened`] or [`StationSession::open_failed`], feeds what it reads to
//! [`StationSession::handle_bytes`] (end of file: [`StationSession::closed`]), writes what
//! [`StationSession::poll_transmit`] yields, and calls [`StationSession::handle_timeout`] at
//! [`StationSession::poll_timeout`]. Every frame both ways is also offered to the shell's wire
//! tap ([`StationSession::poll_tap`]). Requests, retries, the handling of WakeUp, Error,
//! stray data and unexpected replies, the counters ([`LinkStats`]) and the event sequence are
//! those of the tokio driver's `station_run`; that driver is not yet a shell over this session
//! (it still runs its own straight-line copy of the sequence).

use std::collections::VecDeque;

use protocol::xbus::awinda as aw;
use protocol::xbus::config::FirmwareRevision;
use protocol::xbus::{
    DataItem, DeviceConfiguration, ErrorCode, Frame, Framer, MessageId, MtData2,
    OutputConfiguration,
};

use super::driver::{
    DeviceInfo, Direction, DriverError, LinkStats, MtwData, StationDriverConfig, StationEvent,
    max_update_rate,
};

/// Pause between two ReqConfiguration polls while the MTws join (ns).
const JOIN_POLL_NS: u64 = 250_000_000;

fn ns(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Which request of the sequence is outstanding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    GoToConfig,
    ReqDid,
    ReqProductCode,
    ReqFirmware,
    DisableMaster,
    EnableMaster,
    ReqConfiguration,
    SetOutput,
    GoToMeasurement,
    StopGoToConfig,
    StopDisableMaster,
}

impl Step {
    fn id(self) -> MessageId {
        match self {
            Self::GoToConfig | Self::StopGoToConfig => MessageId::GoToConfig,
            Self::ReqDid => MessageId::ReqDid,
            Self::ReqProductCode => MessageId::ReqProductCode,
            Self::ReqFirmware => MessageId::ReqFirmwareRevision,
            Self::DisableMaster | Self::StopDisableMaster => MessageId::DisableMaster,
            Self::EnableMaster => MessageId::EnableMaster,
            Self::ReqConfiguration => MessageId::ReqConfiguration,
            Self::SetOutput => MessageId::SetOutputConfiguration,
            Self::GoToMeasurement => MessageId::GoToMeasurement,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum State {
    /// No port; open it at `retry_at_ns`.
    Closed { retry_at_ns: u64 },
    /// A request is outstanding.
    Request {
        step: Step,
        request: Frame,
        tries: u32,
        deadline_ns: u64,
    },
    /// Waiting before the next ReqConfiguration poll.
    JoinWait { until_ns: u64 },
    /// Streaming; silent past `deadline_ns` means lost.
    Measuring { deadline_ns: u64 },
    /// Stopped on request.
    Stopped,
}

/// The station session; see the module docs.
#[derive(Debug)]
pub struct StationSession {
    cfg: StationDriverConfig,
    state: State,
    framer: Framer,
    stats: LinkStats,
    /// Counters of earlier sessions (the framer restarts per session).
    base: LinkStats,
    connections_at_open: u64,
    backoff_ns: u64,
    stop_requested: bool,
    // Gathered over the sequence.
    device_id: u32,
    product_code: Option<String>,
    join_deadline_ns: u64,
    mtws: Vec<u32>,
    rate: u16,
    transmit: VecDeque<Vec<u8>>,
    tap: VecDeque<(Direction, Vec<u8>)>,
    events: VecDeque<StationEvent>,
}

impl StationSession {
    /// A session that opens the port at `now_ns`.
    pub fn new(cfg: StationDriverConfig, now_ns: u64) -> Self {
        let backoff_ns = ns(cfg.timing.backoff_initial);
        Self {
            cfg,
            state: State::Closed {
                retry_at_ns: now_ns,
            },
            framer: Framer::new(),
            stats: LinkStats::default(),
            base: LinkStats::default(),
            connections_at_open: 0,
            backoff_ns,
            stop_requested: false,
            device_id: 0,
            product_code: None,
            join_deadline_ns: 0,
            mtws: Vec::new(),
            rate: 0,
            transmit: VecDeque::new(),
            tap: VecDeque::new(),
            events: VecDeque::new(),
        }
    }

    /// Counters so far (cumulative over reconnects).
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Whether the session holds the port open.
    pub fn is_open(&self) -> bool {
        !matches!(self.state, State::Closed { .. } | State::Stopped)
    }

    /// Whether the shell should open the port now.
    pub fn wants_open(&self, now_ns: u64) -> bool {
        matches!(self.state, State::Closed { retry_at_ns } if now_ns >= retry_at_ns)
    }

    /// Whether the session measures (streams MTw data).
    pub fn is_measuring(&self) -> bool {
        matches!(self.state, State::Measuring { .. })
    }

    /// The port is open (its stale input drained): the sequence starts with GoToConfig.
    pub fn opened(&mut self, now_ns: u64) {
        if !self.wants_open(now_ns) {
            return;
        }
        self.framer = Framer::new();
        self.base = self.stats;
        self.connections_at_open = self.stats.connections;
        self.request(now_ns, Step::GoToConfig, Vec::new());
    }

    /// Opening the port failed (`reason`): a lost session, retried after the backoff.
    pub fn open_failed(&mut self, now_ns: u64, reason: &str) {
        if self.wants_open(now_ns) {
            self.end_session(now_ns, DriverError::Serial(reason.to_owned()));
        }
    }

    /// The port reported end of file (unplugged).
    pub fn closed(&mut self, now_ns: u64) {
        if self.is_open() {
            self.end_session(now_ns, DriverError::Closed);
        }
    }

    /// Asks the session to stop cleanly (GoToConfig, radio off, then [`StationEvent::Stopped`]).
    pub fn stop(&mut self, now_ns: u64) {
        self.stop_requested = true;
        match self.state {
            State::Measuring { .. } | State::JoinWait { .. } => {
                self.request(now_ns, Step::StopGoToConfig, Vec::new());
            }
            State::Closed { .. } => {
                self.state = State::Stopped;
                self.events.push_back(StationEvent::Stopped);
            }
            State::Request { .. } | State::Stopped => {}
        }
    }

    fn sync_stats(&mut self) {
        let f = self.framer.stats();
        let s = &mut self.stats;
        s.frames = self.base.frames + f.frames;
        s.garbage_bytes = self.base.garbage_bytes + f.skipped_bytes;
        s.bad_checksums = self.base.bad_checksums + f.bad_checksums;
        s.oversized = self.base.oversized + f.oversized;
    }

    fn send(&mut self, frame: &Frame) {
        match frame.to_bytes() {
            Ok(b) => {
                self.tap.push_back((Direction::Tx, b.clone()));
                self.transmit.push_back(b);
            }
            Err(e) => tracing::warn!("xbus: cannot encode {}: {e}", frame.message_id.name()),
        }
    }

    fn request(&mut self, now_ns: u64, step: Step, payload: Vec<u8>) {
        let request = Frame::new(0xFF, step.id(), payload);
        self.send(&request);
        self.state = State::Request {
            step,
            request,
            tries: 1,
            deadline_ns: now_ns.saturating_add(ns(self.cfg.timing.reply_timeout)),
        };
    }

    fn end_session(&mut self, now_ns: u64, e: DriverError) {
        tracing::warn!(
            "xbus: session ended: {e}; reconnecting in {} ms",
            self.backoff_ns / 1_000_000
        );
        self.sync_stats();
        self.stats.reconnects += 1;
        self.events.push_back(StationEvent::Disconnected {
            reason: e.to_string(),
        });
        if self.stats.connections > self.connections_at_open {
            self.backoff_ns = ns(self.cfg.timing.backoff_initial);
        }
        self.state = State::Closed {
            retry_at_ns: now_ns.saturating_add(self.backoff_ns),
        };
        self.backoff_ns = self
            .backoff_ns
            .saturating_mul(2)
            .min(ns(self.cfg.timing.backoff_max));
        self.transmit.clear();
    }

    /// Bytes read from the port at `now_ns`.
    pub fn handle_bytes(&mut self, now_ns: u64, mut data: &[u8]) {
        if !self.is_open() {
            return;
        }
        while !data.is_empty() {
            let took = self.framer.push(data);
            data = data.get(took..).unwrap_or_default();
            if took == 0 {
                // Full buffer without a frame cannot happen after pop() returned None;
                // clear defensively so a read never spins.
                self.framer.clear();
            }
            while let Some(f) = self.framer.pop() {
                self.sync_stats();
                if let Ok(b) = f.to_bytes() {
                    self.tap.push_back((Direction::Rx, b));
                }
                self.on_frame(now_ns, &f);
                if !self.is_open() {
                    return;
                }
            }
        }
        self.sync_stats();
    }

    fn unexpected(&mut self, context: &str, f: &Frame) {
        self.stats.unexpected += 1;
        tracing::warn!(
            "xbus: unexpected {} (0x{:02X}) while {context}",
            f.message_id.name(),
            f.message_id.raw(),
        );
    }

    fn on_frame(&mut self, now_ns: u64, f: &Frame) {
        match self.state.clone() {
            State::Request { step, request, .. } => self.on_reply(now_ns, step, &request, f),
            State::Measuring { .. } => {
                self.state = State::Measuring {
                    deadline_ns: now_ns.saturating_add(ns(self.cfg.timing.data_timeout)),
                };
                self.on_measurement(now_ns, f);
            }
            State::JoinWait { .. } => match f.message_id {
                MessageId::MtData2 | MessageId::MasterIndication => {}
                _ => self.unexpected("waiting for MTws", f),
            },
            State::Closed { .. } | State::Stopped => {}
        }
    }

    fn on_reply(&mut self, now_ns: u64, step: Step, request: &Frame, f: &Frame) {
        let id = step.id();
        match f.message_id {
            m if m == id.ack() => self.acked(now_ns, step, f),
            MessageId::Error => {
                self.stats.device_errors += 1;
                tracing::warn!("xbus: {} refused", id.name());
                let code = f
                    .payload
                    .first()
                    .map(|c| ErrorCode::from_raw(*c))
                    .unwrap_or(ErrorCode::Other(0));
                match step {
                    // Optional identity: a refusal leaves it unknown.
                    Step::ReqProductCode => {
                        self.product_code = None;
                        self.request(now_ns, Step::ReqFirmware, Vec::new());
                    }
                    Step::ReqFirmware => self.identified(now_ns, None),
                    _ => self.end_session(
                        now_ns,
                        DriverError::Device {
                            request: id.name(),
                            code,
                        },
                    ),
                }
            }
            MessageId::WakeUp => {
                // Power-up or reset: keep the device in Config, then ask again.
                self.send(&Frame::master(MessageId::WakeUpAck, Vec::new()));
                self.send(request);
            }
            // Data still streaming before GoToConfig took effect, station notices.
            MessageId::MtData2 | MessageId::MasterIndication => {}
            _ => self.unexpected(id.name(), f),
        }
    }

    fn bad_reply(&mut self, now_ns: u64, request: &'static str, error: String) {
        self.end_session(now_ns, DriverError::BadReply { request, error });
    }

    fn identified(&mut self, now_ns: u64, firmware: Option<FirmwareRevision>) {
        let info = DeviceInfo {
            device_id: self.device_id,
            product_code: self.product_code.take(),
            firmware,
            output_configuration: None,
        };
        self.events.push_back(StationEvent::Connected(info));
        // Radio off (resets children), then on on the chosen channel.
        self.request(now_ns, Step::DisableMaster, Vec::new());
    }

    fn acked(&mut self, now_ns: u64, step: Step, f: &Frame) {
        match step {
            Step::GoToConfig => self.request(now_ns, Step::ReqDid, Vec::new()),
            Step::ReqDid => match f.payload.as_slice() {
                [a, b, c, d] => {
                    self.device_id = u32::from_be_bytes([*a, *b, *c, *d]);
                    self.request(now_ns, Step::ReqProductCode, Vec::new());
                }
                p => {
                    let hex = p.iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>();
                    self.bad_reply(now_ns, "ReqDid", hex.join(" "));
                }
            },
            Step::ReqProductCode => {
                self.product_code = protocol::xbus::config::decode_product_code(&f.payload).ok();
                self.request(now_ns, Step::ReqFirmware, Vec::new());
            }
            Step::ReqFirmware => {
                let fw = FirmwareRevision::decode(&f.payload).ok();
                self.identified(now_ns, fw);
            }
            Step::DisableMaster => match aw::encode_enable_master(self.cfg.channel) {
                Ok(enable) => self.request(now_ns, Step::EnableMaster, enable.to_vec()),
                Err(e) => self.bad_reply(now_ns, "EnableMaster", e.to_string()),
            },
            Step::EnableMaster => {
                self.join_deadline_ns = now_ns.saturating_add(ns(self.cfg.join_timeout));
                self.request(now_ns, Step::ReqConfiguration, Vec::new());
            }
            Step::ReqConfiguration => {
                let c = match DeviceConfiguration::decode(&f.payload) {
                    Ok(c) => c,
                    Err(e) => return self.bad_reply(now_ns, "ReqConfiguration", e.to_string()),
                };
                self.mtws = c.devices.iter().map(|d| d.device_id).collect();
                if self.mtws.len() >= self.cfg.mtws || now_ns >= self.join_deadline_ns {
                    let Some(max_rate) = max_update_rate(self.mtws.len()) else {
                        return self
                            .end_session(now_ns, DriverError::NoMtws(self.cfg.join_timeout));
                    };
                    self.rate = self
                        .cfg
                        .update_rate
                        .unwrap_or(max_rate)
                        .min(max_rate)
                        .max(1);
                    self.events
                        .push_back(StationEvent::MtwsJoined(self.mtws.clone()));
                    // Inferred: the update rate travels as an output configuration of the
                    // snapshot.
                    let wanted = OutputConfiguration::awinda_snapshot(self.rate);
                    self.request(now_ns, Step::SetOutput, wanted.to_bytes());
                } else if self.stop_requested {
                    self.request(now_ns, Step::StopGoToConfig, Vec::new());
                } else {
                    self.state = State::JoinWait {
                        until_ns: now_ns.saturating_add(JOIN_POLL_NS),
                    };
                }
            }
            Step::SetOutput => self.request(now_ns, Step::GoToMeasurement, Vec::new()),
            Step::GoToMeasurement => {
                self.stats.connections += 1;
                self.events.push_back(StationEvent::Measuring {
                    update_rate: self.rate,
                });
                if self.stop_requested {
                    self.request(now_ns, Step::StopGoToConfig, Vec::new());
                } else {
                    self.state = State::Measuring {
                        deadline_ns: now_ns.saturating_add(ns(self.cfg.timing.data_timeout)),
                    };
                }
            }
            Step::StopGoToConfig => self.request(now_ns, Step::StopDisableMaster, Vec::new()),
            Step::StopDisableMaster => {
                self.state = State::Stopped;
                self.events.push_back(StationEvent::Stopped);
            }
        }
    }

    fn on_measurement(&mut self, now_ns: u64, f: &Frame) {
        match f.message_id {
            MessageId::MtData2 => {
                let m = match MtData2::decode(&f.payload) {
                    Ok(m) => m,
                    Err(e) => {
                        self.stats.decode_errors += 1;
                        tracing::warn!("xbus: undecodable MTw data ({e})");
                        return;
                    }
                };
                let rssi = m.find(|i| match i {
                    DataItem::Rssi(r) => Some(*r),
                    _ => None,
                });
                for item in &m.items {
                    if let DataItem::AwindaSnapshot {
                        snapshot,
                        retransmitted,
                    } = item
                    {
                        self.stats.samples += 1;
                        self.events.push_back(StationEvent::Data(MtwData {
                            t_ns: now_ns,
                            bus_id: f.bus_id,
                            snapshot: *snapshot,
                            retransmitted: *retransmitted,
                            rssi,
                        }));
                    }
                }
            }
            MessageId::MasterIndication => {}
            MessageId::WakeUp => {
                self.send(&Frame::master(MessageId::WakeUpAck, Vec::new()));
                self.end_session(now_ns, DriverError::DeviceReset);
            }
            MessageId::Error => {
                self.stats.device_errors += 1;
                tracing::warn!("xbus: station error while measuring");
            }
            _ => self.unexpected("measuring", f),
        }
    }

    /// Time-outs due by `now_ns`: a retry, the next join poll, silence while measuring.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        match self.state.clone() {
            State::Request {
                step,
                request,
                tries,
                deadline_ns,
            } if now_ns >= deadline_ns => {
                let retries = self.cfg.timing.retries.max(1);
                if tries >= retries {
                    return self.end_session(
                        now_ns,
                        DriverError::Timeout {
                            request: step.id().name(),
                            tries: retries,
                        },
                    );
                }
                self.send(&request);
                self.state = State::Request {
                    step,
                    request,
                    tries: tries + 1,
                    deadline_ns: now_ns.saturating_add(ns(self.cfg.timing.reply_timeout)),
                };
            }
            State::JoinWait { until_ns } if now_ns >= until_ns => {
                if self.stop_requested {
                    self.request(now_ns, Step::StopGoToConfig, Vec::new());
                } else {
                    self.request(now_ns, Step::ReqConfiguration, Vec::new());
                }
            }
            State::Measuring { deadline_ns } if now_ns >= deadline_ns => {
                self.end_session(now_ns, DriverError::Silent(self.cfg.timing.data_timeout));
            }
            _ => {}
        }
    }

    /// When [`StationSession::handle_timeout`] (or, closed, the shell's open) is due next.
    pub fn poll_timeout(&self) -> Option<u64> {
        match self.state {
            State::Closed { retry_at_ns } => Some(retry_at_ns),
            State::Request { deadline_ns, .. } | State::Measuring { deadline_ns } => {
                Some(deadline_ns)
            }
            State::JoinWait { until_ns } => Some(until_ns),
            State::Stopped => None,
        }
    }

    /// The next bytes to write to the port.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.transmit.pop_front()
    }

    /// The next frame for the wire tap, both directions, in wire order per direction.
    pub fn poll_tap(&mut self) -> Option<(Direction, Vec<u8>)> {
        self.tap.pop_front()
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<StationEvent> {
        self.events.pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::xsens::motion::Stationary;
    use crate::xsens::station_emulator::{StationDevice, StationEmulatorConfig};

    const MS: u64 = 1_000_000;

    /// Steps the session against the station core in memory for `ms` milliseconds; `noise`
    /// at `noise_at` ms is written on the line before the device's bytes.
    fn run(ms: u64, noise: Option<(u64, Vec<u8>)>) -> (Vec<String>, LinkStats, usize) {
        let mut dev = StationDevice::new(
            StationEmulatorConfig::with_mtws(1),
            vec![Box::new(Stationary([1.0, 0.0, 0.0, 0.0]))],
        );
        let mut s = StationSession::new(StationDriverConfig::new("virtual"), 0);
        let mut framer = Framer::new();
        let mut events = Vec::new();
        let mut data = 0;
        let mut next_frame_ns = 0;
        for k in 0..=ms {
            let now = k * MS;
            dev.set_time(now as f64 * 1e-9);
            if s.wants_open(now) {
                s.opened(now);
            }
            s.handle_timeout(now);
            let mut to_host = Vec::new();
            if let Some((at, bytes)) = &noise
                && *at == k
            {
                to_host.extend_from_slice(bytes);
            }
            while let Some(b) = s.poll_transmit() {
                framer.push_all(&b, |f| {
                    for r in dev.handle(&f) {
                        to_host.extend(r.to_bytes().unwrap());
                    }
                });
            }
            if now >= next_frame_ns {
                next_frame_ns = now + 1_000_000_000 / u64::from(dev.update_rate());
                for f in dev.next_frame() {
                    to_host.extend(f.to_bytes().unwrap());
                }
            }
            s.handle_bytes(now, &to_host);
            while s.poll_tap().is_some() {}
            while let Some(e) = s.poll_event() {
                match e {
                    StationEvent::Data(_) => data += 1,
                    other => events.push(format!("{other:?}")),
                }
            }
        }
        (events, s.stats(), data)
    }

    #[test]
    fn the_session_configures_the_station_and_measures() {
        let (events, stats, data) = run(2000, None);
        assert_eq!(events.len(), 3, "{events:?}");
        assert!(events[0].starts_with("Connected"), "{events:?}");
        assert_eq!(events[1], "MtwsJoined([11800576])");
        assert_eq!(events[2], "Measuring { update_rate: 120 }");
        // ≈ 120 Hz from the measurement start (after ≈ 0.45 s of handshake and join).
        assert!((150..=200).contains(&data), "{data}");
        assert_eq!(stats.connections, 1);
        assert_eq!(stats.reconnects, 0);
        assert_eq!(stats.garbage_bytes, 0);
    }

    #[test]
    fn garbage_on_the_line_is_skipped_and_counted_exactly() {
        let noise: Vec<u8> = (0..200u32)
            .map(|i| (i as u8).wrapping_mul(37) | 0x01)
            .collect();
        let (events, stats, data) = run(2000, Some((1000, noise)));
        assert_eq!(stats.garbage_bytes, 200, "{stats:?}");
        assert_eq!(stats.reconnects, 0, "{events:?}");
        assert!(data > 150, "{data}");
    }

    #[test]
    fn silence_while_measuring_is_a_lost_session_retried_with_backoff() {
        let mut s = StationSession::new(StationDriverConfig::new("virtual"), 0);
        // No port at all: each open fails, retried after 100, 200, 400 ms ….
        let mut opens = Vec::new();
        for k in 0..2000u64 {
            let now = k * MS;
            if s.wants_open(now) {
                opens.push(k);
                s.open_failed(now, "No such file or directory");
            }
        }
        assert_eq!(opens, [0, 100, 300, 700, 1500]);
        assert_eq!(s.stats().reconnects, 5);
        // An open port that never answers: GoToConfig is tried 5 times, 200 ms apart.
        let mut s = StationSession::new(StationDriverConfig::new("virtual"), 0);
        s.opened(0);
        let mut sent = 0;
        for k in 0..=1000u64 {
            s.handle_timeout(k * MS);
            while s.poll_transmit().is_some() {
                sent += 1;
            }
        }
        assert_eq!(sent, 5);
        match s.poll_event() {
            Some(StationEvent::Disconnected { reason }) => {
                assert_eq!(reason, "no reply to GoToConfig after 5 tries");
            }
            other => panic!("{other:?}"),
        }
    }

    proptest::proptest! {
        /// Hostile bytes in any state of the sequence never panic: skipped and counted by the
        /// framer, or handled as a typed session end (retried).
        #[test]
        fn hostile_bytes_are_skipped_or_end_the_session_typed(
            chunks in proptest::collection::vec(
                proptest::collection::vec(proptest::prelude::any::<u8>(), 0..300), 1..8),
        ) {
            let mut s = StationSession::new(StationDriverConfig::new("virtual"), 0);
            s.opened(0);
            let mut t = 0;
            for c in &chunks {
                t += 7 * MS;
                s.handle_bytes(t, c);
                s.handle_timeout(t);
                if s.wants_open(t) {
                    s.opened(t);
                }
                while s.poll_transmit().is_some() {}
                while s.poll_tap().is_some() {}
                while s.poll_event().is_some() {}
            }
            let st = s.stats();
            let total: usize = chunks.iter().map(Vec::len).sum();
            proptest::prop_assert!(st.garbage_bytes <= total as u64);
        }
    }
}
