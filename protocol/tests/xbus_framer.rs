//! Framer behaviour on serial byte streams: garbage, splits, corruption, oversized lengths.

use protocol::xbus::mtdata2::RealFormat;
use protocol::xbus::*;

fn goto_config() -> Vec<u8> {
    vec![0xFA, 0xFF, 0x30, 0x00, 0xD1]
}

fn data_frame(counter: u16) -> Vec<u8> {
    MtData2 {
        items: vec![
            DataItem::PacketCounter(counter),
            DataItem::Quaternion {
                q: [1.0, 0.0, 0.0, 0.0],
                format: RealFormat::FLOAT32_ENU,
            },
        ],
    }
    .to_frame(BID_MASTER)
    .unwrap()
    .to_bytes()
    .unwrap()
}

fn drain(f: &mut Framer) -> Vec<Frame> {
    std::iter::from_fn(|| f.pop()).collect()
}

#[test]
fn garbage_prefix_is_skipped_and_counted() {
    let mut f = Framer::new();
    let mut bytes = vec![0x00, 0x13, 0x37, 0xFF, 0x42];
    bytes.extend(goto_config());
    assert_eq!(f.push(&bytes), bytes.len());
    let frames = drain(&mut f);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].message_id, MessageId::GoToConfig);
    let s = f.stats();
    assert_eq!(s.skipped_bytes, 5);
    assert_eq!(s.frames, 1);
    assert_eq!(f.buffered(), 0);
}

#[test]
fn split_byte_by_byte() {
    let mut stream = Vec::new();
    for i in 0..20 {
        stream.extend(data_frame(i));
    }
    let mut f = Framer::new();
    let mut got = Vec::new();
    for b in &stream {
        assert_eq!(f.push(std::slice::from_ref(b)), 1);
        got.extend(drain(&mut f));
    }
    assert_eq!(got.len(), 20);
    for (i, fr) in got.iter().enumerate() {
        let m = MtData2::decode(&fr.payload).unwrap();
        assert_eq!(m.items[0], DataItem::PacketCounter(i as u16));
    }
    assert_eq!(f.stats().skipped_bytes, 0);
}

#[test]
fn header_split_across_extended_length() {
    let big = Frame::new(2, MessageId::EmtsData, vec![7; 1320])
        .to_bytes()
        .unwrap();
    let mut f = Framer::new();
    for cut in [1usize, 3, 4, 5, 6, 700, 1326] {
        let mut f2 = Framer::new();
        f2.push(&big[..cut]);
        assert!(f2.pop().is_none(), "cut at {cut}");
        f2.push(&big[cut..]);
        assert_eq!(f2.pop().unwrap().payload.len(), 1320);
    }
    f.push(&big);
    assert_eq!(f.pop().unwrap().bus_id, 2);
}

#[test]
fn bad_checksum_does_not_lose_a_frame_starting_inside_it() {
    // A corrupted frame whose declared length swallows a valid frame that follows.
    // FA FF 36 08 … : 8 payload bytes, the valid GoToConfig starts at payload byte 1.
    let mut bytes = vec![0xFA, 0xFF, 0x36, 0x08, 0x01];
    bytes.extend(goto_config());
    bytes.extend([0x02, 0x03, 0x99]); // wrong checksum for the outer frame
    bytes.extend(data_frame(5));
    let mut f = Framer::new();
    f.push(&bytes);
    let frames = drain(&mut f);
    let ids: Vec<MessageId> = frames.iter().map(|f| f.message_id).collect();
    assert_eq!(ids, vec![MessageId::GoToConfig, MessageId::MtData2]);
    let s = f.stats();
    assert_eq!(s.bad_checksums, 1);
    // Skipped: the outer header (4) + 0x01, then 02 03 99 after the inner frame.
    assert_eq!(s.skipped_bytes, 8);
    assert_eq!(s.frames, 2);
}

#[test]
fn corrupted_byte_in_a_stream_costs_one_frame() {
    let mut stream = Vec::new();
    for i in 0..10 {
        stream.extend(data_frame(i));
    }
    let len = data_frame(0).len();
    stream[3 * len + 7] ^= 0x55;
    let mut f = Framer::new();
    let mut got = Vec::new();
    f.push_all(&stream, |fr| got.push(fr));
    assert_eq!(got.len(), 9);
    assert_eq!(f.stats().bad_checksums, 1);
}

#[test]
fn oversized_length_is_rejected_and_resynchronised() {
    // Extended length 0x4000 > the 2048-byte bound: rejected at once, without waiting.
    let mut bytes = vec![0xFA, 0xFF, 0x36, 0xFF, 0x40, 0x00];
    bytes.extend(goto_config());
    let mut f = Framer::new();
    f.push(&bytes);
    let frames = drain(&mut f);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].message_id, MessageId::GoToConfig);
    assert_eq!(f.stats().oversized, 1);
    assert_eq!(f.stats().skipped_bytes, 6);
    // A custom bound.
    let mut small = Framer::with_max_payload(4);
    small.push(&data_frame(1));
    assert!(small.pop().is_none());
    assert_eq!(small.stats().oversized, 1);
    assert_eq!(small.max_payload(), 4);
}

#[test]
fn buffer_is_bounded_and_push_reports_what_it_took() {
    let mut f = Framer::with_max_payload(100);
    let garbage_with_preamble = {
        // A preamble that announces a 100-byte frame that never completes correctly.
        let mut v = vec![0xFA, 0x01, 0x02, 100];
        v.extend(vec![0u8; 1000]);
        v
    };
    let mut rest = &garbage_with_preamble[..];
    let mut rounds = 0;
    while !rest.is_empty() {
        let n = f.push(rest);
        assert!(f.buffered() <= 2 * (100 + 7));
        rest = &rest[n..];
        while f.pop().is_some() {}
        rounds += 1;
        assert!(rounds < 100, "no progress");
    }
    assert_eq!(f.stats().bad_checksums, 1);
    assert_eq!(f.stats().bytes_in, 1004);
    assert_eq!(f.stats().skipped_bytes + f.buffered() as u64, 1004);
}

#[test]
fn pop_ref_and_clear() {
    let mut f = Framer::new();
    f.push(&goto_config());
    f.push(&[0xFA, 0xFF]);
    let r = f.pop_ref().unwrap();
    assert_eq!(r.message_id, 0x30);
    assert_eq!(f.buffered(), 2);
    f.clear();
    assert_eq!(f.buffered(), 0);
    assert_eq!(f.stats().skipped_bytes, 2);
}
