//! Net F/T RDT in virtual time: the device's RDT service ([`RdtCore`]) and the reader's
//! session ([`RdtSession`]) over two [`VirtualLink`]s on one [`VirtualTime`], through the real
//! codec. `netft_loop.rs` checks the restart over localhost sockets with `restarts >= 1` (a
//! loaded host may add one); here every count and instant is exact, derived in the comments
//! from the device's record grid (record k of a stream due k / rate after the start, the first
//! at once), its 7 kHz `ft_sequence`, and the session's restart timeout. No sockets, no sleeps.

use std::sync::Arc;

use drivers::clock::{Clock, VirtualTime};
use drivers::link::{LinkModel, Stall, VirtualLink};
use drivers::netft::rdt_core::{RdtAction, RdtCore};
use drivers::netft::rdt_session::{NetFtSample, RdtSession};
use drivers::netft::source::SensorState;
use drivers::netft::{ConstantWrench, NetFtEmulatorConfig, SensorModel};
use protocol::netft::Calibration;
use protocol::netft::rdt::{self, RdtCommand};

const MS: u64 = 1_000_000;
/// Virtual time at which the device and the session start.
const T0: u64 = 1_000 * MS;
/// One-way latency of both wires, no jitter (our choice: every instant stays on the 1 ms grid).
const LATENCY: u64 = MS;
/// The restart timeout `restarts_after_a_stall` gives the driver.
const RESTART_TIMEOUT: u64 = 60 * MS;
/// The wrench the device reports (N, N·m).
const WRENCH: [f64; 6] = [1.5, -2.0, 9.81, 0.1, -0.2, 0.3];
/// Iterations at one instant after which the rig reports that time no longer advances.
const STUCK_AFTER: u32 = 10_000;

/// The device's default rate, on which the figures below are derived.
fn rate_hz() -> u32 {
    let rate = NetFtEmulatorConfig::default().rdt_rate_hz;
    assert_eq!(rate, 1000);
    rate
}

/// The device's `ft_sequence` for a record sampled `t_ns` after the device started (7 kHz).
fn ft_at(t_ns: u64) -> u32 {
    (t_ns / MS * 7) as u32
}

struct Rig {
    time: Arc<VirtualTime>,
    clock: Clock,
    device: RdtCore,
    sensor: SensorState,
    session: RdtSession,
    to_device: VirtualLink,
    to_bridge: VirtualLink,
    /// The device abandons its stream after this many datagrams of it, once, as the
    /// emulator's `FaultConfig::stall_after` (the datagram after them is generated, not sent).
    stall_after: Option<u64>,
    in_stream: u64,
    stalls: u64,
    /// Until then the device is off: it answers and streams nothing.
    dead_until: u64,
    samples: Vec<NetFtSample>,
    requests: Vec<(u64, RdtCommand)>,
    buf: [u8; rdt::MAX_DATAGRAM_LEN],
}

impl Rig {
    fn new() -> Self {
        let e = NetFtEmulatorConfig::default();
        let time = VirtualTime::new(T0, 0);
        let clock = Clock::virtual_clock(Arc::clone(&time));
        let model = SensorModel {
            filter_cutoff_hz: 0.0,
            ..e.sensor.clone()
        };
        let calibration = Calibration::new(
            f64::from(e.sensor.counts_per_force),
            f64::from(e.sensor.counts_per_torque),
            e.force_unit,
            e.torque_unit,
        )
        .expect("the emulator's calibration");
        let link = LinkModel {
            latency_ns: LATENCY,
            jitter_ns: 0,
            ..LinkModel::default()
        };
        let mut rig = Self {
            device: RdtCore::new(T0, rate_hz(), e.buffer_size, e.control_commands_stop_stream),
            sensor: SensorState::new(model, Box::new(ConstantWrench(WRENCH))),
            session: RdtSession::new(RdtCommand::StartRealtime, RESTART_TIMEOUT, calibration, T0),
            to_device: VirtualLink::new(link.clone(), 1),
            to_bridge: VirtualLink::new(link, 2),
            stall_after: None,
            in_stream: 0,
            stalls: 0,
            dead_until: 0,
            samples: Vec::new(),
            requests: Vec::new(),
            buf: [0; rdt::MAX_DATAGRAM_LEN],
            time,
            clock,
        };
        rig.flush();
        rig
    }

    fn now(&self) -> u64 {
        self.clock.now_ns()
    }

    /// Sends every request the session queued, now.
    fn flush(&mut self) {
        let now = self.now();
        while let Some((command, (bytes, len))) = self.session.poll_transmit() {
            self.requests.push((now, command));
            self.to_device
                .send(now, bytes.get(..len).unwrap_or_default());
        }
    }

    /// Handles every event up to and including `t_end`, then sets the clock to `t_end`.
    fn run_until(&mut self, t_end: u64) {
        let mut same = 0u32;
        loop {
            let now = self.now();
            let mut next = self.session.poll_timeout();
            let others = [
                self.device.poll_timeout(),
                self.to_device.poll_timeout(),
                self.to_bridge.poll_timeout(),
            ];
            for t in others.into_iter().flatten() {
                next = next.min(t);
            }
            let next = next.max(now);
            if next > t_end {
                self.time.advance_to(t_end);
                return;
            }
            same = if next == now { same + 1 } else { 0 };
            assert!(same < STUCK_AFTER, "time does not advance at {}", next - T0);
            self.time.advance_to(next);
            self.step(next);
        }
    }

    /// Everything due at `now`: requests into the device, its datagrams, datagrams into the
    /// session, its timeout, its requests.
    fn step(&mut self, now: u64) {
        while let Some(b) = self.to_device.poll_recv(now) {
            if now < self.dead_until {
                continue;
            }
            let r = self.device.handle_request(now, &b, &mut self.sensor);
            if let Ok((_, RdtAction::Started(_))) = r {
                self.in_stream = 0;
            }
        }
        while let Some((len, _)) = self
            .device
            .poll_transmit(now, &mut self.sensor, &mut self.buf)
        {
            if self.stall_after.is_some_and(|n| self.in_stream >= n) {
                self.stall_after = None;
                self.stalls += 1;
                self.device.abandon_stream();
                break;
            }
            self.in_stream += 1;
            self.to_bridge
                .send(now, self.buf.get(..len).unwrap_or_default());
        }
        while let Some(b) = self.to_bridge.poll_recv(now) {
            if let Some(s) = self.session.handle_datagram(now, &b) {
                self.samples.push(s);
            }
        }
        self.session.handle_timeout(now);
        self.flush();
    }
}

#[test]
fn restarts_once_after_a_device_stall() {
    // As `restarts_after_a_stall`: the device abandons its stream after 100 datagrams.
    let mut rig = Rig::new();
    rig.stall_after = Some(100);
    rig.run_until(T0 + 400 * MS);
    // The start leaves at T0, stream 1 starts at T0 + 1 ms: record n (from 1) leaves at
    // T0 + n ms and arrives at T0 + (n + 1) ms. The 100th arrives at 101 ms; nothing follows,
    // so the session restarts exactly one timeout later, at 161 ms; the device starts stream 2
    // at 162 ms, its record m arriving at (162 + m) ms.
    assert_eq!(rig.stalls, 1);
    let last_of_1 = rig.samples.get(99).copied().expect("100 records");
    assert_eq!(
        (last_of_1.rdt_sequence, last_of_1.mono_ns),
        (100, T0 + 101 * MS)
    );
    assert_eq!(
        rig.requests,
        vec![
            (T0, RdtCommand::StartRealtime),
            (T0 + 161 * MS, RdtCommand::StartRealtime)
        ]
    );
    assert_eq!(rig.requests[1].0 - last_of_1.mono_ns, RESTART_TIMEOUT);
    let first_of_2 = rig.samples.get(100).copied().expect("stream 2");
    assert_eq!(
        (first_of_2.rdt_sequence, first_of_2.mono_ns),
        (1, T0 + 163 * MS)
    );
    let stats = rig.session.stats();
    assert_eq!(stats.restarts, 1);
    assert_eq!(stats.starts_sent, 2);
    assert_eq!(stats.streams, 2);
    assert_eq!(rig.device.stats().streams_started, 2);
    // Stream 2 numbers from 1, so no rdt_sequence gap: nothing counts as lost. What the stall
    // cost is in ft_sequence: the last record of stream 1 was sampled at device time 100 ms
    // (700), the first of stream 2 at 162 ms (1134): the 61 records of 101..=161 ms were
    // never made — the timeout plus both wire legs (62 ms), less one record period.
    assert_eq!(stats.lost, 0);
    assert_eq!(stats.duplicates_or_reordered, 0);
    assert_eq!((last_of_1.ft_sequence, first_of_2.ft_sequence), (700, 1134));
    assert_eq!((first_of_2.ft_sequence - last_of_1.ft_sequence) / 7 - 1, 61);
    // By 400 ms, stream 2 has delivered m = 1..=238.
    assert_eq!(stats.records, 100 + 238);
    assert_eq!(rig.samples.last().map(|s| s.rdt_sequence), Some(238));
    // Closing stops the stream: two stops, the device idle.
    rig.session.close();
    rig.flush();
    rig.run_until(T0 + 402 * MS);
    assert!(!rig.device.streaming());
    assert_eq!(rig.session.stats().starts_sent, 2);
}

#[test]
fn a_reader_held_past_the_timeout_restarts_once_and_loses_nothing() {
    // The reading side is held for 100 ms from 100.5 ms (a host stall): what would arrive in
    // [100.5 ms, 200.5 ms) arrives at 200.5 ms, in order.
    let mut rig = Rig::new();
    rig.to_bridge.add_stall(Stall {
        start_ns: T0 + 100 * MS + 500_000,
        duration_ns: 100 * MS,
    });
    rig.run_until(T0 + 400 * MS);
    // The last record before the stall (n = 99) arrived at 100 ms: the session restarts a
    // healthy stream at 160 ms. The device gets the start at 161 ms, before its record of
    // 161 ms, so stream 1 ends after n = 160 and stream 2 record m leaves at (160 + m) ms.
    // The next timeout would be at 220 ms, after the stall: exactly one restart.
    let stats = rig.session.stats();
    assert_eq!(stats.restarts, 1);
    assert_eq!(stats.starts_sent, 2);
    assert_eq!(stats.streams, 2);
    assert_eq!(rig.requests[1], (T0 + 160 * MS, RdtCommand::StartRealtime));
    // Held and delivered at 200.5 ms in one burst: stream 1 n = 100..=160 and stream 2
    // m = 1..=39 (due to arrive at (161 + m) ms < 200.5 ms).
    let burst = rig
        .samples
        .iter()
        .filter(|s| s.mono_ns == T0 + 200 * MS + 500_000)
        .count();
    assert_eq!(burst, 61 + 39);
    // Nothing was lost: stream 1 sampled device times 1..=160 ms and stream 2 from 161 ms, so
    // ft_sequence advances by one record (7 at 7 kHz) from each sample to the next; by 400 ms
    // stream 2 delivered m = 1..=239.
    assert_eq!(stats.lost, 0);
    assert_eq!(stats.duplicates_or_reordered, 0);
    assert_eq!(stats.records, 160 + 239);
    assert_eq!(rig.samples.len(), 399);
    assert_eq!(rig.samples.first().map(|s| s.ft_sequence), Some(ft_at(MS)));
    assert!(
        rig.samples
            .windows(2)
            .all(|w| w[1].ft_sequence - w[0].ft_sequence == 7)
    );
}

#[test]
fn a_silent_device_is_asked_again_every_timeout() {
    // The device is off until 250 ms: the starts of 0, 60, 120, 180 and 240 ms reach it at
    // +1 ms and go unanswered; the one of 300 ms reaches it at 301 ms and starts the stream,
    // whose record m arrives at (301 + m) ms.
    let mut rig = Rig::new();
    rig.dead_until = T0 + 250 * MS;
    rig.run_until(T0 + 400 * MS);
    let at: Vec<u64> = rig.requests.iter().map(|(t, _)| (t - T0) / MS).collect();
    assert_eq!(at, vec![0, 60, 120, 180, 240, 300]);
    let stats = rig.session.stats();
    assert_eq!(stats.restarts, 5);
    assert_eq!(stats.starts_sent, 6);
    assert_eq!(stats.streams, 1);
    assert_eq!(stats.records, 99);
    let first = rig.samples.first().copied().expect("a record");
    assert_eq!(first.mono_ns, T0 + 302 * MS);
    assert_eq!(first.ft_sequence, ft_at(301 * MS));
}

#[test]
fn bias_device_bias_and_latch_restart_nothing_by_timeout() {
    let mut rig = Rig::new();
    let counts_per_unit = 1e6;
    // Software bias at 50.5 ms: the latest counts (record 49) become zero; no request.
    rig.run_until(T0 + 50 * MS + 500_000);
    assert_eq!(
        rig.samples.last().map(|s| s.counts[2]),
        Some((WRENCH[2] * counts_per_unit).round() as i32)
    );
    rig.session.bias();
    rig.flush();
    rig.run_until(T0 + 100 * MS + 500_000);
    assert_eq!(rig.session.stats().starts_sent, 1);
    let after_bias: Vec<_> = rig
        .samples
        .iter()
        .filter(|s| s.mono_ns > T0 + 50 * MS + 500_000)
        .collect();
    // Records 50..=99 arrived at 51..=100 ms.
    assert_eq!(after_bias.len(), 50);
    assert!(after_bias.iter().all(|s| s.wrench.to_array() == [0.0; 6]));
    // Device bias at 100.5 ms: 0x0042 then a start, both at the device at 101.5 ms; the bias
    // ends stream 1 (after its record of 101 ms) and stream 2 starts at once, its first record
    // arriving at 102.5 ms: a 0.5 ms gap, no timeout.
    rig.session.clear_bias();
    rig.session.device_bias(rig.now());
    rig.flush();
    rig.run_until(T0 + 150 * MS + 500_000);
    let after_device_bias: Vec<_> = rig
        .samples
        .iter()
        .filter(|s| s.mono_ns > T0 + 102 * MS)
        .collect();
    // Stream 2 records m = 1..=49 arrived at 102.5..=150.5 ms, counts zeroed by the device.
    assert_eq!(after_device_bias.len(), 49);
    assert!(after_device_bias.iter().all(|s| s.counts == [0; 6]));
    assert_eq!(after_device_bias.first().map(|s| s.rdt_sequence), Some(1));
    // Latch reset at 150.5 ms: 0x0041 then a start: stream 3.
    rig.session.reset_latch(rig.now());
    rig.flush();
    rig.run_until(T0 + 200 * MS);
    let stats = rig.session.stats();
    assert_eq!(stats.restarts, 0);
    assert_eq!(stats.starts_sent, 3);
    assert_eq!(stats.streams, 3);
    assert_eq!(stats.lost, 0);
    let cmds: Vec<RdtCommand> = rig.requests.iter().map(|(_, c)| *c).collect();
    assert_eq!(
        cmds,
        vec![
            RdtCommand::StartRealtime,
            RdtCommand::SetSoftwareBias,
            RdtCommand::StartRealtime,
            RdtCommand::ResetThresholdLatch,
            RdtCommand::StartRealtime,
        ]
    );
    assert_eq!(rig.device.stats().requests, 5);
    assert_eq!(rig.device.stats().streams_started, 3);
}
