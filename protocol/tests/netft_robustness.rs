//! Robustness: replay the fuzz corpus, then 10^6 random and mutated inputs per decoder
//! (deterministic PRNG) through the fuzz entry points, which panic on any failure; and
//! explicit checks that bad inputs give the specific error.

mod common;
use common::{Rng, corpus};

use protocol::netft::can::{CanFrame, CanMessage};
use protocol::netft::rdt::{self, RdtRecord, RdtRequest};
use protocol::netft::tcp::{CalInfoReply, ReadFtReply, TcpRequest};
use protocol::netft::{NetFtSettings, NetftError, fuzz};

const ITERATIONS: usize = 1_000_000;

/// Structure-aware mutation of a seed, or (1 in 4) fresh random bytes.
fn mutate(rng: &mut Rng, seeds: &[Vec<u8>], max_len: usize, out: &mut Vec<u8>) {
    out.clear();
    if rng.below(4) == 0 {
        let len = rng.below(max_len + 1);
        out.extend((0..len).map(|_| rng.next() as u8));
        return;
    }
    out.extend_from_slice(&seeds[rng.below(seeds.len())]);
    for _ in 0..=rng.below(4) {
        match rng.below(6) {
            0 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] ^= 1 << rng.below(8);
            }
            1 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] = rng.next() as u8;
            }
            2 if out.len() < max_len => {
                let i = rng.below(out.len() + 1);
                out.insert(i, rng.next() as u8);
            }
            3 if !out.is_empty() => {
                let i = rng.below(out.len());
                out.remove(i);
            }
            4 => {
                let n = rng.below(out.len() + 1);
                out.truncate(n);
            }
            _ => {
                // Interesting values in a random spot.
                let specials: [&[u8]; 5] =
                    [&[0x12, 0x34], &[0xff; 4], &[0x80, 0, 0, 0], &[0], b"<"];
                let s = specials[rng.below(specials.len())];
                let i = rng.below(out.len() + 1);
                for (k, b) in s.iter().enumerate() {
                    if let Some(slot) = out.get_mut(i + k) {
                        *slot = *b;
                    }
                }
            }
        }
    }
}

/// Replays the corpus, then runs `ITERATIONS` mutated inputs through `f`; `accepts` counts
/// (a sample of) the inputs that decode, so the test fails if the mutator never reaches the round-trip path.
fn hammer(target: &str, seed: u64, max_len: usize, f: fn(&[u8]), accepts: fn(&[u8]) -> bool) {
    let seeds = corpus(target);
    for s in &seeds {
        f(s);
    }
    let mut rng = Rng(seed);
    let mut buf = Vec::with_capacity(max_len + 8);
    let mut accepted = 0usize;
    for _ in 0..ITERATIONS {
        mutate(&mut rng, &seeds, max_len, &mut buf);
        f(&buf);
        accepted += usize::from(accepts(&buf));
    }
    assert!(
        accepted > 1000,
        "{target}: only {accepted} mutated inputs decoded"
    );
}

#[test]
fn rdt_survives_corpus_and_mutations() {
    hammer("netft_rdt", 1, 1500, fuzz::rdt, |b| {
        RdtRequest::decode(b).is_ok() || rdt::decode_datagram(b).is_ok()
    });
}

#[test]
fn tcp_survives_corpus_and_mutations() {
    hammer("netft_tcp", 2, 64, fuzz::tcp, |b| {
        TcpRequest::decode(b).is_ok()
            || ReadFtReply::decode(b).is_ok()
            || CalInfoReply::decode(b).is_ok()
    });
}

#[test]
fn xml_survives_corpus_and_mutations() {
    hammer("netft_xml", 3, 1024, fuzz::xml, |b| {
        NetFtSettings::parse_bytes(b).is_ok()
            || protocol::netft::NetFtCalibrationXml::parse_bytes(b).is_ok()
    });
}

#[test]
fn can_survives_corpus_and_mutations() {
    hammer("netft_can", 4, 16, fuzz::can, |b| {
        let (Some(base), Some(id), Some(data)) = (b.get(0..2), b.get(2..6), b.get(6..)) else {
            return false;
        };
        let base = u32::from(u16::from_le_bytes([base[0], base[1]]) & 0x7FF);
        let id = u32::from_le_bytes([id[0], id[1], id[2], id[3]]);
        CanFrame::new(id, data).is_ok_and(|f| CanMessage::decode(base, &f).is_ok())
    });
}

#[test]
fn corpus_seeds_decode_as_expected() {
    let rdt = corpus("netft_rdt");
    let requests = rdt.iter().filter(|s| RdtRequest::decode(s).is_ok()).count();
    let datagrams = rdt
        .iter()
        .filter(|s| rdt::decode_datagram(s).is_ok())
        .count();
    assert_eq!((requests, datagrams), (7, 3));
    let xml = corpus("netft_xml");
    assert_eq!(
        xml.iter()
            .filter(|s| NetFtSettings::parse_bytes(s).is_ok())
            .count(),
        2
    );
}

#[test]
fn every_truncation_is_a_truncated_error() {
    let record = RdtRecord::default().to_bytes();
    for n in 0..36 {
        assert_eq!(
            RdtRecord::decode(&record[..n]),
            Err(NetftError::Truncated {
                expected: 36,
                actual: n
            })
        );
    }
    let req = [0x12, 0x34, 0, 2, 0, 0, 0, 0];
    for n in 0..8 {
        assert_eq!(
            RdtRequest::decode(&req[..n]),
            Err(NetftError::Truncated {
                expected: 8,
                actual: n
            })
        );
    }
    let cal = hex::decode("12340203000f4240000f4240000100010001000100010001").unwrap();
    for n in 0..24 {
        assert_eq!(
            CalInfoReply::decode(&cal[..n]),
            Err(NetftError::Truncated {
                expected: 24,
                actual: n
            })
        );
    }
    let ft = ReadFtReply::default().to_bytes();
    for n in 0..16 {
        assert_eq!(
            ReadFtReply::decode(&ft[..n]),
            Err(NetftError::Truncated {
                expected: 16,
                actual: n
            })
        );
    }
    for n in 0..20 {
        assert_eq!(
            TcpRequest::decode(&[1u8; 20][..n]),
            Err(NetftError::Truncated {
                expected: 20,
                actual: n
            })
        );
    }
}

#[test]
fn oversized_and_bad_values() {
    assert_eq!(
        ReadFtReply::decode(&[0x12; 17]),
        Err(NetftError::WrongLength {
            expected: 16,
            actual: 17
        })
    );
    assert_eq!(
        rdt::decode_datagram(&[0; 65_507]).unwrap_err(),
        NetftError::Oversized {
            max: 1440,
            actual: 65_507
        }
    );
    assert_eq!(
        NetFtSettings::parse_bytes(&vec![b' '; 65_537]),
        Err(NetftError::Oversized {
            max: 65_536,
            actual: 65_537
        })
    );
    for code in [0u8, 7, 255] {
        let mut cal = hex::decode("12340203000f4240000f4240000100010001000100010001").unwrap();
        cal[2] = code;
        assert_eq!(
            CalInfoReply::decode(&cal),
            Err(NetftError::UnknownForceUnit(code))
        );
    }
    for op in [0u8, 3, 0x42, 0xff] {
        let f = CanFrame::new(0x10, &[op]).unwrap();
        assert_eq!(
            CanMessage::decode(0x10, &f),
            Err(NetftError::UnknownCanOpcode(op))
        );
    }
    // Billion-laughs style input is refused (DTDs are not allowed).
    let dtd = "<!DOCTYPE a [<!ENTITY x \"xxxxxxxx\">]><netft><prodname>&x;</prodname></netft>";
    assert!(matches!(NetFtSettings::parse(dtd), Err(NetftError::Xml(_))));
}

#[test]
fn escaping_growth_never_breaks_the_round_trip() {
    // Raw '>' is legal in XML text and grows to "&gt;" when written: near the size limit the
    // writer must refuse rather than produce a document the parser rejects.
    let name = ">".repeat(60_000);
    let doc = format!(
        "<netft><prodname>{name}</prodname><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt>\
         <scfgfu>N</scfgfu><scfgtu>N-m</scfgtu></netft>"
    );
    let settings = NetFtSettings::parse(&doc).unwrap();
    assert!(matches!(
        settings.to_xml(),
        Err(NetftError::Oversized { max: 65_536, .. })
    ));
    fuzz::xml(doc.as_bytes());
    let small = NetFtSettings {
        product_name: "a>b\"c'd".into(),
        ..settings
    };
    assert_eq!(NetFtSettings::parse(&small.to_xml().unwrap()), Ok(small));
}
