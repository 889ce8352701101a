//! Robustness: replay the fuzz corpus, then 10^6 random and mutated datagrams (deterministic
//! PRNG) through the fuzz entry point, which panics on any failure; and the specific errors of
//! truncated, oversized and bad-value input.

mod common;
use common::{Rng, corpus};

use protocol::sawyer::{SawyerError, decode_datagram, fuzz};

#[test]
fn every_corpus_seed_is_a_valid_datagram() {
    let seeds = corpus("sawyer");
    assert_eq!(seeds.len(), 13);
    for s in &seeds {
        assert!(decode_datagram(s).is_ok(), "{}", hex::encode(s));
        fuzz::datagram(s);
    }
}

#[test]
fn survives_a_million_mutations() {
    let seeds = corpus("sawyer");
    let mut rng = Rng(0x5a3e_7e12);
    let mut buf: Vec<u8> = Vec::with_capacity(2048);
    let mut accepted = 0usize;
    for _ in 0..1_000_000 {
        buf.clear();
        if rng.below(4) == 0 {
            let len = rng.below(300);
            buf.extend((0..len).map(|_| rng.next() as u8));
        } else {
            buf.extend_from_slice(&seeds[rng.below(seeds.len())]);
            for _ in 0..=rng.below(3) {
                match rng.below(5) {
                    0 if !buf.is_empty() => {
                        let i = rng.below(buf.len());
                        buf[i] ^= 1 << rng.below(8);
                    }
                    1 if !buf.is_empty() => {
                        let i = rng.below(buf.len());
                        buf[i] = rng.next() as u8;
                    }
                    2 => {
                        let i = rng.below(buf.len() + 1);
                        buf.insert(i, rng.next() as u8);
                    }
                    3 => {
                        let n = rng.below(buf.len() + 1);
                        buf.truncate(n);
                    }
                    _ => {
                        // Splice a tail from another seed (protobuf concatenation merges).
                        let other = &seeds[rng.below(seeds.len())];
                        let from = rng.below(other.len());
                        buf.extend_from_slice(&other[from..]);
                    }
                }
            }
        }
        if decode_datagram(&buf).is_ok() {
            accepted += 1;
        }
        fuzz::datagram(&buf);
    }
    // The mutator must reach the success path often enough to exercise the round trip.
    assert!(
        accepted > 10_000,
        "only {accepted} mutated datagrams decoded"
    );
}

#[test]
fn truncation_oversize_and_bad_values() {
    for seed in corpus("sawyer") {
        for n in 0..seed.len() {
            // No prefix panics; each is either a typed error or (rarely) a valid datagram.
            let _ = decode_datagram(&seed[..n]);
        }
    }
    let big = vec![0u8; 100_000];
    assert_eq!(
        decode_datagram(&big),
        Err(SawyerError::Oversized {
            max: 1472,
            actual: 100_000
        })
    );
    // A length prefix far beyond the input is a protobuf error, not an allocation.
    assert!(matches!(
        decode_datagram(&[0x52, 0xff, 0xff, 0xff, 0xff, 0x0f]),
        Err(SawyerError::Protobuf(_))
    ));
    // Mode 5 in an otherwise valid velocity command (byte 10: the value after key 0x08 inside the body).
    let mut bytes =
        hex::decode("08ac021202100152160802120872696768745f6a302208000000000000e03f").unwrap();
    bytes[10] = 5;
    assert_eq!(decode_datagram(&bytes), Err(SawyerError::UnknownMode(5)));
    // Velocity NaN.
    let mut bytes =
        hex::decode("08ac021202100152160802120872696768745f6a302208000000000000e03f").unwrap();
    let n = bytes.len();
    bytes[n - 2..].copy_from_slice(&[0xf8, 0x7f]);
    assert_eq!(
        decode_datagram(&bytes),
        Err(SawyerError::NonFinite {
            field: "velocity",
            index: 0
        })
    );
}
