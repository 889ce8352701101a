//! Framing per source: a live port (ordinary messages up to 2048 B) against a log file
//! (`.mtb`), whose 0x98 log blocks are single units never searched for frames inside.

use proptest::prelude::*;
use protocol::xbus::mtdata2::RealFormat;
use protocol::xbus::*;

/// A 180-byte MTData2 frame (the size of the one found inside a real block by chance).
fn inner_frame() -> Vec<u8> {
    let mut items = vec![DataItem::PacketCounter(7)];
    let len = |items: &Vec<DataItem>| {
        MtData2 {
            items: items.clone(),
        }
        .to_bytes()
        .unwrap()
        .len()
    };
    while len(&items) < 170 {
        items.push(DataItem::Acceleration {
            v: [0.1, 9.81, -0.2],
            format: RealFormat::FLOAT32_ENU,
        });
    }
    MtData2 { items }
        .to_frame(BID_MASTER)
        .unwrap()
        .to_bytes()
        .unwrap()
}

fn goto_config() -> Vec<u8> {
    Frame::master(MessageId::GoToConfig, vec![])
        .to_bytes()
        .unwrap()
}

/// A 15 410-byte log block whose payload holds a valid frame at `at`.
fn block_with_inner(at: usize) -> (Vec<u8>, Vec<u8>) {
    let inner = inner_frame();
    let mut payload: Vec<u8> = (0..15_410u32).map(|i| (i * 31 % 251) as u8).collect();
    // Keep the filler free of preambles so the only candidate inside is the planted frame.
    for b in payload.iter_mut() {
        if *b == PREAMBLE {
            *b = 0x11;
        }
    }
    payload[at..at + inner.len()].copy_from_slice(&inner);
    let block = Frame::new(BID_MASTER, LOG_BLOCK_MID, payload)
        .to_bytes()
        .unwrap();
    (block, inner)
}

fn all_frames(f: &mut Framer, bytes: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    f.push_all(bytes, |fr| out.push(fr));
    out.extend(f.finish());
    out
}

#[test]
fn a_live_port_finds_the_fake_frame_inside_a_block() {
    // The hazard the per-source limits remove: at the live-port limit the block is oversized,
    // the framer resynchronises inside it and accepts the planted frame.
    let (block, inner) = block_with_inner(1000);
    let mut f = Framer::for_source(FrameSource::LivePort);
    let frames = all_frames(&mut f, &block);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].to_bytes().unwrap(), inner);
    assert_eq!(f.stats().oversized, 1);
}

#[test]
fn a_log_file_keeps_the_block_whole_and_never_reframes_it() {
    let (block, _) = block_with_inner(1000);
    let mut stream = goto_config();
    stream.extend(&block);
    stream.extend(goto_config());
    for chunk in [1usize, 7, 512, 100_000] {
        let mut f = Framer::for_source(FrameSource::LogFile);
        let mut frames = Vec::new();
        for c in stream.chunks(chunk) {
            f.push_all(c, |fr| frames.push(fr));
        }
        frames.extend(f.finish());
        let ids: Vec<u8> = frames.iter().map(|f| f.message_id.raw()).collect();
        assert_eq!(ids, vec![0x30, LOG_BLOCK_MID, 0x30], "chunk {chunk}");
        assert_eq!(frames[1].to_bytes().unwrap(), block);
        let s = f.stats();
        assert_eq!((s.frames, s.blocks, s.bad_blocks), (3, 1, 0));
        assert_eq!((s.skipped_bytes, s.oversized, s.bad_checksums), (0, 0, 0));
    }
}

#[test]
fn a_damaged_block_is_skipped_whole() {
    let (mut block, _) = block_with_inner(5000);
    let last = block.len() - 1;
    block[last] ^= 0x5A; // checksum broken
    let mut stream = block.clone();
    stream.extend(goto_config());
    let mut f = Framer::for_source(FrameSource::LogFile);
    let frames = all_frames(&mut f, &stream);
    assert_eq!(
        frames.len(),
        1,
        "only the frame after the block: {frames:?}"
    );
    assert_eq!(frames[0].message_id, MessageId::GoToConfig);
    let s = f.stats();
    assert_eq!(s.bad_blocks, 1);
    assert_eq!(s.skipped_bytes, block.len() as u64);
    // The same damaged block as the last thing in the file.
    let mut f = Framer::for_source(FrameSource::LogFile);
    assert!(all_frames(&mut f, &block).is_empty());
    assert_eq!(f.stats().bad_blocks, 1);
}

#[test]
fn a_fake_block_header_in_garbage_does_not_swallow_frames() {
    // 0xFA, BID, 0x98, extended length 15410: garbage that looks like a block header, then
    // real frames. The "block" fails its checksum and is not followed by a preamble.
    let mut stream = vec![0xFA, 0xFF, LOG_BLOCK_MID, 0xFF, 0x3C, 0x32];
    let mut expected = 0;
    while stream.len() < 20_000 {
        stream.extend(inner_frame());
        stream.push(0x00); // garbage byte between frames
        expected += 1;
    }
    let mut f = Framer::for_source(FrameSource::LogFile);
    let frames = all_frames(&mut f, &stream);
    assert_eq!(frames.len(), expected);
    assert_eq!(f.stats().bad_blocks, 0);
    assert!(f.stats().bad_checksums >= 1);
}

#[test]
fn a_cut_block_at_the_end_is_dropped_not_reframed() {
    let (block, _) = block_with_inner(2000);
    let mut stream = goto_config();
    stream.extend(&block[..8000]);
    let mut f = Framer::for_source(FrameSource::LogFile);
    let frames = all_frames(&mut f, &stream);
    assert_eq!(frames.len(), 1);
    let s = f.stats();
    assert_eq!(s.truncated_frames, 1);
    assert_eq!(s.skipped_bytes, 8000);
    assert_eq!(f.buffered(), 0);
}

#[test]
fn a_length_past_the_end_releases_the_frames_behind_it() {
    // A cut ordinary frame claiming 2000 bytes, followed by complete frames to the end of
    // the file: finish() skips the unfinished candidate and finds them.
    let mut stream = vec![0xFA, 0xFF, 0x36, 0xFF, 0x07, 0xD0];
    for _ in 0..5 {
        stream.extend(goto_config());
    }
    let mut f = Framer::for_source(FrameSource::LogFile);
    let mut frames = Vec::new();
    f.push_all(&stream, |fr| frames.push(fr));
    assert!(frames.is_empty(), "the framer waits for the 2000 bytes");
    frames.extend(f.finish());
    assert_eq!(frames.len(), 5);
    assert_eq!(f.stats().truncated_frames, 1);
}

#[test]
fn decode_limits_follow_the_source() {
    let (block, _) = block_with_inner(100);
    let live = FramerLimits::LIVE_PORT.decode_prefix(&block);
    assert_eq!(
        live.err(),
        Some(Error::PayloadTooLong {
            len: 15_410,
            max: MAX_PAYLOAD_LEN
        })
    );
    let (frame, used) = FramerLimits::LOG_FILE.decode_prefix(&block).unwrap();
    assert_eq!((frame.message_id, used), (LOG_BLOCK_MID, block.len()));
    // Ordinary messages keep the 2048-byte bound in a file too.
    let big = Frame::master(MessageId::MtData2, vec![0; 3000])
        .to_bytes()
        .unwrap();
    assert!(matches!(
        FramerLimits::LOG_FILE.decode_prefix(&big),
        Err(Error::PayloadTooLong { len: 3000, .. })
    ));
}

fn arb_frame() -> impl Strategy<Value = Vec<u8>> {
    (
        any::<u8>(),
        0u8..0x98,
        prop::collection::vec(any::<u8>(), 0..300),
    )
        .prop_map(|(bid, mid, p)| Frame::new(bid, mid, p).to_bytes().unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Frames and log blocks (whose payloads contain valid frames) come back exactly, in
    /// order, whatever the chunking.
    #[test]
    fn log_file_framing_is_exact(
        parts in prop::collection::vec((arb_frame(), any::<bool>(), 0usize..4000), 1..12),
        chunk in 1usize..5000,
    ) {
        let mut stream = Vec::new();
        let mut expected = Vec::new();
        for (frame, as_block, at) in parts {
            let bytes = if as_block {
                let mut payload = vec![0x22u8; 4000 + frame.len()];
                payload[at..at + frame.len()].copy_from_slice(&frame);
                Frame::new(0xFF, LOG_BLOCK_MID, payload).to_bytes().unwrap()
            } else {
                frame
            };
            stream.extend(&bytes);
            expected.push(bytes);
        }
        let mut f = Framer::for_source(FrameSource::LogFile);
        let mut got = Vec::new();
        for c in stream.chunks(chunk) {
            f.push_all(c, |fr| got.push(fr.to_bytes().unwrap()));
        }
        got.extend(f.finish().into_iter().map(|fr| fr.to_bytes().unwrap()));
        prop_assert_eq!(got, expected);
        prop_assert_eq!(f.stats().skipped_bytes, 0);
    }

    /// Hostile bytes: never a panic, the buffer stays bounded, every byte is accounted for.
    #[test]
    fn log_file_framer_on_hostile_bytes(data in prop::collection::vec(any::<u8>(), 0..40_000)) {
        protocol::xbus::fuzz::log_file_framer(&data);
    }
}
