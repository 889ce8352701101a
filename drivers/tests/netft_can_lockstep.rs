//! The Net F/T CAN late-reply defect (docs/netft.md, "Late replies"), reproduced and fixed in
//! virtual time: the driver's session ([`NetftCanSession`]) and the device core
//! ([`NetftCanCore`]) stepped over an in-memory bus (two ordered [`VirtualLink`]s, 130 µs per
//! direction, frames as Linux `struct can_frame`). No SocketCAN needed.
//!
//! The device answers data request `n` with Fx = `n` (its own count, equal to the driver's
//! request number since the bus loses nothing), so a sample is fresh exactly when its Fx is
//! the number of the request it was returned for. Request 5 is answered 60 ms late; the reply
//! timeout is 20 ms, the horizon 80 ms (4 timeouts, the default).
//!
//! `Legacy` is the driver before the fix, as a model: discard the frames queued, send, take
//! the first complete reply before the deadline. Against a device whose task needs a little
//! time per request (as under qemu's TCG) it stays behind to the end, the VM's symptom.

use drivers::link::{LinkModel, VirtualLink};
use drivers::netft_can::core::NetftCanCore;
use drivers::netft_can::session::{CanEvent, NetftCanSession};
use drivers::netft_can::{can_frame_bytes, can_frame_from_bytes};
use protocol::netft::can::{CanAssembler, CanFrame, CanMessage, CanRequest, CanSample};

const MS: u64 = 1_000_000;
const US: u64 = 1_000;
const BASE: u32 = 0x0A0;
const TIMEOUT: u64 = 20 * MS;

/// What a request came to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    /// A sample with this Fx.
    Sample(i16),
    Timeout,
}

/// The driver side, as the harness sees it.
trait Host {
    fn request(&mut self, now: u64);
    fn poll_transmit(&mut self) -> Option<CanFrame>;
    /// A frame the socket had queued or that arrives while waiting.
    fn handle_frame(&mut self, now: u64, frame: &CanFrame);
    fn poll_timeout(&self) -> Option<u64>;
    fn handle_timeout(&mut self, now: u64);
    fn poll_outcome(&mut self) -> Option<Outcome>;
    /// (timeouts, stale frames)
    fn counts(&self) -> (u64, u64);
}

struct Fixed(NetftCanSession);

impl Host for Fixed {
    fn request(&mut self, now: u64) {
        self.0.request(now, CanRequest::ShortData);
    }
    fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.0.poll_transmit()
    }
    fn handle_frame(&mut self, now: u64, frame: &CanFrame) {
        self.0.handle_frame(now, frame);
    }
    fn poll_timeout(&self) -> Option<u64> {
        self.0.poll_timeout()
    }
    fn handle_timeout(&mut self, now: u64) {
        self.0.handle_timeout(now);
    }
    fn poll_outcome(&mut self) -> Option<Outcome> {
        let current = self.0.next_request() - 1;
        while let Some(e) = self.0.poll_event() {
            match e {
                CanEvent::Sample {
                    request,
                    sample: CanSample::Short(s),
                    ..
                } if request == current => return Some(Outcome::Sample(s.counts[0])),
                CanEvent::Timeout { request } if request == current => {
                    return Some(Outcome::Timeout);
                }
                _ => {}
            }
        }
        None
    }
    fn counts(&self) -> (u64, u64) {
        let s = self.0.stats();
        (s.timeouts, s.stale)
    }
}

/// The driver before the fix (`discard_queued`, send, first complete reply or timeout).
#[derive(Default)]
struct Legacy {
    inbox: Vec<CanFrame>,
    waiting: bool,
    deadline: u64,
    assembler: CanAssembler,
    transmit: Option<CanFrame>,
    outcome: Option<Outcome>,
    timeouts: u64,
    stale: u64,
}

impl Host for Legacy {
    fn request(&mut self, now: u64) {
        self.stale += self.inbox.drain(..).count() as u64;
        self.waiting = true;
        self.deadline = now + TIMEOUT;
        self.assembler = CanAssembler::new();
        self.transmit = Some(
            CanMessage::Request(CanRequest::ShortData)
                .encode(BASE)
                .unwrap(),
        );
    }
    fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.transmit.take()
    }
    fn handle_frame(&mut self, _now: u64, frame: &CanFrame) {
        if !self.waiting {
            self.inbox.push(*frame);
            return;
        }
        let m = CanMessage::decode(BASE, frame).unwrap();
        if let Some(CanSample::Short(s)) = self.assembler.push(&m) {
            self.waiting = false;
            self.outcome = Some(Outcome::Sample(s.counts[0]));
        }
    }
    fn poll_timeout(&self) -> Option<u64> {
        self.waiting.then_some(self.deadline)
    }
    fn handle_timeout(&mut self, now: u64) {
        if self.waiting && now >= self.deadline {
            self.waiting = false;
            self.timeouts += 1;
            self.outcome = Some(Outcome::Timeout);
        }
    }
    fn poll_outcome(&mut self) -> Option<Outcome> {
        self.outcome.take()
    }
    fn counts(&self) -> (u64, u64) {
        (self.timeouts, self.stale)
    }
}

/// The device and the bus between it and the host, in virtual time.
struct World {
    t: u64,
    core: NetftCanCore,
    device_count: i32,
    down: VirtualLink,
    up: VirtualLink,
    /// Frames the host's socket received while the host was not waiting (the fixed shell reads
    /// them at its next request, as the tokio driver does).
    inbox: Vec<CanFrame>,
}

impl World {
    fn new(core: NetftCanCore, seed: u64) -> Self {
        let bus = LinkModel {
            latency_ns: 130 * US,
            jitter_ns: 0,
            ordered: true,
            ..LinkModel::default()
        };
        Self {
            t: 0,
            core,
            device_count: 0,
            down: VirtualLink::new(bus.clone(), seed),
            up: VirtualLink::new(bus, seed ^ 1),
            inbox: Vec::new(),
        }
    }

    fn send_from_host(&mut self, host: &mut dyn Host) {
        while let Some(f) = host.poll_transmit() {
            self.down.send(self.t, &can_frame_bytes(&f));
        }
    }

    /// Everything due at `self.t`; frames for the host go to it when `waiting`, else to the
    /// socket's queue.
    fn step(&mut self, host: &mut dyn Host, waiting: bool) {
        while let Some(b) = self.down.poll_recv(self.t) {
            let frame = can_frame_from_bytes(&b.try_into().unwrap()).unwrap();
            let count = &mut self.device_count;
            let mut source = || {
                *count += 1;
                [*count, 0, 0, 0, 0, 0]
            };
            self.core.handle_frame(self.t, &frame, &mut source);
        }
        while let Some(f) = self.core.poll_transmit(self.t) {
            self.up.send(self.t, &can_frame_bytes(&f));
        }
        while let Some(b) = self.up.poll_recv(self.t) {
            let frame = can_frame_from_bytes(&b.try_into().unwrap()).unwrap();
            if waiting {
                host.handle_frame(self.t, &frame);
            } else {
                self.inbox.push(frame);
            }
        }
        if waiting && host.poll_timeout().is_some_and(|d| d <= self.t) {
            host.handle_timeout(self.t);
        }
        self.send_from_host(host);
    }

    fn next_event(&self, host: &dyn Host, waiting: bool) -> Option<u64> {
        [
            self.down.poll_timeout(),
            self.up.poll_timeout(),
            self.core.poll_timeout(),
            if waiting { host.poll_timeout() } else { None },
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// Runs the bus with the host idle until `t`.
    fn idle_until(&mut self, host: &mut dyn Host, t: u64) {
        while let Some(next) = self.next_event(host, false).filter(|n| *n <= t) {
            self.t = self.t.max(next);
            self.step(host, false);
        }
        self.t = self.t.max(t);
    }

    /// One request and its outcome.
    fn request(&mut self, host: &mut dyn Host) -> Outcome {
        host.request(self.t);
        self.send_from_host(host);
        for f in std::mem::take(&mut self.inbox) {
            host.handle_frame(self.t, &f);
        }
        loop {
            self.send_from_host(host);
            if let Some(o) = host.poll_outcome() {
                return o;
            }
            let next = self
                .next_event(host, true)
                .expect("a request always has a deadline");
            self.t = self.t.max(next);
            self.step(host, true);
        }
    }
}

/// Polls `count` times every `period` (0: back to back), the bridge's `interval` with
/// `MissedTickBehavior::Delay`. Returns (request number, outcome) and the host's counts.
fn poll(
    host: &mut dyn Host,
    core: NetftCanCore,
    period: u64,
    count: u64,
) -> (Vec<(u64, Outcome)>, (u64, u64)) {
    let mut world = World::new(core, 7);
    let mut out = Vec::new();
    let mut tick = 0;
    for n in 1..=count {
        world.idle_until(host, tick);
        let started = world.t;
        out.push((n, world.request(host)));
        tick = (started + period).max(world.t);
    }
    (out, host.counts())
}

/// Request 5 answered 60 ms late; every other request takes `service` of the device's time.
fn late_device(service: u64) -> NetftCanCore {
    let mut core = NetftCanCore::new(BASE);
    core.set_answer_delay(Box::new(move |n| {
        Some(if n == 5 { 60 * MS } else { service })
    }));
    core
}

fn fixed() -> Fixed {
    Fixed(NetftCanSession::new(BASE, TIMEOUT, 0))
}

/// Samples whose Fx is not their own request's number.
fn behind(out: &[(u64, Outcome)]) -> Vec<(u64, i16)> {
    out.iter()
        .filter_map(|&(n, o)| match o {
            Outcome::Sample(fx) if i64::from(fx) != n as i64 => Some((n, fx)),
            _ => None,
        })
        .collect()
}

fn timeouts(out: &[(u64, Outcome)]) -> Vec<u64> {
    out.iter()
        .filter(|(_, o)| *o == Outcome::Timeout)
        .map(|(n, _)| *n)
        .collect()
}

/// The periods of the VM's runs: back to back, 2 ms (500 Hz), 10 ms.
const PERIODS: [u64; 3] = [0, 2 * MS, 10 * MS];

#[test]
fn the_legacy_driver_stays_behind_after_a_late_reply() {
    // A device task that needs a little longer per request than the driver's cycle (the
    // TCG VM): after the late burst the legacy driver takes the oldest reply still in flight
    // for each new request, and the device's backlog never drains.
    for (period, service) in [(0, 500 * US), (2 * MS, 2500 * US), (10 * MS, 10_500 * US)] {
        let (out, (timeouts_n, _stale)) =
            poll(&mut Legacy::default(), late_device(service), period, 40);
        let behind = behind(&out);
        println!("legacy, period {period} ns: behind {behind:?}, timeouts {timeouts_n}");
        assert!(
            behind.iter().any(|(n, _)| *n == 40),
            "period {period}: the legacy driver caught up: {out:?}"
        );
        assert!(behind.len() >= 30, "period {period}: {behind:?}");
    }
}

#[test]
fn the_legacy_driver_takes_a_late_reply_for_a_later_request_even_with_an_instant_device() {
    // With an instant device the legacy driver catches up (the queue is discarded), but the
    // first reply after the burst, 5's, is still returned for request 8.
    for period in PERIODS {
        let (out, counts) = poll(&mut Legacy::default(), late_device(0), period, 40);
        assert_eq!(behind(&out), [(8, 5)], "period {period}");
        assert_eq!(counts, (3, 6), "period {period}");
    }
}

#[test]
fn after_a_late_reply_every_sample_answers_its_own_request() {
    for period in PERIODS {
        for service in [0, 500 * US, 2500 * US, 10_500 * US] {
            let (out, (timeouts_n, stale)) = poll(&mut fixed(), late_device(service), period, 40);
            println!(
                "fixed, period {period} ns, service {service} ns: timeouts {:?}, stale {stale}",
                timeouts(&out)
            );
            assert_eq!(
                behind(&out),
                [],
                "period {period}, service {service}: {out:?}"
            );
            // Requests 5..: 5 times out (its answer takes 60 ms), and so do the requests sent
            // while the device works on it, until the one whose answer comes within 20 ms.
            // 5 times out (its answer takes 60 ms), and so do 6 and 7, sent while the device
            // works on it; with 10.5 ms per request, 8's answer comes 31.5 ms after the burst
            // starts, so 8 times out too. Each timed-out request's reply came late and was
            // dropped as stale: two frames each.
            let want: u64 = if service > TIMEOUT / 2 { 4 } else { 3 };
            assert_eq!(
                (timeouts(&out), timeouts_n, stale),
                ((5..5 + want).collect::<Vec<u64>>(), want, 2 * want),
                "period {period}, service {service}"
            );
        }
    }
}

#[test]
fn exact_counts_with_an_instant_device() {
    // The device needs no time apart from request 5 (60 ms): request 5 is sent at the end of
    // request 4; requests are 20 ms apart while each times out, so 5, 6 and 7 time out and the
    // burst at 60 ms brings 5's, 6's and 7's replies (6 stale frames), then 8's, fresh.
    // Polled every 10 ms the requests go out on the 10 ms grid after the timeouts, same count.
    let expect = [(0, 3), (2 * MS, 3), (10 * MS, 3)];
    for (period, want) in expect {
        let (out, (timeouts_n, stale)) = poll(&mut fixed(), late_device(0), period, 40);
        assert_eq!(behind(&out), [], "{out:?}");
        assert_eq!(
            (timeouts(&out), timeouts_n, stale),
            ((5..5 + want).collect::<Vec<u64>>(), want, 2 * want),
            "period {period}"
        );
    }
}

#[test]
fn a_lost_request_resyncs_within_two_horizons() {
    // Request 5 is never answered; the device answers every other one at once. 6's reply is
    // taken for 5's (stale), 6 times out, 7's reply for 6's, and so on: no wrong sample, but
    // no fresh one either, until the FIFO has not been empty for a horizon (80 ms); then a
    // request waits until the outstanding ones have expired, goes out alone, and the session
    // is in step again.
    for period in PERIODS {
        let mut core = NetftCanCore::new(BASE);
        core.set_answer_delay(Box::new(|n| (n != 5).then_some(0)));
        let mut host = fixed();
        let (out, (timeouts_n, stale)) = poll(&mut host, core, period, 40);
        let st = host.0.stats();
        println!(
            "lost request, period {period} ns: timeouts {:?}, stale {stale}, stats {st:?}",
            timeouts(&out)
        );
        assert_eq!(behind(&out), [], "{out:?}");
        // 5..=8 time out (20 ms each, 80 ms of FIFO never empty); 6's, 7's and 8's replies
        // were taken for 5's, 6's and 7's (6 stale frames); 9 waits until 8 has expired (the
        // one request given up), goes out alone and is answered: 36 samples, all fresh.
        assert_eq!(timeouts(&out), [5, 6, 7, 8], "period {period}");
        assert_eq!((timeouts_n, stale), (4, 6));
        assert_eq!((st.resyncs, st.expired, st.stale_replies), (1, 1, 3));
        assert_eq!(st.samples, 36);
        assert!(matches!(out.last(), Some((40, Outcome::Sample(40)))));
    }
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    const HORIZON: u64 = 80 * MS;

    /// A device that answers in order, each data request within `delays[n]` of its arrival
    /// (at most the horizon less the bus) or never (`None`), then `clean` requests at once.
    fn device(delays: Vec<Option<u64>>) -> NetftCanCore {
        let mut core = NetftCanCore::new(BASE);
        core.set_serial(false);
        core.set_answer_delay(Box::new(move |n| {
            delays
                .get(usize::try_from(n - 1).unwrap())
                .copied()
                .unwrap_or(Some(0))
        }));
        core
    }

    fn delay() -> impl Strategy<Value = Option<u64>> {
        prop_oneof![
            6 => Just(Some(0)),
            2 => (0..TIMEOUT).prop_map(Some),
            2 => (TIMEOUT..HORIZON - MS).prop_map(Some),
            1 => Just(None),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 500,
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn no_sample_is_attributed_to_the_wrong_request(
            delays in proptest::collection::vec(delay(), 1..40),
            period in prop_oneof![Just(0u64), 0..12 * MS],
        ) {
            let disturbed = delays.len() as u64;
            let mut host = Fixed(NetftCanSession::new(BASE, TIMEOUT, 0));
            // Enough clean requests afterwards to cover two horizons of resync and timeouts.
            let count = disturbed + 30;
            let (out, _) = poll(&mut host, device(delays), period, count);
            prop_assert_eq!(behind(&out), vec![], "{:?}", out);
            // In step again: the last requests are answered fresh.
            let tail: Vec<_> = out.iter().rev().take(3).map(|(_, o)| *o).collect();
            prop_assert!(
                tail.iter().all(|o| matches!(o, Outcome::Sample(_))),
                "not back in step: {:?} (stats {:?})", out, host.0.stats()
            );
        }
    }
}
