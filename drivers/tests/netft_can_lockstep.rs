//! The Net F/T CAN late-reply defect (docs/netft.md, "Late replies"), reproduced and fixed in
//! virtual time: the driver's session ([`NetftCanSession`]) and the device core
//! ([`NetftCanCore`]) stepped over an in-memory bus (two ordered [`VirtualLink`]s, 130 µs per
//! direction, frames as Linux `struct can_frame`). No SocketCAN needed.
//!
//! The device answers data request `n` with Fx = `n` (its own count, equal to the driver's
//! request number since the bus loses nothing), so a sample is attributed right exactly when
//! its Fx is the number of the request it is returned for. Request 5 is answered 60 ms late;
//! the reply timeout is 20 ms, the horizon 80 ms (4 timeouts, the default). The harness notes
//! when each data request went on the bus, so a sample's stamp (its request's send time) is
//! checked against the request that really produced it.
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

/// What a poll came to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    /// A sample with this Fx, returned for request `request`, stamped `requested_ns`.
    Sample {
        request: u64,
        fx: i16,
        requested_ns: u64,
    },
    Timeout,
}

impl Outcome {
    fn sample(request: u64, fx: i16, requested_ns: u64) -> Self {
        Outcome::Sample {
            request,
            fx,
            requested_ns,
        }
    }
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

/// The session as the tokio driver drives it: a poll asks for a request (joining one still
/// within its timeout) and returns the newest sample, or the timeout of its request.
struct Fixed(NetftCanSession, u64);

impl Host for Fixed {
    fn request(&mut self, now: u64) {
        self.1 = self.0.request(now, CanRequest::ShortData).unwrap();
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
        let mut outcome = None;
        while let Some(e) = self.0.poll_event() {
            match e {
                CanEvent::Sample {
                    request,
                    requested_ns,
                    sample: CanSample::Short(s),
                    ..
                } => outcome = Some(Outcome::sample(request, s.counts[0], requested_ns)),
                CanEvent::Timeout { request } if request == self.1 => {
                    outcome = outcome.or(Some(Outcome::Timeout));
                }
                _ => {}
            }
        }
        outcome
    }
    fn counts(&self) -> (u64, u64) {
        let s = self.0.stats();
        (s.timeouts, s.late)
    }
}

/// The driver before the fix (`discard_queued`, send, first complete reply or timeout).
#[derive(Default)]
struct Legacy {
    inbox: Vec<CanFrame>,
    waiting: bool,
    requests: u64,
    sent_ns: u64,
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
        self.requests += 1;
        self.sent_ns = now;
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
            self.outcome = Some(Outcome::sample(self.requests, s.counts[0], self.sent_ns));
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
    /// When each data request went on the bus (the device's request `n` is entry `n - 1`).
    sent_at: Vec<u64>,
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
            sent_at: Vec::new(),
        }
    }

    fn send_from_host(&mut self, host: &mut dyn Host) {
        while let Some(f) = host.poll_transmit() {
            if matches!(
                CanMessage::decode(BASE, &f),
                Ok(CanMessage::Request(CanRequest::ShortData))
            ) {
                self.sent_at.push(self.t);
            }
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
                // As the tokio shell does once the frames received are handled: a request
                // held back behind the answered one goes out.
                host.handle_timeout(self.t);
                self.send_from_host(host);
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

/// A run of polls: (poll number, outcome), the host's (timeouts, late or stale frames), when
/// each data request went on the bus, and when each poll returned.
struct Run {
    out: Vec<(u64, Outcome)>,
    counts: (u64, u64),
    sent_at: Vec<u64>,
    returned_at: Vec<u64>,
}

/// Polls `count` times every `period` (0: back to back), the bridge's `interval` with
/// `MissedTickBehavior::Delay`.
fn poll(host: &mut dyn Host, core: NetftCanCore, period: u64, count: u64) -> Run {
    let mut world = World::new(core, 7);
    let mut out = Vec::new();
    let mut returned_at = Vec::new();
    let mut tick = 0;
    for n in 1..=count {
        world.idle_until(host, tick);
        let started = world.t;
        out.push((n, world.request(host)));
        returned_at.push(world.t);
        tick = (started + period).max(world.t);
    }
    Run {
        out,
        counts: host.counts(),
        sent_at: world.sent_at,
        returned_at,
    }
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
    Fixed(NetftCanSession::new(BASE, TIMEOUT, 0), 0)
}

/// Samples whose Fx is not the number of the request they are returned for: (request, Fx).
fn behind(out: &[(u64, Outcome)]) -> Vec<(u64, i16)> {
    out.iter()
        .filter_map(|&(_, o)| match o {
            Outcome::Sample { request, fx, .. } if i64::from(fx) != request as i64 => {
                Some((request, fx))
            }
            _ => None,
        })
        .collect()
}

/// Samples stamped later than their data can be: after the request that produced them (Fx)
/// went on the bus. (request, Fx, stamp, that request's send time.)
fn stamped_young(run: &Run) -> Vec<(u64, i16, u64, u64)> {
    run.out
        .iter()
        .filter_map(|&(_, o)| match o {
            Outcome::Sample {
                request,
                fx,
                requested_ns,
            } => {
                let sent = run.sent_at[usize::try_from(fx).unwrap() - 1];
                (requested_ns > sent).then_some((request, fx, requested_ns, sent))
            }
            Outcome::Timeout => None,
        })
        .collect()
}

/// The most a consumer's sample age (counted from the stamp) reached before the next sample,
/// over the run, and the polls' samples in order: (returned at, stamp).
fn peak_age(run: &Run) -> u64 {
    let samples: Vec<(u64, u64)> = run
        .out
        .iter()
        .zip(&run.returned_at)
        .filter_map(|((_, o), at)| match o {
            Outcome::Sample { requested_ns, .. } => Some((*at, *requested_ns)),
            Outcome::Timeout => None,
        })
        .collect();
    samples
        .windows(2)
        .map(|w| w[1].0 - w[0].1)
        .max()
        .unwrap_or(0)
}

fn timeouts(out: &[(u64, Outcome)]) -> Vec<u64> {
    out.iter()
        .filter(|(_, o)| *o == Outcome::Timeout)
        .map(|(n, _)| *n)
        .collect()
}

/// The periods of the VM's runs: back to back, 2 ms (500 Hz), 10 ms.
const PERIODS: [u64; 3] = [0, 2 * MS, 10 * MS];
/// Request to complete reply on the idle bus: 130 µs each way.
const ANSWER: u64 = 260 * US;

#[test]
fn the_legacy_driver_stays_behind_after_a_late_reply() {
    // A device task that needs a little longer per request than the driver's cycle (the
    // TCG VM): after the late burst the legacy driver takes the oldest reply still in flight
    // for each new request, and the device's backlog never drains.
    for (period, service) in [(0, 500 * US), (2 * MS, 2500 * US), (10 * MS, 10_500 * US)] {
        let run = poll(&mut Legacy::default(), late_device(service), period, 40);
        let behind = behind(&run.out);
        println!(
            "legacy, period {period} ns: behind {behind:?}, timeouts {}",
            run.counts.0
        );
        assert!(
            behind.iter().any(|(n, _)| *n == 40),
            "period {period}: the legacy driver caught up: {:?}",
            run.out
        );
        assert!(behind.len() >= 30, "period {period}: {behind:?}");
    }
}

#[test]
fn the_legacy_driver_takes_a_late_reply_for_a_later_request_even_with_an_instant_device() {
    // With an instant device the legacy driver catches up (the queue is discarded), but the
    // first reply after the burst, 5's, is still returned for request 8.
    for period in PERIODS {
        let run = poll(&mut Legacy::default(), late_device(0), period, 40);
        assert_eq!(behind(&run.out), [(8, 5)], "period {period}");
        assert_eq!(run.counts, (3, 6), "period {period}");
    }
}

#[test]
fn after_a_late_reply_every_sample_answers_its_own_request() {
    // Before one request on the bus at a time, 6 and 7 (and 8 with 10.5 ms per request) were
    // sent while the device worked on 5, timed out and their replies were dropped as stale:
    // 3 (4) timeouts and 6 (8) stale frames, and 60 ms or more without a sample. Now 6 is held
    // back until 5's reply comes; that reply is 5's sample (late, stamped at 5's send time),
    // then 6 goes out: 1 timeout, 2 late frames, whatever the period and the device's speed.
    for period in PERIODS {
        for service in [0, 500 * US, 2500 * US, 10_500 * US] {
            let mut host = fixed();
            let run = poll(&mut host, late_device(service), period, 40);
            let st = host.0.stats();
            println!(
                "fixed, period {period} ns, service {service} ns: timeouts {:?}, late frames {}, peak age {} ns",
                timeouts(&run.out),
                run.counts.1,
                peak_age(&run)
            );
            assert_eq!(behind(&run.out), [], "period {period}, service {service}");
            assert_eq!(
                stamped_young(&run),
                [],
                "period {period}, service {service}"
            );
            assert_eq!(
                (timeouts(&run.out), run.counts),
                (vec![5], (1, 2)),
                "period {period}, service {service}"
            );
            // Poll 6 returns 5's late sample, stamped when 5 went on the bus; poll 7 joins 6.
            assert!(
                matches!(run.out[5].1, Outcome::Sample { request: 5, fx: 5, requested_ns }
                    if requested_ns == run.sent_at[4]),
                "{:?}",
                run.out[5]
            );
            assert_eq!((st.late_replies, st.held, st.expired), (1, 1, 0));
            assert_eq!(run.sent_at.len(), 39, "40 polls, one joined its request");
            // The age of the newest sample peaks as 5's reply comes: 5 was sent right after
            // 4's sample (at most one period later) and answered 60 ms (plus its service
            // time) after.
            assert!(
                peak_age(&run) <= period.max(ANSWER + service) + 60 * MS + service + ANSWER,
                "period {period}, service {service}: {}",
                peak_age(&run)
            );
        }
    }
}

#[test]
fn exact_counts_with_an_instant_device() {
    // The device needs no time apart from request 5 (60 ms): 5 times out at 20 ms, 6 is held
    // back 40 ms minus the period (asked for one period after 5's timeout) until 5's reply,
    // then answered at once.
    for period in PERIODS {
        let mut host = fixed();
        let run = poll(&mut host, late_device(0), period, 40);
        let st = host.0.stats();
        assert_eq!(behind(&run.out), [], "{:?}", run.out);
        assert_eq!(
            (timeouts(&run.out), run.counts),
            (vec![5], (1, 2)),
            "period {period}"
        );
        assert_eq!((st.samples, st.late_replies), (39, 1), "period {period}");
        // 5 went on the bus at sent_at[4]; its reply 60 ms later.
        let five = run.sent_at[4];
        assert_eq!(
            run.sent_at[5],
            five + 60 * MS + ANSWER,
            "6 goes out on 5's reply"
        );
        // 6 is asked for as 5 times out (the period has passed by then).
        assert_eq!(st.held_ns, 60 * MS + ANSWER - TIMEOUT);
        assert_eq!(st.max_answer_ns, 60 * MS + ANSWER);
    }
}

#[test]
fn a_lost_request_is_given_up_after_one_horizon() {
    // Request 5 is never answered; the device answers every other one at once. Before one
    // request on the bus at a time, 6's reply was taken for 5's (stale), and so on, until a
    // resync after the FIFO had not emptied for a horizon: 5..=8 timed out, 6 stale frames,
    // up to two horizons without a sample. Now 6 waits until 5 is given up (one horizon after
    // it went out), goes out and is answered: its sample is stamped at 5's send time (the
    // reply might have been 5's), 7's at its own. 39 samples, all attributed right.
    for period in PERIODS {
        let mut core = NetftCanCore::new(BASE);
        core.set_answer_delay(Box::new(|n| (n != 5).then_some(0)));
        let mut host = fixed();
        let run = poll(&mut host, core, period, 40);
        let st = host.0.stats();
        println!(
            "lost request, period {period} ns: timeouts {:?}, peak age {} ns, stats {st:?}",
            timeouts(&run.out),
            peak_age(&run)
        );
        assert_eq!(behind(&run.out), [], "{:?}", run.out);
        assert_eq!(stamped_young(&run), []);
        assert_eq!(timeouts(&run.out), [5], "period {period}");
        assert_eq!(run.counts, (1, 0));
        assert_eq!((st.expired, st.held, st.late_replies), (1, 1, 0));
        assert_eq!(st.samples, 39);
        let horizon = 4 * TIMEOUT;
        assert_eq!(
            run.sent_at[5],
            run.sent_at[4] + horizon + 1,
            "6 after the give-up"
        );
        assert_eq!(
            run.out[5].1,
            Outcome::sample(6, 6, run.sent_at[4]),
            "period {period}"
        );
        assert!(matches!(
            run.out.last(),
            Some((
                40,
                Outcome::Sample {
                    request: 40,
                    fx: 40,
                    ..
                }
            ))
        ));
        // No sample for about one horizon: from 4's request (its sample's stamp) to 6's
        // reply, 4's answer or one period, the horizon, and 6's answer.
        assert_eq!(
            peak_age(&run),
            period.max(ANSWER) + horizon + 1 + ANSWER,
            "period {period}"
        );
    }
}

#[test]
fn a_reply_later_than_the_horizon_is_never_stamped_younger_than_its_data() {
    // Outside the session's assumption: 5 is answered after 100 ms, past the 80 ms horizon.
    // 5 is given up and 6 sent (and times out); 5's reply then comes and is taken for 6's,
    // but stamped at 5's send time (the first reply after a give-up); 6's own reply, right
    // behind it, finds nothing unanswered and is dropped (unsolicited): 7, held back until
    // then, is in step again.
    for period in PERIODS {
        let mut core = NetftCanCore::new(BASE);
        core.set_answer_delay(Box::new(|n| Some(if n == 5 { 100 * MS } else { 0 })));
        let mut host = fixed();
        let run = poll(&mut host, core, period, 40);
        let st = host.0.stats();
        assert_eq!(stamped_young(&run), [], "period {period}");
        assert_eq!(behind(&run.out), [(6, 5)], "period {period}");
        assert!(
            run.out
                .contains(&(7, Outcome::sample(6, 5, run.sent_at[4]))),
            "{:?}",
            run.out
        );
        assert_eq!((st.expired, st.unsolicited), (1, 1), "period {period}");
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
            let answers = delays.clone();
            let mut host = Fixed(NetftCanSession::new(BASE, TIMEOUT, 0), 0);
            // Enough clean requests afterwards to cover a horizon and the timeouts.
            let count = disturbed + 30;
            let run = poll(&mut host, device(delays), period, count);
            prop_assert_eq!(behind(&run.out), vec![], "{:?}", run.out);
            prop_assert_eq!(stamped_young(&run), vec![]);
            // In step again: the last requests are answered fresh.
            let tail: Vec<_> = run.out.iter().rev().take(3).map(|(_, o)| *o).collect();
            prop_assert!(
                tail.iter().all(|o| matches!(o, Outcome::Sample { .. })),
                "not back in step: {:?} (stats {:?})", run.out, host.0.stats()
            );
            // The session adds no silence of its own (a bound of this test): the age of the
            // newest sample (counted from its request) grows at most by two of the device's
            // answers, two periods, and a horizon (and a nanosecond) for each request never
            // answered among those that a gap spans. A gap spans the lost requests between two
            // samples, and one more before the first when that one is stamped at a given-up
            // request: the most lost requests with at most one answered among them.
            let answer = answers.iter().flatten().max().copied().unwrap_or(0) + ANSWER;
            let mut lost = 0u64;
            for i in 0..answers.len() {
                let (mut answered, mut n) = (0, 0u64);
                for d in &answers[i..] {
                    answered += usize::from(d.is_some());
                    if answered > 1 {
                        break;
                    }
                    n += u64::from(d.is_none());
                }
                lost = lost.max(n);
            }
            let bound = 2 * answer + 2 * period.max(ANSWER) + lost * (HORIZON + 1);
            prop_assert!(peak_age(&run) <= bound, "{} > {}", peak_age(&run), bound);
        }
    }
}
