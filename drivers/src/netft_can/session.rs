//! The bridge's side of the Net F/T CAN interface, sans-IO: it numbers the data requests,
//! keeps one on the bus at a time, assembles reply frames and decides which request each
//! complete reply answers. Fed `(frame, now)` and request calls; polled for the frames to send,
//! for events (a sample, a timeout) and for its next timeout. The tokio
//! [`super::NetftCanDriver`] and the lock-step tests drive the same session.
//!
//! # One request on the bus
//!
//! Replies carry no request number (the 16-bit sample number is the device's own counter), and
//! the device copies its data into the reply when a request arrives (Net F/T manual §15). The
//! session therefore sends a data request only when no earlier one is **unanswered**: a request
//! asked for while one is unanswered is held back (`held`) until that one is answered or
//! given up; it goes out at the next [`NetftCanSession::handle_timeout`], after the frames
//! already received. A complete reply then answers the one unanswered request, whether it came
//! within the reply timeout (a sample for the current request) or after it (`late`: still
//! that request's sample, delivered as such). Every sample carries its request's send time
//! (`requested_ns`): the device cannot have copied its data before, so an age counted from it
//! is never too small, however late the reply came.
//!
//! The reply timeout only reports (a [`CanEvent::Timeout`] for the caller, `timeouts`); the
//! request stays unanswered. A request unanswered for longer than the **horizon** is given up
//! (`expired`) and a held one goes out. The session assumes that the device answers every
//! request it answers at all within the horizon. A reply later than that, if it comes while
//! nothing is unanswered, is still the given-up request's (delivered late); if it comes after
//! the next request went out it is taken for that one, and so the first reply after a give-up
//! is stamped with the given-up request's send time (its data is no older than that). Choose
//! the horizon from the device's timing and the consumer's age budget: a lost request leaves
//! the consumer without a sample for about one horizon.
//!
//! A reply that the device abandoned half way (a first frame followed by the first frame of
//! the next reply; or a last frame without its first) still accounts for the unanswered
//! request (`incomplete`). Bias and clear-latch have no reply and are sent at once. A request
//! frame from another host on the bus (`foreign_requests`) would make the device answer out of
//! our count: one host per sensor.
//!
//! No allocation after [`NetftCanSession::new`]: the queues are preallocated and bounded.

use std::collections::VecDeque;

use protocol::netft::can::{CanAssembler, CanFrame, CanMessage, CanRequest, CanSample};
use serde::{Deserialize, Serialize};

/// The default horizon in reply timeouts.
pub const DEFAULT_HORIZON_TIMEOUTS: u64 = 4;
/// Frames waiting to be sent (one request at a time plus bias/latch).
const MAX_TRANSMIT: usize = 8;
/// Events not yet polled.
const MAX_EVENTS: usize = 8;

/// What happened to a request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CanEvent {
    /// A complete reply: the sample of request `request`.
    Sample {
        /// The session's number of the request it answers (1 for the first data request).
        request: u64,
        /// When that request was sent (ns, the session's clock): the sample's data is no
        /// older. The first reply after a give-up carries the given-up request's send time.
        requested_ns: u64,
        /// When its last frame arrived (ns, the session's clock).
        mono_ns: u64,
        /// It came after its request's reply timeout.
        late: bool,
        /// The sample.
        sample: CanSample,
    },
    /// The current request got no complete reply within the timeout (it stays unanswered until
    /// its reply comes or the horizon gives it up).
    Timeout {
        /// The session's number of the request.
        request: u64,
    },
}

/// Counters of a session.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanSessionStats {
    /// Request frames handed out to send.
    pub sent: u64,
    /// Frames received in the sensor's id range.
    pub received: u64,
    /// Frames in range that did not decode (skipped).
    pub malformed: u64,
    /// Data requests that got no reply within the reply timeout.
    pub timeouts: u64,
    /// Frames of late replies (replies after their request's timeout).
    pub late: u64,
    /// Late replies (delivered as samples of their request).
    pub late_replies: u64,
    /// Complete replies while no request was unanswered and none had been given up (dropped).
    pub unsolicited: u64,
    /// Replies abandoned half way by the device (their request accounted for).
    pub incomplete: u64,
    /// Requests given up past the horizon.
    pub expired: u64,
    /// Requests held back until the one before was answered or given up.
    pub held: u64,
    /// Request frames of another host seen on the bus.
    pub foreign_requests: u64,
    /// Samples delivered (on time and late).
    pub samples: u64,
    /// Time requests spent held back, in all (ns).
    pub held_ns: u64,
    /// Longest time from a data request to its complete reply (ns).
    pub max_answer_ns: u64,
    /// The largest gap between two consecutive samples, and what happened in it.
    pub max_gap: CanGap,
}

/// A gap between two consecutive samples: from the first one's request to the second one's
/// arrival, the most the age of the newest sample (counted from its request) reached before
/// the next came. With the counters' growth within it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanGap {
    /// Its length (ns).
    pub ns: u64,
    /// When the sample that ended it arrived (ns, the session's clock).
    pub end_ns: u64,
    /// Requests that timed out in it.
    pub timeouts: u64,
    /// Late replies in it.
    pub late_replies: u64,
    /// Requests given up in it.
    pub expired: u64,
    /// Requests held back in it.
    pub held: u64,
    /// Time held back in it (ns).
    pub held_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct Sent {
    request: u64,
    sent_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct Current {
    request: u64,
    kind: CanRequest,
    /// When it was asked for.
    asked_ns: u64,
    /// `None` while held back.
    deadline_ns: Option<u64>,
}

/// The driver's side of one Net F/T on CAN.
#[derive(Debug)]
pub struct NetftCanSession {
    base: u32,
    timeout_ns: u64,
    horizon_ns: u64,
    next_request: u64,
    /// The data request sent and not yet answered (at most one: see the module docs).
    unanswered: Option<Sent>,
    /// The last request given up, until a reply accounts for it.
    given_up: Option<Sent>,
    current: Option<Current>,
    assembler: CanAssembler,
    partial: bool,
    partial_frames: u64,
    transmit: VecDeque<CanFrame>,
    events: VecDeque<CanEvent>,
    stats: CanSessionStats,
    /// The last sample's `requested_ns` and the counters then (for [`CanSessionStats::max_gap`]).
    last_sample: Option<(u64, CanSessionStats)>,
}

impl NetftCanSession {
    /// A session for the sensor at base identifier `base`, created at `now_ns`: a data request
    /// times out after `timeout_ns`; the horizon is [`DEFAULT_HORIZON_TIMEOUTS`] timeouts.
    pub fn new(base: u32, timeout_ns: u64, now_ns: u64) -> Self {
        Self::with_horizon(
            base,
            timeout_ns,
            timeout_ns.saturating_mul(DEFAULT_HORIZON_TIMEOUTS),
            now_ns,
        )
    }

    /// [`Self::new`] with the horizon `horizon_ns` (at least the timeout).
    pub fn with_horizon(base: u32, timeout_ns: u64, horizon_ns: u64, _now_ns: u64) -> Self {
        Self {
            base,
            timeout_ns,
            horizon_ns: horizon_ns.max(timeout_ns),
            next_request: 1,
            unanswered: None,
            given_up: None,
            current: None,
            assembler: CanAssembler::new(),
            partial: false,
            partial_frames: 0,
            transmit: VecDeque::with_capacity(MAX_TRANSMIT),
            events: VecDeque::with_capacity(MAX_EVENTS),
            stats: CanSessionStats::default(),
            last_sample: None,
        }
    }

    /// The sensor's base identifier.
    pub fn base(&self) -> u32 {
        self.base
    }

    /// The reply timeout (ns).
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }

    /// The horizon (ns).
    pub fn horizon_ns(&self) -> u64 {
        self.horizon_ns
    }

    /// The counters.
    pub fn stats(&self) -> CanSessionStats {
        self.stats
    }

    /// Data requests sent and not answered nor given up (0 or 1).
    pub fn outstanding(&self) -> usize {
        usize::from(self.unanswered.is_some())
    }

    /// The number the next data request will get (= data requests made so far + 1).
    pub fn next_request(&self) -> u64 {
        self.next_request
    }

    /// Whether a data request is waiting for its reply within its timeout, or held back.
    pub fn busy(&self) -> bool {
        self.current.is_some()
    }

    /// Asks for `request` at `now_ns`; returns the number of the data request that will answer
    /// it. While a data request of the same kind is still waiting (within its timeout, or
    /// held back) the call joins it; otherwise a new request becomes the current one (one of
    /// another kind still waiting then times out), sent at once if no earlier one is
    /// unanswered, else held back. Bias and clear-latch are sent as they are and return `None`.
    pub fn request(&mut self, now_ns: u64, request: CanRequest) -> Option<u64> {
        self.expire(now_ns);
        if !matches!(request, CanRequest::ShortData | CanRequest::LongData) {
            self.push_transmit(request);
            return None;
        }
        if let Some(c) = self.current {
            if c.kind == request {
                return Some(c.request);
            }
            self.current = None;
            self.time_out(c.request);
        }
        let number = self.next_request;
        self.next_request += 1;
        self.current = Some(Current {
            request: number,
            kind: request,
            asked_ns: now_ns,
            deadline_ns: None,
        });
        if self.unanswered.is_none() {
            self.send_current(now_ns);
        } else {
            self.stats.held += 1;
        }
        Some(number)
    }

    /// The next frame to send; `None` when nothing is queued.
    pub fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.transmit.pop_front()
    }

    /// The next event, oldest first.
    pub fn poll_event(&mut self) -> Option<CanEvent> {
        self.events.pop_front()
    }

    /// When the session must be woken ([`Self::handle_timeout`]): the current request's
    /// deadline, or, while it is held back, when the unanswered one is given up (at once once
    /// that one is answered: a held request goes out from here, not from the reply's frame, so
    /// that replies already received are accounted for first).
    pub fn poll_timeout(&self) -> Option<u64> {
        let c = self.current?;
        match c.deadline_ns {
            Some(d) => Some(d),
            None => Some(
                self.unanswered
                    .map_or(0, |o| o.sent_ns.saturating_add(self.horizon_ns) + 1),
            ),
        }
    }

    /// Wakes the session at `now_ns`: gives up a request past the horizon, sends a held-back
    /// request once none is unanswered, times out the current request past its deadline.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        self.expire(now_ns);
        let Some(c) = self.current else {
            return;
        };
        match c.deadline_ns {
            None if self.unanswered.is_none() => self.send_current(now_ns),
            None => {}
            Some(d) if now_ns >= d => {
                self.current = None;
                self.time_out(c.request);
            }
            Some(_) => {}
        }
    }

    /// One frame received at `now_ns` (any id: those outside the sensor's range are ignored).
    pub fn handle_frame(&mut self, now_ns: u64, frame: &CanFrame) {
        let in_range = frame
            .id()
            .checked_sub(self.base)
            .is_some_and(|offset| offset <= 6);
        if !in_range {
            return;
        }
        self.stats.received += 1;
        let message = match CanMessage::decode(self.base, frame) {
            Ok(m) => m,
            Err(_) => {
                self.stats.malformed += 1;
                return;
            }
        };
        let (starts, ends) = match message {
            CanMessage::Request(_) => {
                self.stats.foreign_requests += 1;
                return;
            }
            CanMessage::Short1(_) => (true, false),
            CanMessage::Short2(_) => (false, true),
            CanMessage::Long(l) => (l.index == 0, l.index == 3),
        };
        if starts && self.partial {
            // The device abandoned the reply in progress (a new request aborts it).
            self.assembler = CanAssembler::new();
            self.abandoned(now_ns);
        }
        self.partial = !ends;
        self.partial_frames += 1;
        let sample = self.assembler.push(&message);
        if ends {
            match sample {
                Some(s) => self.complete(now_ns, s),
                None => self.abandoned(now_ns),
            }
        }
    }

    fn push_transmit(&mut self, request: CanRequest) {
        let Ok(frame) = CanMessage::Request(request).encode(self.base) else {
            return;
        };
        if self.transmit.len() < MAX_TRANSMIT {
            self.transmit.push_back(frame);
            self.stats.sent += 1;
        }
    }

    fn send_current(&mut self, now_ns: u64) {
        let Some(c) = self.current.as_mut() else {
            return;
        };
        if c.deadline_ns.is_none() {
            self.stats.held_ns += now_ns.saturating_sub(c.asked_ns);
        }
        c.deadline_ns = Some(now_ns.saturating_add(self.timeout_ns));
        let (request, kind) = (c.request, c.kind);
        self.unanswered = Some(Sent {
            request,
            sent_ns: now_ns,
        });
        self.push_transmit(kind);
    }

    fn time_out(&mut self, request: u64) {
        self.stats.timeouts += 1;
        if self.events.len() < MAX_EVENTS {
            self.events.push_back(CanEvent::Timeout { request });
        }
    }

    /// Gives up the unanswered request once it is older than the horizon (the current one's
    /// deadline reports it first).
    fn expire(&mut self, now_ns: u64) {
        if let Some(o) = self.unanswered
            && now_ns.saturating_sub(o.sent_ns) > self.horizon_ns
        {
            self.unanswered = None;
            self.given_up = Some(o);
            self.stats.expired += 1;
        }
    }

    /// The request a complete (or abandoned) reply at `now_ns` accounts for, and the send time
    /// its data is no older than: the unanswered request, or the given-up one when none is.
    fn account(&mut self, now_ns: u64) -> Option<(Sent, u64)> {
        self.expire(now_ns);
        let given_up = self.given_up.take();
        let answered = self.unanswered.take().or(given_up)?;
        let requested_ns = given_up.map_or(answered.sent_ns, |g| g.sent_ns.min(answered.sent_ns));
        Some((answered, requested_ns))
    }

    fn abandoned(&mut self, now_ns: u64) {
        self.stats.incomplete += 1;
        self.partial_frames = 0;
        let _ = self.account(now_ns);
    }

    fn complete(&mut self, now_ns: u64, sample: CanSample) {
        let frames = std::mem::take(&mut self.partial_frames);
        let Some((answered, requested_ns)) = self.account(now_ns) else {
            self.stats.unsolicited += 1;
            return;
        };
        self.stats.max_answer_ns = self
            .stats
            .max_answer_ns
            .max(now_ns.saturating_sub(answered.sent_ns));
        let on_time = self
            .current
            .is_some_and(|c| c.request == answered.request && c.deadline_ns.is_some());
        if on_time {
            self.current = None;
        } else {
            self.stats.late_replies += 1;
            self.stats.late += frames;
        }
        self.stats.samples += 1;
        self.note_gap(now_ns, requested_ns);
        if self.events.len() < MAX_EVENTS {
            self.events.push_back(CanEvent::Sample {
                request: answered.request,
                requested_ns,
                mono_ns: now_ns,
                late: !on_time,
                sample,
            });
        }
    }

    /// Updates [`CanSessionStats::max_gap`] for a sample arriving at `now_ns`.
    fn note_gap(&mut self, now_ns: u64, requested_ns: u64) {
        if let Some((last, then)) = self.last_sample {
            let ns = now_ns.saturating_sub(last);
            if ns > self.stats.max_gap.ns {
                let s = &self.stats;
                self.stats.max_gap = CanGap {
                    ns,
                    end_ns: now_ns,
                    timeouts: s.timeouts - then.timeouts,
                    late_replies: s.late_replies - then.late_replies,
                    expired: s.expired - then.expired,
                    held: s.held - then.held,
                    held_ns: s.held_ns - then.held_ns,
                };
            }
        }
        self.last_sample = Some((requested_ns, self.stats));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::netft::can::ShortData;

    const MS: u64 = 1_000_000;
    const BASE: u32 = 0x20;

    fn reply(n: i16) -> [CanFrame; 2] {
        ShortData {
            counts: [n, 0, 0, 0, 0, 0],
            status: 0,
            sample: n as u16,
        }
        .to_messages()
        .map(|m| m.encode(BASE).unwrap())
    }

    fn sent(s: &mut NetftCanSession) -> usize {
        std::iter::from_fn(|| s.poll_transmit()).count()
    }

    fn feed(s: &mut NetftCanSession, now: u64, n: i16) {
        for f in reply(n) {
            s.handle_frame(now, &f);
        }
    }

    /// (request, requested_ns, late, Fx) of a sample event.
    fn sample(e: Option<CanEvent>) -> (u64, u64, bool, i16) {
        match e {
            Some(CanEvent::Sample {
                request,
                requested_ns,
                late,
                sample: CanSample::Short(d),
                ..
            }) => (request, requested_ns, late, d.counts[0]),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_reply_after_its_timeout_is_its_requests_late_sample() {
        let mut s = NetftCanSession::new(BASE, 5 * MS, 0);
        assert_eq!(s.request(0, CanRequest::ShortData), Some(1));
        assert_eq!(s.poll_transmit().unwrap().data(), [0x02]);
        assert_eq!(s.poll_timeout(), Some(5 * MS));
        s.handle_timeout(5 * MS);
        assert_eq!(s.poll_event(), Some(CanEvent::Timeout { request: 1 }));
        // Request 1 is still unanswered: 2 is held back, nothing goes on the bus.
        assert_eq!(s.request(6 * MS, CanRequest::ShortData), Some(2));
        assert_eq!(s.poll_transmit(), None);
        assert_eq!(s.poll_timeout(), Some(20 * MS + 1));
        feed(&mut s, 7 * MS, 1);
        assert_eq!(sample(s.poll_event()), (1, 0, true, 1));
        // Then 2 goes out (at the next wake-up, due at once) and its reply is on time.
        assert_eq!(s.poll_transmit(), None);
        assert_eq!(s.poll_timeout(), Some(0));
        s.handle_timeout(7 * MS);
        assert_eq!(s.poll_transmit().unwrap().data(), [0x02]);
        assert_eq!(s.request(7 * MS, CanRequest::ShortData), Some(2), "joins");
        feed(&mut s, 7 * MS + 300_000, 2);
        assert_eq!(sample(s.poll_event()), (2, 7 * MS, false, 2));
        let st = s.stats();
        assert_eq!(
            (st.timeouts, st.late, st.late_replies, st.held, st.samples),
            (1, 2, 1, 1, 2)
        );
        assert_eq!((st.held_ns, st.max_answer_ns), (MS, 7 * MS));
        // From request 1 (the first sample's data) to the second sample's arrival.
        assert_eq!(st.max_gap.ns, 7 * MS + 300_000);
        assert_eq!(s.outstanding(), 0);
    }

    #[test]
    fn a_request_older_than_the_horizon_is_given_up_and_the_next_reply_stamped_at_it() {
        let mut s = NetftCanSession::with_horizon(BASE, 5 * MS, 10 * MS, 0);
        s.request(0, CanRequest::ShortData);
        s.handle_timeout(5 * MS);
        assert_eq!(s.poll_event(), Some(CanEvent::Timeout { request: 1 }));
        s.request(11 * MS, CanRequest::ShortData);
        assert_eq!(s.stats().expired, 1);
        assert_eq!(sent(&mut s), 2, "1, then 2 at once");
        // The reply may be 1's (later than the horizon) or 2's: stamped at 1's send.
        feed(&mut s, 11 * MS + 300_000, 2);
        assert_eq!(sample(s.poll_event()), (2, 0, false, 2));
        s.request(12 * MS, CanRequest::ShortData);
        feed(&mut s, 12 * MS + 300_000, 3);
        assert_eq!(sample(s.poll_event()), (3, 12 * MS, false, 3));
    }

    #[test]
    fn a_late_reply_after_the_give_up_is_still_the_given_up_requests() {
        let mut s = NetftCanSession::with_horizon(BASE, 5 * MS, 10 * MS, 0);
        s.request(0, CanRequest::ShortData);
        s.handle_timeout(5 * MS);
        s.handle_timeout(11 * MS);
        assert_eq!(s.outstanding(), 0);
        feed(&mut s, 12 * MS, 1);
        let _ = s.poll_event();
        assert_eq!(sample(s.poll_event()), (1, 0, true, 1));
        // Nothing is owed any more: a further reply is unsolicited.
        feed(&mut s, 13 * MS, 9);
        assert_eq!(s.poll_event(), None);
        assert_eq!((s.stats().expired, s.stats().unsolicited), (1, 1));
    }

    #[test]
    fn a_reply_without_its_first_frame_accounts_for_its_request() {
        let mut s = NetftCanSession::new(BASE, 5 * MS, 0);
        s.request(0, CanRequest::ShortData);
        s.handle_frame(MS, &reply(1)[1]);
        assert_eq!(s.stats().incomplete, 1);
        s.handle_timeout(5 * MS);
        assert_eq!(s.poll_event(), Some(CanEvent::Timeout { request: 1 }));
        s.request(6 * MS, CanRequest::ShortData);
        assert_eq!(sent(&mut s), 2, "1, then 2 at once");
        feed(&mut s, 6 * MS + 300_000, 2);
        assert_eq!(sample(s.poll_event()), (2, 6 * MS, false, 2));
    }

    #[test]
    fn a_lost_request_costs_one_horizon() {
        // Request 1 is never answered; every later one is answered at once. 2 is held back
        // until 1 is given up, then answered: its sample is stamped at 1's send time (the
        // reply could have been 1's), 3's at its own.
        let timeout = 5 * MS;
        let horizon = 20 * MS;
        let mut s = NetftCanSession::with_horizon(BASE, timeout, horizon, 0);
        let mut t = 0;
        let mut frames_seen = 0i16;
        let mut samples = Vec::new();
        while samples.len() < 3 {
            s.request(t, CanRequest::ShortData).unwrap();
            loop {
                while s.poll_transmit().is_some() {
                    frames_seen += 1;
                    if frames_seen != 1 {
                        feed(&mut s, t + 300_000, frames_seen);
                    }
                }
                let mut done = false;
                while let Some(e) = s.poll_event() {
                    done = true;
                    if matches!(e, CanEvent::Sample { .. }) {
                        samples.push((t, sample(Some(e))));
                    }
                }
                if done {
                    break;
                }
                t = s.poll_timeout().unwrap().max(t);
                s.handle_timeout(t);
            }
            t += MS;
        }
        assert_eq!(samples[0], (horizon + 1, (2, 0, false, 2)));
        assert_eq!(samples[1].1, (3, horizon + 1 + MS, false, 3));
        let st = s.stats();
        assert_eq!((st.timeouts, st.expired, st.held), (1, 1, 1));
        // The age counted from the requests peaks just before 3's sample: from 1's send (2's
        // stamp) over the horizon, the next poll and 3's answer.
        assert_eq!(st.max_gap.ns, horizon + 1 + MS + 300_000);
    }
}
