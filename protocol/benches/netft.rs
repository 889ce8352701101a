//! RDT record decode and encode (target ≤ 20 ns per record), and a 40-record datagram.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocol::netft::rdt::{self, RdtRecord, StatusWord};
use std::hint::black_box;

fn record() -> RdtRecord {
    RdtRecord {
        rdt_sequence: 1,
        ft_sequence: 5,
        status: StatusWord(0x8001_0000),
        counts: [780_000, 2_000_000, -9_810_000, 1000, -2000, 30_000],
    }
}

fn bench(c: &mut Criterion) {
    let bytes = record().to_bytes();
    let mut g = c.benchmark_group("rdt_record");
    g.throughput(Throughput::Elements(1));
    g.bench_function("decode", |b| {
        b.iter(|| RdtRecord::decode(black_box(&bytes[..])))
    });
    g.bench_function("encode", |b| {
        let r = record();
        b.iter(|| black_box(&r).to_bytes())
    });
    g.finish();

    let records = vec![record(); rdt::MAX_RECORDS_PER_DATAGRAM];
    let mut datagram = [0u8; rdt::MAX_DATAGRAM_LEN];
    let n = rdt::encode_datagram(&records, &mut datagram).unwrap_or(0);
    let mut g = c.benchmark_group("rdt_datagram_40");
    g.throughput(Throughput::Elements(40));
    g.bench_function("decode", |b| {
        b.iter(|| {
            rdt::decode_datagram(black_box(&datagram[..n]))
                .map(|it| it.fold(0i64, |acc, r| acc + i64::from(r.counts[2])))
        })
    });
    g.bench_function("encode", |b| {
        let mut out = [0u8; rdt::MAX_DATAGRAM_LEN];
        b.iter(|| rdt::encode_datagram(black_box(&records), &mut out))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
