//! `bridge plot`: a closed-loop transport capture gives the six paper B figures (9–14) at their
//! documented sizes and with real content (not blank); a capture with the handover channel gives
//! paper A figs. 4–5 from `/handover/cycle`; a handover capture without controller output (or
//! without a 6-D pose error) is skipped with a message saying so.

mod common;

use std::path::Path;

use bridge::capture::{Capture, CaptureOptions, pb, wall_time};
use bridge::plot::{FIGURE_WIDTH, HANDOVER_CYCLE, PANEL_HEIGHT, TITLE_HEIGHT, plot_file};

/// Width, height, and the fraction of pixels that are not white plus the grey-level variance.
fn png_stats(path: &Path) -> (u32, u32, f64, f64) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let px: Vec<f64> = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|c| c.iter().take(3).map(|&v| f64::from(v)).sum::<f64>() / 3.0)
        .collect();
    let n = px.len() as f64;
    let mean = px.iter().sum::<f64>() / n;
    let var = px.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let ink = px.iter().filter(|&&v| v < 250.0).count() as f64 / n;
    (info.width, info.height, ink, var)
}

fn panels_height(panels: u32) -> u32 {
    TITLE_HEIGHT + PANEL_HEIGHT * panels
}

#[test]
fn transport_capture_gives_paper_b_figures_9_to_14() {
    let dir = std::env::temp_dir().join(format!("bridge-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    common::closed_loop_capture(&path, "plot.toml");
    let out = dir.join("figures");
    let report = plot_file(&path, &out).unwrap();
    print!("{}", report.text());

    let expected = [
        ("fig09_constraints.png", panels_height(6)),
        ("fig10_tool_angles.png", panels_height(2)),
        ("fig11_switching_gains.png", panels_height(5)),
        ("fig12_speeds_forces.png", panels_height(4)),
        ("fig13_trajectory.png", 600),
        ("fig14_level_contributions.png", panels_height(6)),
    ];
    assert_eq!(report.figures.len(), expected.len());
    for (name, height) in expected {
        let file = out.join(name);
        let (w, h, ink, var) = png_stats(&file);
        assert_eq!((w, h), (FIGURE_WIDTH, height), "{name} size");
        assert!(
            report.figures.contains(&(file.clone(), w, h)),
            "{name} reported"
        );
        // Axes, labels and curves: a few percent of the pixels, real contrast.
        assert!(ink > 0.02 && ink < 0.6, "{name}: {ink:.3} of pixels drawn");
        assert!(var > 200.0, "{name}: grey variance {var:.1}");
    }
    assert_eq!(report.skipped.len(), 1);
    assert!(report.skipped[0].contains(HANDOVER_CYCLE));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A handover capture of 5 s at 100 Hz; `controller_ran` on every cycle when `ran`, and a
/// `pose_error` of `pose_len` values.
fn handover_capture(path: &Path, ran: bool, pose_len: usize) {
    let info = pb::RunInfo {
        wall_time: Some(wall_time(1_765_000_000_000_000_000)),
        software_version: "test".into(),
        ..Default::default()
    };
    let mut cap = Capture::create(path, &CaptureOptions::default(), &info).unwrap();
    let ch = cap.channel::<pb::HandoverCycle>(HANDOVER_CYCLE).unwrap();
    for i in 0..500u64 {
        let t = i as f64 * 0.01;
        let phase = if (1.5..2.0).contains(&t) {
            "grasp"
        } else if (3.5..3.8).contains(&t) {
            "release"
        } else {
            "reach"
        };
        let pose_error = (0..pose_len)
            .map(|k| 0.1 * (-t).exp() * (3.0 * t + k as f64).cos())
            .collect();
        let mono = 1_000_000_000 + i * 10_000_000;
        cap.write(
            ch,
            1_765_000_000_000_000_000 + i * 10_000_000,
            &pb::HandoverCycle {
                monotonic_ns: mono,
                cycle: i + 1,
                controller_ran: ran,
                phase: phase.into(),
                pose_error,
                sigma_norm: 0.2 * (-t).exp() + 0.01 * (7.0 * t).sin().abs(),
                rho_hat: 0.5 + 0.1 * t,
                ..Default::default()
            },
        )
        .unwrap();
    }
    cap.finish().unwrap();
}

#[test]
fn handover_figures_from_the_documented_channel_or_a_clear_skip() {
    let dir = std::env::temp_dir().join(format!("bridge-plot-handover-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("handover.mcap");
    handover_capture(&path, true, 6);
    let report = plot_file(&path, &dir.join("full")).unwrap();
    print!("{}", report.text());
    assert_eq!(report.figures.len(), 2);
    for name in [
        "handover_fig04_pose_error.png",
        "handover_fig05_sigma_rho.png",
    ] {
        let (w, h, ink, var) = png_stats(&dir.join("full").join(name));
        assert_eq!((w, h), (FIGURE_WIDTH, panels_height(2)), "{name}");
        assert!(
            ink > 0.02 && var > 200.0,
            "{name}: ink {ink:.3}, var {var:.1}"
        );
    }
    // The transport figures are skipped, saying why.
    assert!(
        report
            .skipped
            .iter()
            .any(|s| s.contains("transport figures"))
    );

    for (ran, pose_len, says) in [
        (
            false,
            6,
            "no /handover/cycle cycle with a controller output",
        ),
        (true, 3, "no 6-D pose_error"),
    ] {
        handover_capture(&path, ran, pose_len);
        let report = plot_file(&path, &dir.join("partial")).unwrap();
        assert!(report.figures.is_empty());
        let skip = report
            .skipped
            .iter()
            .find(|s| s.starts_with("handover"))
            .unwrap();
        assert!(skip.contains(says), "{skip}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
