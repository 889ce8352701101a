//! The bridge's side of the Net F/T CAN interface, sans-IO: it numbers the data requests,
//! remembers which are outstanding, assembles reply frames and decides which request each
//! complete reply answers. Fed `(frame, now)` and request calls; polled for the frames to send,
//! for events (a sample for the current request, a timeout) and for its next timeout. The tokio
//! [`super::NetftCanDriver`] and the lock-step tests drive the same session.
//!
//! # Which request a reply answers
//!
//! Replies carry no request number (the 16-bit sample number is the device's own counter). A
//! device answers in order, so a complete reply answers the **oldest** outstanding request. The
//! session keeps a bounded FIFO of the data requests sent and not yet answered (each with its
//! send time) and pops the oldest for every complete reply: if that is the current request the
//! reply becomes a [`CanEvent::Sample`]; otherwise (a request that already timed out) the
//! reply is stale, counted and dropped. A timed-out request stays outstanding, because its
//! reply may still come.
//!
//! # The horizon
//!
//! A request outstanding for longer than the **horizon** (default
//! [`DEFAULT_HORIZON_TIMEOUTS`] reply timeouts) is taken as lost and dropped from the FIFO
//! (`expired`): the session assumes that the device answers every request it answers at all
//! within the horizon. A reply later than that would be attributed to a younger request.
//!
//! Two rules keep a lost request (never answered) from shifting every later reply onto the
//! request before it, which would make the session drop fresh replies as stale for good:
//!
//! - A reply that the device abandoned half way (a first frame followed by the first frame of
//!   the next reply, as a device does when a new request aborts the reply in flight; or a last
//!   frame without its first) still answers the oldest request: that entry is popped
//!   (`incomplete`) and the FIFO stays aligned.
//! - Resync: when the FIFO has not been empty for a whole horizon (every reply in that time
//!   was taken as stale, or none came), the next request is held back until every outstanding
//!   request has been answered or has expired (at most one more horizon); then it is sent with
//!   the FIFO empty and the session is in step again (`resyncs`). Within the assumption (in
//!   order, within the horizon) this never attributes a reply to the wrong request.
//!
//! Bias and clear-latch have no reply and are not outstanding. A request frame from another
//! host on the bus (`foreign_requests`) would make the device answer out of our count: one
//! host per sensor.
//!
//! No allocation after [`NetftCanSession::new`]: the queues are preallocated and bounded.

use std::collections::VecDeque;

use protocol::netft::can::{CanAssembler, CanFrame, CanMessage, CanRequest, CanSample};
use serde::{Deserialize, Serialize};

/// Most data requests outstanding at once; a further one drops the oldest (`expired`).
pub const MAX_OUTSTANDING: usize = 32;
/// The default horizon in reply timeouts.
pub const DEFAULT_HORIZON_TIMEOUTS: u64 = 4;
/// Frames waiting to be sent (one request at a time plus bias/latch).
const MAX_TRANSMIT: usize = 8;
/// Events not yet polled.
const MAX_EVENTS: usize = 8;

/// What happened to a request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CanEvent {
    /// The reply to the current request, complete.
    Sample {
        /// The session's number of the request (1 for the first data request).
        request: u64,
        /// When its last frame arrived (ns, the session's clock).
        mono_ns: u64,
        /// The sample.
        sample: CanSample,
    },
    /// The current request got no complete reply within the timeout.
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
    /// Data requests that timed out.
    pub timeouts: u64,
    /// Frames of stale replies (replies to requests that had timed out), dropped.
    pub stale: u64,
    /// Stale replies (complete replies to requests that had timed out).
    pub stale_replies: u64,
    /// Complete replies while no request was outstanding (dropped).
    pub unsolicited: u64,
    /// Replies abandoned half way by the device (their request popped).
    pub incomplete: u64,
    /// Outstanding requests dropped past the horizon (or because the FIFO was full).
    pub expired: u64,
    /// Requests held back until the FIFO emptied (see the module docs).
    pub resyncs: u64,
    /// Request frames of another host seen on the bus.
    pub foreign_requests: u64,
    /// Samples delivered for the current request.
    pub samples: u64,
}

#[derive(Debug, Clone, Copy)]
struct Outstanding {
    request: u64,
    sent_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct Current {
    request: u64,
    kind: CanRequest,
    /// `None` while held back for a resync.
    deadline_ns: Option<u64>,
}

/// The driver's side of one Net F/T on CAN.
#[derive(Debug)]
pub struct NetftCanSession {
    base: u32,
    timeout_ns: u64,
    horizon_ns: u64,
    next_request: u64,
    outstanding: VecDeque<Outstanding>,
    current: Option<Current>,
    /// Last time the FIFO was empty (the session was in step with the device).
    in_step_ns: u64,
    assembler: CanAssembler,
    partial: bool,
    partial_frames: u64,
    transmit: VecDeque<CanFrame>,
    events: VecDeque<CanEvent>,
    stats: CanSessionStats,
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
    pub fn with_horizon(base: u32, timeout_ns: u64, horizon_ns: u64, now_ns: u64) -> Self {
        Self {
            base,
            timeout_ns,
            horizon_ns: horizon_ns.max(timeout_ns),
            next_request: 1,
            outstanding: VecDeque::with_capacity(MAX_OUTSTANDING),
            current: None,
            in_step_ns: now_ns,
            assembler: CanAssembler::new(),
            partial: false,
            partial_frames: 0,
            transmit: VecDeque::with_capacity(MAX_TRANSMIT),
            events: VecDeque::with_capacity(MAX_EVENTS),
            stats: CanSessionStats::default(),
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

    /// Data requests outstanding (sent, not answered, not expired), the current one included.
    pub fn outstanding(&self) -> usize {
        self.outstanding.len()
    }

    /// The number the next data request will get (= data requests made so far + 1).
    pub fn next_request(&self) -> u64 {
        self.next_request
    }

    /// Whether a data request is waiting for its reply (or held back for a resync).
    pub fn busy(&self) -> bool {
        self.current.is_some()
    }

    /// Asks for `request` at `now_ns`. A data request (short or long data) becomes the current
    /// one, replacing a current request still waiting (which then times out); its number is
    /// returned. Bias and clear-latch are sent as they are and return `None`.
    pub fn request(&mut self, now_ns: u64, request: CanRequest) -> Option<u64> {
        self.expire(now_ns);
        if !matches!(request, CanRequest::ShortData | CanRequest::LongData) {
            self.push_transmit(request);
            return None;
        }
        if let Some(c) = self.current.take() {
            self.time_out(c.request);
        }
        let number = self.next_request;
        self.next_request += 1;
        let held = !self.outstanding.is_empty()
            && now_ns.saturating_sub(self.in_step_ns) >= self.horizon_ns;
        self.current = Some(Current {
            request: number,
            kind: request,
            deadline_ns: None,
        });
        if held {
            self.stats.resyncs += 1;
        } else {
            self.send_current(now_ns);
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
    /// deadline, or, while a request is held back, when the oldest outstanding one expires.
    pub fn poll_timeout(&self) -> Option<u64> {
        let c = self.current?;
        match c.deadline_ns {
            Some(d) => Some(d),
            None => Some(
                self.outstanding
                    .front()
                    .map_or(0, |o| o.sent_ns.saturating_add(self.horizon_ns) + 1),
            ),
        }
    }

    /// Wakes the session at `now_ns`: expires old requests, sends a held-back request once the
    /// FIFO is empty, times out the current request past its deadline.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        self.expire(now_ns);
        let Some(c) = self.current else {
            return;
        };
        match c.deadline_ns {
            None if self.outstanding.is_empty() => self.send_current(now_ns),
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
        c.deadline_ns = Some(now_ns.saturating_add(self.timeout_ns));
        let (request, kind) = (c.request, c.kind);
        if self.outstanding.len() >= MAX_OUTSTANDING {
            self.outstanding.pop_front();
            self.stats.expired += 1;
        }
        if self.outstanding.is_empty() {
            self.in_step_ns = now_ns;
        }
        self.outstanding.push_back(Outstanding {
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

    /// Drops outstanding requests older than the horizon (the current one's reply is then
    /// lost too; its own deadline reports it).
    fn expire(&mut self, now_ns: u64) {
        while let Some(o) = self.outstanding.front() {
            if now_ns.saturating_sub(o.sent_ns) <= self.horizon_ns {
                break;
            }
            self.outstanding.pop_front();
            self.stats.expired += 1;
            if self.outstanding.is_empty() {
                self.in_step_ns = now_ns;
            }
        }
    }

    /// Pops the oldest outstanding request as answered at `now_ns`.
    fn pop_oldest(&mut self, now_ns: u64) -> Option<Outstanding> {
        self.expire(now_ns);
        let o = self.outstanding.pop_front()?;
        if self.outstanding.is_empty() {
            self.in_step_ns = now_ns;
        }
        Some(o)
    }

    fn abandoned(&mut self, now_ns: u64) {
        self.stats.incomplete += 1;
        self.partial_frames = 0;
        if let Some(o) = self.pop_oldest(now_ns) {
            self.check_held(now_ns, o);
        }
    }

    fn complete(&mut self, now_ns: u64, sample: CanSample) {
        let frames = std::mem::take(&mut self.partial_frames);
        let Some(answered) = self.pop_oldest(now_ns) else {
            self.stats.unsolicited += 1;
            self.stats.stale += frames;
            return;
        };
        match self.current {
            Some(c) if c.request == answered.request && c.deadline_ns.is_some() => {
                self.current = None;
                self.stats.samples += 1;
                if self.events.len() < MAX_EVENTS {
                    self.events.push_back(CanEvent::Sample {
                        request: c.request,
                        mono_ns: now_ns,
                        sample,
                    });
                }
            }
            _ => {
                self.stats.stale_replies += 1;
                self.stats.stale += frames;
                self.check_held(now_ns, answered);
            }
        }
    }

    /// A held-back request goes out once the FIFO is empty.
    fn check_held(&mut self, now_ns: u64, _answered: Outstanding) {
        if self
            .current
            .is_some_and(|c| c.deadline_ns.is_none() && self.outstanding.is_empty())
        {
            self.send_current(now_ns);
        }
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

    fn feed(s: &mut NetftCanSession, now: u64, n: i16) {
        for f in reply(n) {
            s.handle_frame(now, &f);
        }
    }

    fn fx(e: CanEvent) -> (u64, i16) {
        match e {
            CanEvent::Sample {
                request,
                sample: CanSample::Short(d),
                ..
            } => (request, d.counts[0]),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_reply_after_its_timeout_is_stale_and_the_next_one_fresh() {
        let mut s = NetftCanSession::new(BASE, 5 * MS, 0);
        assert_eq!(s.request(0, CanRequest::ShortData), Some(1));
        assert_eq!(s.poll_transmit().unwrap().data(), [0x02]);
        assert_eq!(s.poll_timeout(), Some(5 * MS));
        s.handle_timeout(5 * MS);
        assert_eq!(s.poll_event(), Some(CanEvent::Timeout { request: 1 }));
        assert_eq!(s.request(6 * MS, CanRequest::ShortData), Some(2));
        feed(&mut s, 7 * MS, 1);
        assert_eq!(s.poll_event(), None);
        feed(&mut s, 7 * MS, 2);
        assert_eq!(fx(s.poll_event().unwrap()), (2, 2));
        let st = s.stats();
        assert_eq!(
            (st.timeouts, st.stale, st.stale_replies, st.samples),
            (1, 2, 1, 1)
        );
        assert_eq!(s.outstanding(), 0);
    }

    #[test]
    fn a_request_older_than_the_horizon_no_longer_takes_a_reply() {
        let mut s = NetftCanSession::with_horizon(BASE, 5 * MS, 10 * MS, 0);
        s.request(0, CanRequest::ShortData);
        s.handle_timeout(5 * MS);
        s.request(11 * MS, CanRequest::ShortData);
        feed(&mut s, 11 * MS + 300_000, 2);
        assert_eq!(s.poll_event(), Some(CanEvent::Timeout { request: 1 }));
        assert_eq!(fx(s.poll_event().unwrap()), (2, 2));
        assert_eq!(s.stats().expired, 1);
    }

    #[test]
    fn an_aborted_reply_keeps_the_fifo_aligned() {
        let mut s = NetftCanSession::new(BASE, 5 * MS, 0);
        s.request(0, CanRequest::ShortData);
        s.handle_frame(MS, &reply(1)[0]);
        s.handle_timeout(5 * MS);
        s.request(5 * MS, CanRequest::ShortData);
        feed(&mut s, 6 * MS, 2);
        let _ = s.poll_event();
        assert_eq!(fx(s.poll_event().unwrap()), (2, 2));
        assert_eq!(s.stats().incomplete, 1);
    }

    #[test]
    fn a_lost_request_costs_at_most_two_horizons() {
        // Request 1 is never answered; every later one is answered at once. The reply to 2 is
        // taken for 1's, and so on, until the FIFO has not been empty for a horizon: then a
        // request waits for the FIFO to empty and the session is in step again.
        let timeout = 5 * MS;
        let mut s = NetftCanSession::with_horizon(BASE, timeout, 20 * MS, 0);
        let mut t = 0;
        let mut fresh_at = None;
        let mut frames_seen = 0i16;
        for _ in 0..40 {
            s.request(t, CanRequest::ShortData).unwrap();
            loop {
                while s.poll_transmit().is_some() {
                    frames_seen += 1;
                    if frames_seen != 1 {
                        feed(&mut s, t + 300_000, frames_seen);
                    }
                }
                if let Some(e) = s.poll_event() {
                    if let CanEvent::Sample { request, .. } = e {
                        assert_eq!(fx(e), (request, request as i16));
                        fresh_at.get_or_insert(t);
                    }
                    break;
                }
                t = s.poll_timeout().unwrap().max(t);
                s.handle_timeout(t);
            }
            t += MS;
        }
        let fresh_at = fresh_at.expect("in step again");
        assert!(fresh_at <= 2 * 20 * MS + timeout, "{fresh_at}");
        assert!(s.stats().resyncs >= 1);
    }
}
