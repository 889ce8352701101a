//! `bridge plot FILE.mcap --out DIR`: PNG figures of a capture, readable at a glance.
//!
//! Transport runs (`/transport/signals` and `/transport/cycle`) give the analogues of paper B
//! figs. 9–14: constraint functions and activations, tool angles with their bounds, Level 2
//! switching gains with force magnitudes, tool speeds and forces, the 3-D and top-view tool
//! trajectory, and each level's contribution to the commanded joint accelerations.
//!
//! Handover runs (`/handover/cycle`, `hrc.capture.v1.HandoverCycle`) give paper A figs. 4–5: the
//! pose error `pose_error` (m, m, m, rad, rad, rad), ‖σ‖ with the set Ω_σ = {‖σ‖ ≤ ε_σ} (ε_σ
//! from the recorded configuration, eq. 25) and ρ̂, with the grasp and release phases shaded (and,
//! in fig. 4, the placing phase, when the arm heads for `q_place` and not for the hand).
//! Only cycles whose controller ran are drawn; without any, the handover figures are skipped
//! with a message saying so.
//!
//! Text uses DejaVu Sans embedded through plotters' `ab_glyph` backend (no system fonts).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use clap::Args;
use controllers::transport::TransportParams;
use plotters::coord::Shift;
use plotters::prelude::*;
use prost::Message;

use crate::capture::pb;

/// Width of every figure (px).
pub const FIGURE_WIDTH: u32 = 1200;
/// Height of one panel (px); a figure is `TITLE_HEIGHT + panels × PANEL_HEIGHT` high.
pub const PANEL_HEIGHT: u32 = 230;
/// Height of a figure's title strip (px).
pub const TITLE_HEIGHT: u32 = 40;

/// The handover channel the handover figures read.
pub const HANDOVER_CYCLE: &str = "/handover/cycle";

/// Options of `bridge plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// The capture to plot.
    pub file: PathBuf,
    /// Directory for the PNG files (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// What `bridge plot` wrote and what it skipped.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct PlotReport {
    /// PNG files written, with their pixel size.
    pub figures: Vec<(PathBuf, u32, u32)>,
    /// Figure groups not drawn, each with the reason (missing channels or keys).
    pub skipped: Vec<String>,
}

/// Named time series (t in s from the first record).
type SeriesMap = BTreeMap<String, Vec<(f64, f64)>>;

/// The commands of one cycle whose controller ran.
#[derive(Debug)]
struct Commanded {
    /// Time (s).
    t: f64,
    /// `q̈_c` (rad/s²).
    ddq: Vec<f64>,
    /// `q̇_c` (rad/s).
    dq: Vec<f64>,
}

/// What the figures are drawn from.
#[derive(Debug, Default)]
struct CaptureData {
    transport: SeriesMap,
    handover: SeriesMap,
    /// Cycles with a controller output.
    commands: Vec<Commanded>,
    config_toml: Option<String>,
}

fn load(bytes: &[u8]) -> Result<CaptureData> {
    let stream = mcap::MessageStream::new(bytes).context("not an MCAP file")?;
    let mut t0: Option<u64> = None;
    let mut raw_signals: Vec<(u64, pb::Signals)> = Vec::new();
    let mut handover: Vec<pb::HandoverCycle> = Vec::new();
    let mut cycles: Vec<pb::TransportCycle> = Vec::new();
    let mut data = CaptureData::default();
    for m in stream {
        let Ok(m) = m else { break };
        match m.channel.topic.as_str() {
            "/transport/signals" => {
                let s = pb::Signals::decode(&m.data[..]).context("decoding Signals")?;
                t0 = Some(t0.map_or(s.monotonic_ns, |t| t.min(s.monotonic_ns)));
                raw_signals.push((s.monotonic_ns, s));
            }
            HANDOVER_CYCLE => {
                let c =
                    pb::HandoverCycle::decode(&m.data[..]).context("decoding a handover cycle")?;
                t0 = Some(t0.map_or(c.monotonic_ns, |t| t.min(c.monotonic_ns)));
                if c.controller_ran {
                    handover.push(c);
                }
            }
            "/transport/cycle" => {
                let c = pb::TransportCycle::decode(&m.data[..]).context("decoding a cycle")?;
                t0 = Some(t0.map_or(c.monotonic_ns, |t| t.min(c.monotonic_ns)));
                cycles.push(c);
            }
            "/run_info" => {
                if let Ok(i) = pb::RunInfo::decode(&m.data[..]) {
                    data.config_toml = Some(i.config_toml);
                }
            }
            _ => {}
        }
    }
    let t0 = t0.unwrap_or(0);
    let secs = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    raw_signals.sort_by_key(|(t, _)| *t);
    for (t, s) in raw_signals {
        for (k, v) in s.values {
            data.transport.entry(k).or_default().push((secs(t), v));
        }
    }
    handover.sort_by_key(|c| c.monotonic_ns);
    for c in handover {
        let t = secs(c.monotonic_ns);
        let mut put = |k: String, v: f64| data.handover.entry(k).or_default().push((t, v));
        for (i, v) in c.pose_error.iter().enumerate().take(6) {
            put(format!("pose_error[{i}]"), *v);
        }
        put("sigma_norm".to_owned(), c.sigma_norm);
        put("rho_hat".to_owned(), c.rho_hat);
        let grasping = matches!(c.phase.as_str(), "grasp" | "release");
        put("grasping".to_owned(), f64::from(u8::from(grasping)));
        // Placing at q_place: the error to the hand is not what the controller tracks then.
        put(
            "placing".to_owned(),
            f64::from(u8::from(c.phase == "place")),
        );
    }
    cycles.sort_by_key(|c| c.monotonic_ns);
    for c in cycles {
        if c.controller_ran {
            data.commands.push(Commanded {
                t: secs(c.monotonic_ns),
                ddq: c.ddq_command,
                dq: c.dq_command,
            });
        }
    }
    Ok(data)
}

/// One line of a panel.
struct Line {
    label: String,
    pts: Vec<(f64, f64)>,
    color: RGBColor,
    dashed: bool,
}

/// A shaded band of a panel: `[lo, hi]` over the whole time axis, or time intervals.
enum Shade {
    /// Horizontal band between two values (e.g. Ω_σ).
    Band(f64, f64, RGBColor),
    /// Vertical stripes over time intervals (e.g. grasp transients).
    Intervals(Vec<(f64, f64)>, RGBColor),
}

/// One panel: a title, a y label, lines, and optional shading.
struct Panel {
    title: String,
    y_label: String,
    lines: Vec<Line>,
    shades: Vec<Shade>,
}

impl Panel {
    fn new(title: &str, y_label: &str) -> Self {
        Self {
            title: title.to_owned(),
            y_label: y_label.to_owned(),
            lines: Vec::new(),
            shades: Vec::new(),
        }
    }

    fn line(mut self, label: &str, pts: Vec<(f64, f64)>, color: RGBColor) -> Self {
        self.lines.push(Line {
            label: label.to_owned(),
            pts,
            color,
            dashed: false,
        });
        self
    }

    fn dashed(mut self, label: &str, pts: Vec<(f64, f64)>, color: RGBColor) -> Self {
        self.lines.push(Line {
            label: label.to_owned(),
            pts,
            color,
            dashed: true,
        });
        self
    }

    /// A horizontal guide at `y` over `[t0, t1]`.
    fn guide(self, label: &str, y: f64, span: (f64, f64), color: RGBColor) -> Self {
        self.dashed(label, vec![(span.0, y), (span.1, y)], color)
    }
}

const DARK_BLUE: RGBColor = RGBColor(20, 40, 160);
const LIGHT_CYAN: RGBColor = RGBColor(80, 200, 230);
const DARK_RED: RGBColor = RGBColor(200, 30, 30);
const DARK_GREEN: RGBColor = RGBColor(20, 140, 40);
const GREY: RGBColor = RGBColor(110, 110, 110);
const ORANGE: RGBColor = RGBColor(230, 130, 0);
const PURPLE: RGBColor = RGBColor(140, 40, 160);
const JOINT_COLORS: [RGBColor; 7] = [
    DARK_BLUE, DARK_RED, DARK_GREEN, ORANGE, PURPLE, LIGHT_CYAN, GREY,
];

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e:?}")
}

fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        )
        .map_err(|_| anyhow!("the embedded DejaVu Sans font did not load"));
    });
    result
}

fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi.is_finite()) || (hi - lo == 0.0 && hi == 0.0) {
        return (-1.0, 1.0);
    }
    // A flat series still gets a readable axis: at least ±1 % of its magnitude.
    let pad = ((hi - lo) * 0.08)
        .max(0.01 * hi.abs().max(lo.abs()))
        .max(1e-9);
    (lo - pad, hi + pad)
}

fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, p: &Panel, t_end: f64) -> Result<()> {
    let mut ys: Vec<f64> = p
        .lines
        .iter()
        .flat_map(|l| l.pts.iter().map(|q| q.1))
        .collect();
    for s in &p.shades {
        if let Shade::Band(lo, hi, _) = s {
            ys.extend([*lo, *hi]);
        }
    }
    let (lo, hi) = range_of(ys.into_iter());
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 17))
        .margin(6)
        .x_label_area_size(28)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 12))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for s in &p.shades {
        match s {
            Shade::Band(a, b, c) => {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(0.0, *a), (t_end, *b)],
                        c.mix(0.35).filled(),
                    )))
                    .map_err(err)?;
            }
            Shade::Intervals(iv, c) => {
                chart
                    .draw_series(
                        iv.iter().map(|(a, b)| {
                            Rectangle::new([(*a, lo), (*b, hi)], c.mix(0.35).filled())
                        }),
                    )
                    .map_err(err)?;
            }
        }
    }
    for l in &p.lines {
        let style = l.color.stroke_width(if l.dashed { 1 } else { 2 });
        let color = l.color;
        let drawn = if l.dashed {
            chart.draw_series(DashedLineSeries::new(l.pts.iter().copied(), 8, 5, style))
        } else {
            chart.draw_series(LineSeries::new(l.pts.iter().copied(), style))
        }
        .map_err(err)?;
        if !l.label.is_empty() {
            let width = if l.dashed { 1 } else { 2 };
            drawn.label(l.label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(width))
            });
        }
    }
    if p.lines.iter().any(|l| !l.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.85))
            .border_style(GREY)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

fn figure_size(panels: usize) -> (u32, u32) {
    (
        FIGURE_WIDTH,
        TITLE_HEIGHT + PANEL_HEIGHT * panels.max(1) as u32,
    )
}

fn draw_figure(path: &Path, title: &str, panels: &[Panel], t_end: f64) -> Result<(u32, u32)> {
    let size = figure_size(panels.len());
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    for (area, p) in root
        .split_evenly((panels.len().max(1), 1))
        .iter()
        .zip(panels)
    {
        draw_panel(area, p, t_end)?;
    }
    root.present()
        .map_err(err)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(size)
}

fn get(m: &SeriesMap, k: &str) -> Vec<(f64, f64)> {
    m.get(k).cloned().unwrap_or_default()
}

fn map_pts(pts: &[(f64, f64)], f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
    pts.iter().map(|&(t, v)| (t, f(v))).collect()
}

/// Time derivative by central differences (forward/backward at the ends).
fn derivative(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let n = pts.len();
    (0..n)
        .filter_map(|i| {
            let a = pts.get(i.saturating_sub(1))?;
            let b = pts.get((i + 1).min(n - 1))?;
            let t = pts.get(i)?.0;
            let dt = b.0 - a.0;
            (dt > 0.0).then(|| (t, (b.1 - a.1) / dt))
        })
        .collect()
}

/// Wraps an angle difference into (−π, π].
fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

fn norm3(m: &SeriesMap, key: &str) -> Vec<(f64, f64)> {
    let x = get(m, &format!("{key}[0]"));
    let y = get(m, &format!("{key}[1]"));
    let z = get(m, &format!("{key}[2]"));
    x.iter()
        .zip(&y)
        .zip(&z)
        .map(|((a, b), c)| (a.0, (a.1 * a.1 + b.1 * b.1 + c.1 * c.1).sqrt()))
        .collect()
}

/// 0/1 activation steps drawn at `base + 0.8·active`.
fn steps(pts: &[(f64, f64)], base: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(pts.len() * 2);
    let mut prev: Option<f64> = None;
    for &(t, v) in pts {
        let y = base + 0.8 * v;
        if let Some(p) = prev
            && p != y
        {
            out.push((t, p));
        }
        out.push((t, y));
        prev = Some(y);
    }
    out
}

fn transport_params(cfg: Option<&str>) -> TransportParams {
    cfg.and_then(|t| crate::config::parse("capture", t).ok())
        .and_then(|c| c.transport().copied())
        .unwrap_or_default()
}

fn handover_params(cfg: Option<&str>) -> controllers::handover::HandoverParams {
    cfg.and_then(|t| crate::config::parse("capture", t).ok())
        .and_then(|c| c.handover().cloned())
        .unwrap_or_default()
}

/// Paper B figs. 9–14 (analogues) from a transport capture.
fn transport_figures(d: &CaptureData, out: &Path, report: &mut PlotReport) -> Result<()> {
    let s = &d.transport;
    if s.is_empty() {
        report.skipped.push(
            "transport figures (paper B figs. 9–14): no /transport/signals channel".to_owned(),
        );
        return Ok(());
    }
    let needed = [
        "sigma1[0]",
        "phi1[0]",
        "sigma2[0]",
        "phi2[0]",
        "active1[0]",
        "active2[0]",
        "rpy[0]",
        "position[0]",
        "force[0]",
        "w2bar[0]",
        "level1_ddq_norm",
    ];
    let missing: Vec<&str> = needed
        .iter()
        .copied()
        .filter(|k| s.get(*k).is_none_or(Vec::is_empty))
        .collect();
    if !missing.is_empty() {
        report.skipped.push(format!(
            "transport figures (paper B figs. 9–14): /transport/signals is missing {}",
            missing.join(", ")
        ));
        return Ok(());
    }
    let p = transport_params(d.config_toml.as_deref());
    let t_end = s
        .values()
        .filter_map(|v| v.last().map(|x| x.0))
        .fold(1e-3, f64::max);
    let span = (0.0, t_end);
    let deg = |v: f64| v.to_degrees();
    let figures = std::cell::RefCell::new(Vec::new());
    let put = |name: &str, title: &str, panels: &[Panel]| -> Result<()> {
        let path = out.join(name);
        let (w, h) = draw_figure(&path, title, panels, t_end)?;
        figures.borrow_mut().push((path, w, h));
        Ok(())
    };
    let put_done = |path: PathBuf, size: (u32, u32)| {
        figures.borrow_mut().push((path, size.0, size.1));
    };

    // Fig. 9: constraint functions σ (light cyan) and φ (dark blue), and activations.
    let names1 = ["roll α", "pitch β", "yaw γ"];
    let mut fig9 = Vec::new();
    for (i, n) in names1.iter().enumerate() {
        fig9.push(
            Panel::new(&format!("Level 1, {n}: σ₁ and φ₁"), "rad")
                .line("σ", get(s, &format!("sigma1[{i}]")), LIGHT_CYAN)
                .line("φ", get(s, &format!("phi1[{i}]")), DARK_BLUE)
                .guide("", 0.0, span, GREY),
        );
    }
    let names2 = ["linear force", "yaw torque"];
    for (i, n) in names2.iter().enumerate() {
        fig9.push(
            Panel::new(
                &format!("Level 2, {n}: σ₂ and φ₂"),
                if i == 0 { "N" } else { "N·m" },
            )
            .line("σ", get(s, &format!("sigma2[{i}]")), LIGHT_CYAN)
            .line("φ", get(s, &format!("phi2[{i}]")), DARK_BLUE)
            .guide("", 0.0, span, GREY),
        );
    }
    let mut act = Panel::new(
        "Active constraints (a step up from each base line = active)",
        "constraint",
    );
    for (i, n) in names1.iter().enumerate() {
        act = act.line(
            &format!("L1 {n}"),
            steps(&get(s, &format!("active1[{i}]")), i as f64),
            JOINT_COLORS[i],
        );
    }
    for (i, n) in names2.iter().enumerate() {
        act = act.line(
            &format!("L2 {n}"),
            steps(&get(s, &format!("active2[{i}]")), (3 + i) as f64),
            JOINT_COLORS[3 + i],
        );
    }
    fig9.push(act);
    put(
        "fig09_constraints.png",
        "Constraint functions and activations (paper B fig. 9)",
        &fig9,
    )?;

    // Fig. 10: tool angles with bounds (continuous) and references (dashed), degrees.
    let flat = |y: f64| vec![(0.0, y), (t_end, y)];
    let dev = |k: usize, reference: f64| {
        map_pts(&get(s, &format!("rpy[{k}]")), |v| deg(wrap(v - reference)))
    };
    let fig10 = [
        Panel::new("Roll α and pitch β: deviation from the reference", "deg")
            .line("α − α_ref", dev(0, p.roll.reference), DARK_BLUE)
            .line("β − β_ref", dev(1, p.pitch.reference), DARK_RED)
            .line("α bound", flat(deg(p.roll.max_deviation)), GREY)
            .line("", flat(-deg(p.roll.max_deviation)), GREY)
            .line("β bound", flat(deg(p.pitch.max_deviation)), ORANGE)
            .line("", flat(-deg(p.pitch.max_deviation)), ORANGE)
            .guide("reference", 0.0, span, GREY),
        Panel::new("Yaw γ (tracks the operator's torque)", "deg").line(
            "γ",
            map_pts(&get(s, "rpy[2]"), deg),
            DARK_GREEN,
        ),
    ];
    put(
        "fig10_tool_angles.png",
        "Tool angles with bounds (paper B fig. 10)",
        &fig10,
    )?;

    // Fig. 11: switching gains W̄₂·u₂⁺, force magnitudes with thresholds, activations.
    let f_l = norm3(s, "force");
    let f_g = map_pts(&get(s, "force[5]"), f64::abs);
    let fig11 = [
        Panel::new("Switching gain u⁺₂,₁ = W̄₂,₁·u₂⁺ (linear force)", "m/s²").line(
            "u⁺₂,₁",
            map_pts(&get(s, "w2bar[0]"), |w| w * p.u2_plus),
            DARK_BLUE,
        ),
        Panel::new("Linear force magnitude |F_l|", "N")
            .line("|F_l|", f_l.clone(), DARK_RED)
            .guide("F_l0", p.f_l0, span, GREY),
        Panel::new("Switching gain u⁺₂,₂ = W̄₂,₂·u₂⁺ (yaw torque)", "rad/s²").line(
            "u⁺₂,₂",
            map_pts(&get(s, "w2bar[1]"), |w| w * p.u2_plus),
            DARK_BLUE,
        ),
        Panel::new("Yaw torque magnitude |F_γ|", "N·m")
            .line("|F_γ|", f_g.clone(), DARK_RED)
            .guide("F_γ0", p.f_gamma0, span, GREY),
        Panel::new("Level 2 activations (a step up = active)", "active")
            .line("force", steps(&get(s, "active2[0]"), 0.0), DARK_BLUE)
            .line("torque", steps(&get(s, "active2[1]"), 1.0), DARK_RED),
    ];
    put(
        "fig11_switching_gains.png",
        "Level 2 switching gains, force magnitudes and activations (paper B fig. 11)",
        &fig11,
    )?;

    // Fig. 12: tool speeds (finite differences of the recorded pose) and force magnitudes.
    let fig12 = [
        Panel::new("Linear velocities", "m/s")
            .line("ẋ", derivative(&get(s, "position[0]")), DARK_BLUE)
            .line("ẏ", derivative(&get(s, "position[1]")), DARK_RED)
            .line("ż", derivative(&get(s, "position[2]")), DARK_GREEN),
        Panel::new("Linear force magnitude", "N")
            .line("|F_l|", f_l, DARK_RED)
            .guide("F_l0", p.f_l0, span, GREY),
        Panel::new("Angular velocities", "rad/s")
            .line(
                "α̇",
                derivative(&map_pts(&get(s, "rpy[0]"), |a| wrap(a - p.roll.reference))),
                DARK_BLUE,
            )
            .line("β̇", derivative(&get(s, "rpy[1]")), DARK_RED)
            .dashed("γ̇", derivative(&get(s, "rpy[2]")), MAGENTA),
        Panel::new("Torque magnitude about Z", "N·m")
            .line("|F_γ|", f_g, DARK_RED)
            .guide("F_γ0", p.f_gamma0, span, GREY),
    ];
    put(
        "fig12_speeds_forces.png",
        "Tool speeds and force magnitudes (paper B fig. 12)",
        &fig12,
    )?;

    // Fig. 13: 3-D and top-view trajectory.
    let xs = get(s, "position[0]");
    let ys = get(s, "position[1]");
    let zs = get(s, "position[2]");
    let traj: Vec<(f64, f64, f64)> = xs
        .iter()
        .zip(&ys)
        .zip(&zs)
        .map(|((x, y), z)| (x.1, y.1, z.1))
        .collect();
    let path = out.join("fig13_trajectory.png");
    let size = trajectory_figure(&path, &traj)?;
    put_done(path, size);

    // Fig. 14: each level's contribution, commanded accelerations and velocities.
    let mut fig14 = Vec::new();
    for l in 1..=4 {
        fig14.push(
            Panel::new(
                &format!("Level {l} contribution ‖q̈_c,{l} − q̈_c,{}‖", l - 1),
                "rad/s²",
            )
            .line(
                "norm",
                get(s, &format!("level{l}_ddq_norm")),
                JOINT_COLORS[l - 1],
            ),
        );
    }
    let mut ddq = Panel::new("Commanded joint accelerations q̈_c", "rad/s²");
    let mut dq = Panel::new(
        "Commanded joint velocities q̇_c (sent to the robot)",
        "rad/s",
    );
    for (j, color) in JOINT_COLORS.iter().enumerate() {
        let ddq_j: Vec<(f64, f64)> = d
            .commands
            .iter()
            .filter_map(|c| c.ddq.get(j).map(|v| (c.t, *v)))
            .collect();
        let dq_j: Vec<(f64, f64)> = d
            .commands
            .iter()
            .filter_map(|c| c.dq.get(j).map(|v| (c.t, *v)))
            .collect();
        ddq = ddq.line(&format!("j{j}"), ddq_j, *color);
        dq = dq.line(&format!("j{j}"), dq_j, *color);
    }
    fig14.push(ddq);
    fig14.push(dq);
    put(
        "fig14_level_contributions.png",
        "Control actions: each level's contribution (paper B fig. 14)",
        &fig14,
    )?;
    report.figures.extend(figures.into_inner());
    Ok(())
}

fn trajectory_figure(path: &Path, traj: &[(f64, f64, f64)]) -> Result<(u32, u32)> {
    let size = (FIGURE_WIDTH, 600);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            "Tool trajectory: 3-D and top view (paper B fig. 13)",
            ("sans-serif", 22),
        )
        .map_err(err)?;
    let (left, right) = root.split_horizontally(FIGURE_WIDTH / 2);
    let rx = range_of(traj.iter().map(|p| p.0));
    let ry = range_of(traj.iter().map(|p| p.1));
    let rz = range_of(traj.iter().map(|p| p.2));
    let start = traj.first().copied().unwrap_or_default();
    let end = traj.last().copied().unwrap_or_default();

    let mut c3 = ChartBuilder::on(&left)
        .caption("3-D view (m)", ("sans-serif", 17))
        .margin(10)
        .build_cartesian_3d(rx.0..rx.1, rz.0..rz.1, ry.0..ry.1)
        .map_err(err)?;
    c3.configure_axes()
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(err)?;
    c3.draw_series(LineSeries::new(
        traj.iter().map(|p| (p.0, p.2, p.1)),
        // Width 1: plotters' wide-line joins spike at sharp reversals.
        DARK_BLUE.stroke_width(1),
    ))
    .map_err(err)?;
    c3.draw_series(std::iter::once(Circle::new(
        (start.0, start.2, start.1),
        7,
        DARK_GREEN.filled(),
    )))
    .map_err(err)?;
    c3.draw_series(std::iter::once(Circle::new(
        (end.0, end.2, end.1),
        7,
        MAGENTA.filled(),
    )))
    .map_err(err)?;

    let mut top = ChartBuilder::on(&right)
        .caption("Top view (start ●, end ■)", ("sans-serif", 17))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(rx.0..rx.1, ry.0..ry.1)
        .map_err(err)?;
    top.configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    top.draw_series(LineSeries::new(
        traj.iter().map(|p| (p.0, p.1)),
        DARK_BLUE.stroke_width(1),
    ))
    .map_err(err)?;
    top.draw_series(std::iter::once(Circle::new(
        (start.0, start.1),
        7,
        DARK_GREEN.filled(),
    )))
    .map_err(err)?;
    let (dx, dy) = ((rx.1 - rx.0) * 0.01, (ry.1 - ry.0) * 0.01);
    top.draw_series(std::iter::once(Rectangle::new(
        [(end.0 - dx, end.1 - dy), (end.0 + dx, end.1 + dy)],
        MAGENTA.filled(),
    )))
    .map_err(err)?;
    root.present().map_err(err)?;
    Ok(size)
}

/// Intervals where `flag` is 1.
fn intervals(flag: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for &(t, v) in flag {
        match (v > 0.5, start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                out.push((s, t));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(last)) = (start, flag.last()) {
        out.push((s, last.0));
    }
    out
}

/// Paper A figs. 4–5 from a handover capture.
fn handover_figures(d: &CaptureData, out: &Path, report: &mut PlotReport) -> Result<()> {
    let s = &d.handover;
    if s.is_empty() {
        report.skipped.push(format!(
            "handover figures (paper A figs. 4–5): no {HANDOVER_CYCLE} cycle with a controller output"
        ));
        return Ok(());
    }
    if s.get("pose_error[5]").is_none_or(Vec::is_empty) {
        report.skipped.push(format!(
            "handover figures (paper A figs. 4–5): {HANDOVER_CYCLE} has no 6-D pose_error"
        ));
        return Ok(());
    }
    let t_end = s
        .values()
        .filter_map(|v| v.last().map(|x| x.0))
        .fold(1e-3, f64::max);
    let grasp = intervals(&get(s, "grasping"));
    let yellow = RGBColor(250, 220, 60);
    let mut pos = Panel::new("Position error", "m");
    let mut ori = Panel::new("Orientation error", "rad");
    for (i, n) in ["x", "y", "z"].iter().enumerate() {
        pos = pos.line(n, get(s, &format!("pose_error[{i}]")), JOINT_COLORS[i]);
        ori = ori.line(
            &format!("θ{n}"),
            get(s, &format!("pose_error[{}]", i + 3)),
            JOINT_COLORS[i],
        );
    }
    let placing = intervals(&get(s, "placing"));
    let grey = RGBColor(190, 190, 190);
    for p in [&mut pos, &mut ori] {
        p.shades.push(Shade::Intervals(placing.clone(), grey));
        p.shades.push(Shade::Intervals(grasp.clone(), yellow));
    }
    let path = out.join("handover_fig04_pose_error.png");
    let (w, h) = draw_figure(
        &path,
        "Pose error to the hand; yellow: grasp transients; grey: placing at q_place (paper A fig. 4)",
        &[pos, ori],
        t_end,
    )?;
    report.figures.push((path, w, h));

    let radius = handover_params(d.config_toml.as_deref()).aism.eps_sigma;
    let mut sigma = Panel::new("‖σ‖; green: the set Ω_σ = {‖σ‖ ≤ ε_σ} (eq. 25)", "‖σ‖").line(
        "‖σ‖",
        get(s, "sigma_norm"),
        DARK_BLUE,
    );
    sigma
        .shades
        .push(Shade::Band(0.0, radius, RGBColor(120, 210, 120)));
    sigma.shades.push(Shade::Intervals(grasp.clone(), yellow));
    let mut rho = Panel::new("Discontinuous gain ρ̂", "ρ̂").line("ρ̂", get(s, "rho_hat"), DARK_RED);
    rho.shades.push(Shade::Intervals(grasp, yellow));
    let path = out.join("handover_fig05_sigma_rho.png");
    let (w, h) = draw_figure(
        &path,
        "Integral sliding variable and discontinuous gain (paper A fig. 5)",
        &[sigma, rho],
        t_end,
    )?;
    report.figures.push((path, w, h));
    Ok(())
}

/// Plots the capture in `bytes` into `out` (created if missing).
pub fn plot_bytes(bytes: &[u8], out: &Path) -> Result<PlotReport> {
    register_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let data = load(bytes)?;
    let mut report = PlotReport::default();
    transport_figures(&data, out, &mut report)?;
    handover_figures(&data, out, &mut report)?;
    Ok(report)
}

/// Reads and plots `path` (the `bridge plot` command).
pub fn plot_file(path: &Path, out: &Path) -> Result<PlotReport> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading capture {}", path.display()))?;
    plot_bytes(&bytes, out).with_context(|| format!("plotting {}", path.display()))
}

impl PlotReport {
    /// The lines `bridge plot` prints.
    pub fn text(&self) -> String {
        let mut s = String::new();
        for (p, w, h) in &self.figures {
            s.push_str(&format!("wrote {} ({w}×{h})\n", p.display()));
        }
        for k in &self.skipped {
            s.push_str(&format!("skipped: {k}\n"));
        }
        s
    }
}
