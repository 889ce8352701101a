//! `bridge sim`: offline simulations of the papers' studies.
//!
//! `bridge sim dc-motor --case NAME [--seconds 6] [--csv FILE] [--png FILE]` runs paper B §6
//! (DC-motor speed control with the one-side SMC, FSG/ASG, and the §6.3 comparison with
//! conventional SMC), writes the time series as CSV and a figure like the paper's figs. 4–6 as
//! PNG, and prints one JSON line of metrics over `t ≥ 0.5 s`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use controllers::dc_motor::{Case, Metrics, MetricsAccumulator, Sample};
use plotters::prelude::*;
use serde::Serialize;

/// Start of the metrics window (s): skips the initial transient, as the task specifies.
pub const METRICS_FROM: f64 = 0.5;

/// Subcommands of `bridge sim`.
#[derive(Debug, clap::Subcommand)]
pub enum SimCommand {
    /// Paper B §6: DC-motor speed control with one-side / conventional SMC.
    DcMotor(DcMotorArgs),
}

/// Arguments of `bridge sim dc-motor`.
#[derive(Debug, Clone, clap::Args)]
pub struct DcMotorArgs {
    /// Case: fsg-high, fsg-low, asg (§6.2), conventional, one-side (§6.3).
    #[arg(long, value_parser = parse_case)]
    pub case: Case,
    /// Simulated time (s).
    #[arg(long, default_value_t = 6.0)]
    pub seconds: f64,
    /// Write the time series here (CSV).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write a figure here (PNG).
    #[arg(long)]
    pub png: Option<PathBuf>,
}

fn parse_case(s: &str) -> Result<Case, String> {
    Case::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Case::ALL.iter().map(|c| c.name()).collect();
        format!("unknown case {s:?}; expected one of {}", names.join(", "))
    })
}

/// The JSON line printed by `bridge sim dc-motor`.
#[derive(Debug, Clone, Serialize)]
pub struct DcMotorReport {
    /// Case name.
    pub case: &'static str,
    /// Simulated time (s).
    pub seconds: f64,
    /// Start of the metrics window (s).
    pub from: f64,
    /// Metrics over `t ≥ from`.
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// Runs a `bridge sim` subcommand; prints its JSON line on standard output.
pub fn run(cmd: &SimCommand) -> anyhow::Result<()> {
    match cmd {
        SimCommand::DcMotor(args) => {
            let report = dc_motor(args)?;
            println!("{}", serde_json::to_string(&report)?);
            Ok(())
        }
    }
}

/// Runs one §6 case, writes the requested files and returns the metrics.
pub fn dc_motor(args: &DcMotorArgs) -> anyhow::Result<DcMotorReport> {
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 600.0) {
        bail!("--seconds must be in (0, 600], got {}", args.seconds);
    }
    let setup = args.case.setup();
    let mut samples = Vec::with_capacity((args.seconds / setup.ts) as usize + 2);
    setup.run(args.seconds, |s| samples.push(*s));
    let mut acc = MetricsAccumulator::new(METRICS_FROM, setup.control.e_max);
    for s in &samples {
        acc.push(s);
    }
    if let Some(path) = &args.csv {
        write_csv(path, &samples).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.png {
        write_png(path, &samples, setup.control.e_max)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(DcMotorReport {
        case: args.case.name(),
        seconds: args.seconds,
        from: METRICS_FROM,
        metrics: acc.finish(),
    })
}

/// CSV header of the time series.
pub const CSV_HEADER: &str =
    "t_s,omega_ref_deg_s,omega_deg_s,current_a,e_deg_s,sigma_deg_s,phi_deg_s,active,u_v,u_plus_v";

fn write_csv(path: &Path, samples: &[Sample]) -> anyhow::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    writeln!(w, "{CSV_HEADER}")?;
    for s in samples {
        let c = &s.control;
        writeln!(
            w,
            "{:.4},{},{},{},{},{},{},{},{},{}",
            s.t,
            s.omega_ref,
            s.omega,
            s.current,
            c.error,
            c.sigma,
            c.phi,
            u8::from(c.active),
            c.voltage,
            c.u_plus
        )?;
    }
    w.flush()?;
    Ok(())
}

/// One panel of the figure: a few series over time.
struct Panel<'a> {
    series: Vec<(Vec<(f64, f64)>, RGBColor)>,
    /// Horizontal guide lines (e.g. ±e_max).
    guides: &'a [f64],
}

/// Draws the figure: from top to bottom error with ±e_max, switching gain, σ (light) and φ
/// (dark), pos(φ), voltage, and reference/actual speed (as in paper B figs. 4–6). The plotting
/// backend here has no fonts, so panels carry no text; the CSV header names the columns.
fn write_png(path: &Path, samples: &[Sample], e_max: f64) -> anyhow::Result<()> {
    let pick = |f: &dyn Fn(&Sample) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|s| (s.t, f(s))).collect()
    };
    let dark = RGBColor(0, 60, 160);
    let light = RGBColor(80, 200, 230);
    let red = RGBColor(200, 30, 30);
    let guides_e = [e_max, -e_max, 0.0];
    let panels = [
        Panel {
            series: vec![(pick(&|s| s.control.error), dark)],
            guides: &guides_e,
        },
        Panel {
            series: vec![(pick(&|s| s.control.u_plus), dark)],
            guides: &[0.0],
        },
        Panel {
            series: vec![
                (pick(&|s| s.control.sigma), light),
                (pick(&|s| s.control.phi), dark),
            ],
            guides: &[0.0],
        },
        Panel {
            series: vec![(pick(&|s| f64::from(u8::from(s.control.active))), dark)],
            guides: &[0.0, 1.0],
        },
        Panel {
            series: vec![(pick(&|s| s.control.voltage), dark)],
            guides: &[0.0],
        },
        Panel {
            series: vec![(pick(&|s| s.omega_ref), red), (pick(&|s| s.omega), dark)],
            guides: &[0.0],
        },
    ];
    let t_end = samples.last().map_or(1.0, |s| s.t).max(1e-3);
    let root = BitMapBackend::new(path, (1000, 1200)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels.iter()) {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (pts, _) in &panel.series {
            for &(_, y) in pts {
                if y.is_finite() {
                    lo = lo.min(y);
                    hi = hi.max(y);
                }
            }
        }
        for &g in panel.guides {
            lo = lo.min(g);
            hi = hi.max(g);
        }
        if !(lo.is_finite() && hi.is_finite()) {
            lo = -1.0;
            hi = 1.0;
        }
        let pad = ((hi - lo) * 0.08).max(1e-9);
        let area = area.margin(8, 8, 12, 12);
        area.fill(&RGBColor(248, 248, 248))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let mut chart = ChartBuilder::on(&area)
            .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        for &g in panel.guides {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, g), (t_end, g)],
                    RGBColor(150, 150, 150).stroke_width(1),
                ))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
        for (pts, color) in &panel.series {
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(1)))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
    }
    root.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}
