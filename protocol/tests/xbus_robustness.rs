//! Robustness: replay the fuzz corpus, then 10^6 mutated or random inputs per decoder and for
//! the framer (deterministic PRNG), with no panic and bounded allocations; plus explicit
//! checks that malformed inputs give the specific error variant.

mod common;
use common::Rng;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use protocol::xbus::*;

/// Records the largest single allocation made by the current thread while tracking is on, to
/// prove no decoder sizes a buffer from a length field it has not checked against the input.
struct MaxAlloc;

thread_local! {
    static TRACKING: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn record(size: usize) {
    let _ = TRACKING.try_with(|t| {
        if t.get() {
            let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
        }
    });
}

unsafe impl GlobalAlloc for MaxAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: MaxAlloc = MaxAlloc;

/// Inputs are at most this long, so no allocation should exceed a small multiple of it.
const MAX_INPUT: usize = 2048;
const ALLOC_BOUND: usize = 256 * 1024;
const ITERATIONS: usize = 1_000_000;

fn corpus(target: &str) -> Vec<Vec<u8>> {
    let seeds = common::corpus(target);
    assert!(seeds.len() >= 5, "corpus {target} too small");
    seeds
}

/// One mutated input: a corpus seed with a few edits, or fresh random bytes.
fn mutate(rng: &mut Rng, seeds: &[Vec<u8>], buf: &mut Vec<u8>) {
    buf.clear();
    if rng.below(8) == 0 {
        let n = rng.below(96);
        buf.extend((0..n).map(|_| rng.byte()));
        if rng.below(2) == 0 {
            buf.insert(0, 0xFA);
        }
        return;
    }
    buf.extend_from_slice(&seeds[rng.below(seeds.len())]);
    for _ in 0..1 + rng.below(4) {
        let len = buf.len();
        match rng.below(9) {
            0 if len > 0 => {
                let i = rng.below(len);
                buf[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                buf[i] = rng.byte();
            }
            2 => {
                let i = rng.below(len + 1);
                buf.insert(i, rng.byte());
            }
            3 if len > 0 => {
                buf.remove(rng.below(len));
            }
            4 => buf.truncate(rng.below(len + 1)),
            5 if len > 0 => {
                // Interesting values at a random position (length bytes, escape, preamble).
                let i = rng.below(len);
                buf[i] = [0x00, 0xFF, 0xFE, 0xFA, 0x7F, 0x80, 0x2E, 0x01][rng.below(8)];
            }
            6 if len > 1 => {
                let a = rng.below(len);
                let b = a + rng.below(len - a);
                let chunk = buf[a..b].to_vec();
                let at = rng.below(buf.len() + 1);
                buf.splice(at..at, chunk);
            }
            7 => {
                let other = &seeds[rng.below(seeds.len())];
                buf.extend_from_slice(other);
            }
            _ => {}
        }
    }
    buf.truncate(MAX_INPUT);
}

fn hammer(target: &str, seed: u64, f: fn(&[u8])) {
    let seeds = corpus(target);
    for s in &seeds {
        f(s);
    }
    let mut rng = Rng(seed);
    let mut buf = Vec::with_capacity(4 * MAX_INPUT);
    for _ in 0..ITERATIONS {
        mutate(&mut rng, &seeds, &mut buf);
        TRACKING.with(|t| t.set(true));
        f(&buf);
        TRACKING.with(|t| t.set(false));
    }
    let largest = LARGEST.with(|l| l.get());
    assert!(
        largest <= ALLOC_BOUND,
        "{target}: largest allocation {largest} B"
    );
}

#[test]
fn framer_survives_corpus_and_mutations() {
    hammer("xbus_framer", 0x1234_5678_9ABC_DEF1, fuzz::framer);
}

#[test]
fn mtdata2_survives_corpus_and_mutations() {
    hammer("xbus_mtdata2", 0x0BAD_C0DE_F00D_0001, fuzz::mtdata2);
}

#[test]
fn awinda_survives_corpus_and_mutations() {
    hammer("xbus_awinda", 0x5EED_0000_AAAA_5555, fuzz::awinda);
}

#[test]
fn corpus_seeds_decode_cleanly() {
    // Every framer seed that is a well-formed stream yields at least one frame.
    for s in corpus("xbus_framer") {
        let mut f = Framer::new();
        let mut n = 0;
        f.push_all(&s, |_| n += 1);
        assert!(n >= 1);
    }
    for s in corpus("xbus_mtdata2") {
        let r = MtData2::decode(&s);
        assert!(r.is_ok(), "{r:?}");
    }
}

#[test]
fn truncated_inputs_give_truncated_errors() {
    let full = Frame::master(MessageId::SetBaudrate, vec![0x02])
        .to_bytes()
        .unwrap();
    for cut in 1..full.len() {
        assert!(
            matches!(Frame::decode(&full[..cut]), Err(Error::Truncated { .. })),
            "cut {cut}"
        );
    }
    let ext = [0xFA, 0xFF, 0x0D, 0xFF, 0x01];
    assert_eq!(
        Frame::decode(&ext),
        Err(Error::Truncated { needed: 7, have: 5 })
    );
    let ext = [0xFA, 0xFF, 0x0D, 0xFF, 0x01, 0x02];
    assert_eq!(
        Frame::decode(&ext),
        Err(Error::Truncated {
            needed: 7 + 258,
            have: 6
        })
    );
    assert!(matches!(
        awinda::AwindaSnapshot::decode(&[0; 45]),
        Err(Error::PayloadLength { got: 45, .. })
    ));
    assert_eq!(
        MtData2::decode(&[0xC8, 0x10, 0x2E, 0x00]),
        Err(Error::ItemTruncated {
            xdi: 0xC810,
            declared: 46,
            available: 1
        })
    );
}

#[test]
fn oversized_inputs_give_oversize_errors() {
    let mut out = vec![0u8; 70_000];
    assert_eq!(
        encode_frame(0xFF, 0x36, &vec![0; 65_536], &mut out),
        Err(Error::PayloadTooLong {
            len: 65_536,
            max: 65_535
        })
    );
    assert!(matches!(
        awinda::AwindaSnapshot::decode(&[0; 47]),
        Err(Error::PayloadLength { got: 47, .. })
    ));
    assert!(matches!(
        Payload::decode(MessageId::ProductCode, &[b'X'; 30]),
        Err(Error::PayloadLength { got: 30, .. })
    ));
    assert!(matches!(
        Payload::decode(MessageId::DeviceId, &[0; 5]),
        Err(Error::PayloadLength { got: 5, .. })
    ));
    let mut f = Framer::new();
    f.push(&[0xFA, 0xFF, 0x36, 0xFF, 0xFF, 0xFF]);
    assert!(f.pop().is_none());
    assert_eq!(f.stats().oversized, 1);
}

#[test]
fn bad_checksum_inputs_give_checksum_errors() {
    let mut bytes = Frame::master(MessageId::SetPeriod, vec![0x04, 0x80])
        .to_bytes()
        .unwrap();
    for i in 1..bytes.len() {
        let mut b = bytes.clone();
        b[i] ^= 0x01;
        let r = Frame::decode(&b);
        // A flip in the length byte changes the frame's extent, otherwise the checksum fails.
        if i == 3 {
            assert!(matches!(
                r,
                Err(Error::Truncated { .. }
                    | Error::TrailingBytes { .. }
                    | Error::BadChecksum { .. })
            ));
        } else {
            assert!(
                matches!(r, Err(Error::BadChecksum { .. })),
                "byte {i}: {r:?}"
            );
        }
    }
    let last = bytes.len() - 1;
    bytes[last] = bytes[last].wrapping_add(3);
    assert_eq!(Frame::decode(&bytes), Err(Error::BadChecksum { sum: 3 }));
}

#[test]
fn out_of_range_enums_and_non_finite_values_are_typed() {
    assert!(matches!(
        Payload::decode(MessageId::SetBaudrate, &[0x42]),
        Err(Error::InvalidValue { value: 0x42, .. })
    ));
    assert!(matches!(
        Payload::decode(MessageId::EnableMaster, &[0, 5]),
        Err(Error::InvalidValue { value: 5, .. })
    ));
    assert!(matches!(
        Payload::decode(MessageId::SetWirelessConfig, &[2, 0, 0, 0, 0, 0]),
        Err(Error::InvalidValue { value: 2, .. })
    ));
    let inf = [0x80, 0x23, 0x18, 0x7F, 0xF0, 0, 0, 0, 0, 0, 0];
    let mut p = inf.to_vec();
    p.extend([0u8; 16]);
    assert_eq!(MtData2::decode(&p), Err(Error::NonFinite { xdi: 0x8023 }));
}

#[test]
fn valid_frames_with_random_payloads_for_every_message_id() {
    // Checksums are right, so every frame reaches the typed payload decoders, whose
    // encode → decode round trip fuzz::framer checks.
    let mut rng = Rng(0xC0FF_EE00_1234_4321);
    let mut out = vec![0u8; 4096];
    for i in 0..300_000 {
        let mid = (i % 256) as u8;
        let len = match rng.below(4) {
            0 => rng.below(3),
            1 => [1usize, 2, 4, 6, 7, 8, 11, 17, 46, 53, 147, 161][rng.below(12)],
            _ => rng.below(200),
        };
        let mut payload: Vec<u8> = (0..len).map(|_| rng.byte()).collect();
        if mid == 0x36 && len >= 3 && rng.below(2) == 0 {
            // Make the first item's size consistent so MTData2 decodes further.
            payload[2] = (len - 3) as u8;
        }
        let n = encode_frame(rng.byte(), mid, &payload, &mut out).unwrap();
        fuzz::framer(&out[..n]);
    }
}
