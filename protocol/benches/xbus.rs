//! Xbus codec figures: MTData2 decode/encode of a 9-item packet (the mtdevice.py
//! `ip,if,oq,oe,om,aa,wr(d),mf,sw` set) and framer throughput over a stream of such frames.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocol::xbus::mtdata2::{Precision, RealFormat};
use protocol::xbus::{BID_MASTER, DataItem, Framer, MtData2};

fn nine_items() -> MtData2 {
    let f = RealFormat::FLOAT32_ENU;
    MtData2 {
        items: vec![
            DataItem::PacketCounter(42),
            DataItem::SampleTimeFine(123_456),
            DataItem::Quaternion {
                q: [1.0, 0.0, 0.0, 0.0],
                format: f,
            },
            DataItem::EulerAngles {
                rpy: [1.0, 2.0, 3.0],
                format: f,
            },
            DataItem::RotationMatrix {
                m: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                format: f,
            },
            DataItem::Acceleration {
                v: [0.0, 0.0, 9.81],
                format: f,
            },
            DataItem::RateOfTurn {
                v: [0.1, 0.2, 0.3],
                format: RealFormat::enu(Precision::Float64),
            },
            DataItem::MagneticField {
                v: [1.0, 0.0, 0.0],
                format: f,
            },
            DataItem::StatusWord(3),
        ],
    }
}

fn bench(c: &mut Criterion) {
    let m = nine_items();
    let payload = m.to_bytes().unwrap_or_default();
    let mut out = vec![0u8; 512];

    let mut g = c.benchmark_group("xbus_mtdata2");
    g.throughput(Throughput::Bytes(payload.len() as u64));
    g.bench_function("decode_9_items", |b| {
        b.iter(|| MtData2::decode(black_box(&payload)))
    });
    g.bench_function("encode_9_items", |b| {
        b.iter(|| black_box(&m).encode(black_box(&mut out)))
    });
    g.finish();

    let frame = m
        .to_frame(BID_MASTER)
        .and_then(|f| f.to_bytes())
        .unwrap_or_default();
    let mut stream = Vec::new();
    while stream.len() < 1 << 20 {
        stream.extend_from_slice(&frame);
    }
    let mut g = c.benchmark_group("xbus_framer");
    g.throughput(Throughput::Bytes(stream.len() as u64));
    g.bench_function("pop_ref_1MiB_4096B_chunks", |b| {
        b.iter(|| {
            let mut framer = Framer::new();
            let mut n = 0usize;
            for chunk in stream.chunks(4096) {
                let mut rest = chunk;
                while !rest.is_empty() {
                    let k = framer.push(rest);
                    rest = &rest[k..];
                    while let Some(f) = framer.pop_ref() {
                        n += f.payload.len();
                    }
                }
            }
            black_box(n)
        })
    });
    g.bench_function("pop_owned_1MiB_4096B_chunks", |b| {
        b.iter(|| {
            let mut framer = Framer::new();
            let mut n = 0usize;
            for chunk in stream.chunks(4096) {
                framer.push_all(chunk, |f| n += f.payload.len());
            }
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
