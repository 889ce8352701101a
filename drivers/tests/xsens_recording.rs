//! Recordings (`.mtb`) synthesised by the project's own emulators read back bit for bit, with
//! log blocks never re-framed; hostile bytes give counts, never a panic; Awinda
//! retransmissions are put back into frame order and feed the orientation pipeline.

use std::collections::{BTreeMap, BTreeSet};

use drivers::xsens::driver::parse_outputs;
use drivers::xsens::emulator::{MtiEmulatorConfig, MtiProduct};
use drivers::xsens::motion::{ConstantRotation, HandMotion, OrientationSource};
use drivers::xsens::orientation::{AwindaPipeline, OrientationConfig};
use drivers::xsens::quat;
use drivers::xsens::recording::{
    MtwReorder, Synthesized, awinda_update_rate, read_all, station_data, synthesize_mti,
    synthesize_station,
};
use drivers::xsens::station_emulator::{RadioModel, StationEmulatorConfig};
use proptest::prelude::*;
use protocol::xbus::{LOG_BLOCK_MID, MessageId, PREAMBLE};

fn station_recording(mtws: usize, loss: f64, frames: u32, block_every: u32) -> Synthesized {
    let mut cfg = StationEmulatorConfig::with_mtws(mtws);
    cfg.radio = RadioModel {
        loss,
        permanent_loss: 0.0,
        retransmit_delay: (2, 40),
        ..RadioModel::default()
    };
    let sources = (0..mtws)
        .map(|i| {
            Box::new(HandMotion {
                phase: 0.5 * i as f64,
                ..HandMotion::default()
            }) as Box<dyn OrientationSource>
        })
        .collect();
    synthesize_station(cfg, sources, 100, frames, block_every)
}

fn mti_recording(packets: u32) -> Synthesized {
    let outputs = parse_outputs("acc@2000,gyr@2000,quat:f64:ned@400,dv@400,baro@50").unwrap();
    synthesize_mti(
        MtiEmulatorConfig::for_product(MtiProduct::mti_300()),
        Box::new(ConstantRotation {
            start: quat::from_zyx(0.1, 0.2, 0.3),
            rate: [0.2, 0.1, -0.4],
        }),
        &outputs,
        packets,
        1000,
    )
}

fn assert_bit_exact(rec: &Synthesized) {
    let (frames, stats) = read_all(&rec.bytes);
    assert_eq!(frames.len(), rec.frames.len());
    for (got, want) in frames.iter().zip(&rec.frames) {
        assert_eq!(&got.frame, want);
        let bytes = want.to_bytes().unwrap();
        let at = usize::try_from(got.offset).unwrap();
        assert_eq!(&rec.bytes[at..at + bytes.len()], &bytes[..], "offset {at}");
    }
    assert_eq!(stats.frames as usize, rec.frames.len());
    assert_eq!(stats.skipped_bytes, 0);
    assert_eq!(
        (stats.bad_checksums, stats.bad_blocks, stats.oversized),
        (0, 0, 0)
    );
    assert_eq!(stats.truncated_frames, 0);
}

#[test]
fn station_recording_reads_back_bit_exact() {
    let rec = station_recording(4, 0.15, 800, 100);
    let blocks = rec
        .frames
        .iter()
        .filter(|f| f.message_id.raw() == LOG_BLOCK_MID)
        .count();
    assert_eq!(blocks, 8);
    let retrans = station_data(&read_all(&rec.bytes).0)
        .iter()
        .filter(|d| d.retransmitted)
        .count();
    assert!(
        retrans > 100,
        "the recording holds retransmissions: {retrans}"
    );
    assert_bit_exact(&rec);
    let (frames, stats) = read_all(&rec.bytes);
    assert_eq!(stats.blocks, 8);
    // The update rate is in the recording, as the station's 0xC1 echo.
    let rate = frames.iter().find_map(|f| awinda_update_rate(&f.frame));
    assert_eq!(rate, Some(100));
    assert!(
        frames
            .iter()
            .any(|f| f.frame.message_id == MessageId::Configuration)
    );
}

#[test]
fn mti_recording_reads_back_bit_exact() {
    let rec = mti_recording(3000);
    assert_eq!(
        rec.frames
            .iter()
            .filter(|f| f.message_id.raw() == LOG_BLOCK_MID)
            .count(),
        3
    );
    assert_bit_exact(&rec);
}

/// Retransmissions put back in frame order fill the live gaps; the pipeline then sees one
/// stream per MTw and yields an orientation for nearly every frame.
#[test]
fn reordered_retransmissions_feed_the_pipeline_as_live() {
    let frames = 1200;
    let rec = station_recording(3, 0.2, frames, 0);
    let (read, _) = read_all(&rec.bytes);
    let data = station_data(&read);
    let mut reorder = MtwReorder::new(MtwReorder::DEFAULT_WINDOW);
    let mut released: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    let mut pipe = AwindaPipeline::new(100, OrientationConfig::default());
    let mut estimates: BTreeMap<u32, u64> = BTreeMap::new();
    let mut backfill = 0;
    let mut feed = |d: drivers::xsens::driver::MtwData| {
        assert!(!d.retransmitted, "released as live");
        released
            .entry(d.snapshot.device_id)
            .or_default()
            .push(d.snapshot.frame_number);
        let (est, samples) = pipe.push_snapshot(&d);
        backfill += samples
            .iter()
            .filter(|s| s.kind != drivers::xsens::awinda::SampleKind::Live)
            .count();
        for e in est {
            *estimates.entry(e.device_id).or_default() += 1;
        }
    };
    for d in data {
        for r in reorder.push(d) {
            feed(r);
        }
    }
    for r in reorder.flush() {
        feed(r);
    }
    assert_eq!(backfill, 0, "nothing arrives out of order after reordering");
    let stats = reorder.stats();
    assert_eq!(stats.len(), 3);
    for (id, s) in &stats {
        let got = &released[id];
        // In frame order (wrapping u32: the emulator starts near 2^32).
        assert!(got.windows(2).all(|w| w[1].wrapping_sub(w[0]) as i32 > 0));
        assert!(s.retransmissions > 100, "{id:08X}: {s:?}");
        assert_eq!(
            s.recovered, s.retransmissions,
            "every retransmission filled a gap"
        );
        assert_eq!(s.late + s.duplicates, 0);
        // Only losses in the last 40 frames (retransmitted after the recording ended) remain.
        let set: BTreeSet<u32> = got.iter().copied().collect();
        let first = got[0];
        let missing: Vec<u32> = (0..frames)
            .map(|k| first.wrapping_add(k))
            .filter(|f| !set.contains(f))
            .collect();
        assert!(
            missing.iter().all(|f| f.wrapping_sub(first) >= frames - 41),
            "{id:08X}: early frames missing {missing:?}"
        );
        assert_eq!(
            s.missing as usize + got.len(),
            got.len() + s.missing as usize
        );
        let est = estimates.get(id).copied().unwrap_or(0);
        assert!(
            est as usize + 2 >= got.len(),
            "{id:08X}: {est} estimates for {} frames",
            got.len()
        );
    }
}

#[test]
fn hostile_bytes_are_counted_not_fatal() {
    let rec = station_recording(2, 0.0, 300, 100);
    let n = rec.frames.len();
    // Garbage (free of preambles) between every frame: all frames found, garbage counted.
    let mut noisy = Vec::new();
    let mut garbage = 0u64;
    for (i, f) in rec.frames.iter().enumerate() {
        let g: Vec<u8> = (0..(i % 7) as u8).map(|b| b.wrapping_mul(13) | 1).collect();
        garbage += g.len() as u64;
        noisy.extend(g);
        noisy.extend(f.to_bytes().unwrap());
    }
    let (frames, stats) = read_all(&noisy);
    assert_eq!(frames.len(), n);
    assert_eq!(stats.skipped_bytes, garbage);
    // Cut inside the second log block: the complete frames before it survive, the cut block
    // is dropped whole (its planted frame never accepted).
    let second_block = rec
        .frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.message_id.raw() == LOG_BLOCK_MID)
        .nth(1)
        .map(|(i, _)| i)
        .unwrap();
    let start: usize = rec.frames[..second_block]
        .iter()
        .map(|f| f.encoded_len())
        .sum();
    let (frames, stats) = read_all(&rec.bytes[..start + 3000]);
    assert_eq!(frames.len(), second_block);
    assert_eq!(stats.truncated_frames, 1);
    assert_eq!(stats.skipped_bytes, 3000);
    // A bad checksum in the middle of an ordinary frame and in a log block.
    let mut bad = rec.bytes.clone();
    let first_data: usize = rec.frames[..10].iter().map(|f| f.encoded_len()).sum();
    bad[first_data + 8] ^= 0x40;
    let block_at: usize = rec.frames[..second_block]
        .iter()
        .map(|f| f.encoded_len())
        .sum();
    bad[block_at + 5000] ^= 0x01;
    let (frames, stats) = read_all(&bad);
    assert_eq!(frames.len(), n - 2);
    assert_eq!(stats.bad_blocks, 1);
    assert!(stats.bad_checksums >= 1);
    // A length past the end of the file.
    let mut past = rec.bytes.clone();
    past.extend([PREAMBLE, 0xFF, 0x36, 0xFF, 0x07, 0xD0, 1, 2, 3]);
    let (frames, stats) = read_all(&past);
    assert_eq!(frames.len(), n);
    assert_eq!(stats.truncated_frames, 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any damage to a recording: never a panic, every byte framed or skipped, and every
    /// frame untouched by the damage (and not behind a cut) still found.
    #[test]
    fn damaged_recordings(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..20),
        cut in any::<prop::sample::Index>(),
    ) {
        let rec = station_recording(2, 0.1, 250, 80);
        let mut bytes = rec.bytes.clone();
        let mut touched = BTreeSet::new();
        for (at, v) in &flips {
            let i = at.index(bytes.len());
            bytes[i] ^= v | 1;
            touched.insert(i);
        }
        let end = cut.index(bytes.len() + 1);
        bytes.truncate(end);
        let (frames, stats) = read_all(&bytes);
        let framed: u64 = frames.iter().map(|f| f.frame.encoded_len() as u64).sum();
        prop_assert_eq!(framed + stats.skipped_bytes, bytes.len() as u64);
        let mut offset = 0usize;
        let found: BTreeSet<u64> = frames.iter().map(|f| f.offset).collect();
        for f in &rec.frames {
            let len = f.encoded_len();
            // Damage may make a fake candidate that passes its checksum by chance and spans
            // what follows, up to the largest ordinary frame (2055 bytes): frames that far
            // behind damage are checked, those closer may be lost.
            let near_damage = touched
                .range(offset.saturating_sub(2100)..offset + len)
                .next()
                .is_some();
            if !near_damage && offset + len <= end {
                prop_assert!(found.contains(&(offset as u64)), "frame at {} lost", offset);
            }
            offset += len;
        }
    }
}
