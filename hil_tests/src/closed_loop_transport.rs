//! Paper B's transport loop closed in process, deterministic, in simulated time: the
//! [`TransportWorld`] stepped at 1 kHz and `controllers::transport` every T_s with the exact
//! elapsed time, fed what `bridge run` feeds it (`bridge/src/experiment/transport/cycle.rs`):
//!
//! - q, q̇ from the latest Sawyer `JointState` (published at `joint_state_rate_hz`, 100 Hz as
//!   Intera's default and the shipped configs), the wrench from the latest Net F/T record
//!   (1 kHz RDT, the world's 73 Hz chain), biased once before the hand grips, with the record
//!   counter as `wrench_seq`;
//! - a cycle that finds the same joint-state sample as the last controller step holds the last
//!   command and the next step's dt covers both periods (the bridge's rule);
//! - the command reaches the robot as a velocity target (the emulator's `JointTarget::Velocity`),
//!   the robot's own dead time and imperfections being the world's.
//!
//! Outcomes are measured as paper B states them, on the world's **true** tool orientation: the
//! largest |α − α_ref|, |β − β_ref| (and |γ − γ_ref| when constrained) over the run.

use controllers::transport::{TransportController, TransportInput, TransportParams};
use drivers::sawyer::JointTarget;
use serde::{Deserialize, Serialize};

use crate::plug::{GripPhase, TransportWorld, TransportWorldConfig};
use crate::world::rng::SimRng;

/// Settings of one closed-loop run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopConfig {
    /// The scene.
    pub world: TransportWorldConfig,
    /// The controller.
    pub params: TransportParams,
    /// World step (s).
    pub world_dt: f64,
    /// Sawyer joint-state publish rate (Hz).
    pub joint_state_rate_hz: f64,
    /// Uniform jitter of the controller's wake-up (± s, at most T_s/2), drawn from `jitter_seed`.
    pub ts_jitter: f64,
    /// Seed of the jitter.
    pub jitter_seed: u64,
    /// Run at most this long (s of world time); the run also ends 8 s after the hand lets go.
    pub max_seconds: f64,
}

impl ClosedLoopConfig {
    /// A run of `params` on `world`, 1 kHz world, 100 Hz joint state, no jitter.
    pub fn new(world: TransportWorldConfig, params: TransportParams) -> Self {
        Self {
            world,
            params,
            world_dt: 0.001,
            joint_state_rate_hz: 100.0,
            ts_jitter: 0.0,
            jitter_seed: 0,
            max_seconds: 400.0,
        }
    }
}

/// What a run measured. Angles in degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopReport {
    /// Largest |α − α_ref|, |β − β_ref|, |γ − γ_ref| on the world's true orientation, every
    /// world step while the hand held the tool (°). γ is reported also when unconstrained.
    pub max_dev_true_deg: [f64; 3],
    /// The same over the 8 s after the hand let go (°).
    pub max_dev_true_after_deg: [f64; 3],
    /// The same on the controller's own angles (from the joint state it was given) (°).
    pub max_dev_ctrl_deg: [f64; 3],
    /// Fraction of controller steps, hand holding, with a Level 1 constraint active.
    pub level1_active: f64,
    /// Fraction of controller steps, hand holding, with a Level 2 constraint active.
    pub level2_active: f64,
    /// The same per constraint: roll, pitch, yaw / force, torque.
    pub level1_active_each: [f64; 3],
    /// See `level1_active_each`.
    pub level2_active_each: [f64; 2],
    /// W̄₂ (force, torque) at the grip, at the let-go and the largest.
    pub w2bar_start: [f64; 2],
    /// See `w2bar_start`.
    pub w2bar_end: [f64; 2],
    /// See `w2bar_start`.
    pub w2bar_max: [f64; 2],
    /// W̄₂(t) at 10 Hz: (time since grip s, W̄_2l, W̄_2γ).
    pub w2bar_trace: Vec<[f64; 3]>,
    /// Median and 95th percentile of the measured linear force magnitude F_l, holding (N).
    pub force_median: f64,
    /// See `force_median`.
    pub force_p95: f64,
    /// Largest hand-to-grip distance while holding (m): how far the tool lagged.
    pub worst_lag: f64,
    /// Extent of the tool's path (max − min of the grip point per axis, m).
    pub extent: [f64; 3],
    /// Smallest distance of a joint to its position limit (rad).
    pub joint_margin: f64,
    /// Largest |q̇_c| entry commanded (rad/s).
    pub max_command: f64,
    /// The hand let go (the path ended).
    pub let_go: bool,
    /// Seconds from let-go until the tool's speed over 0.2 s windows stays below 5 mm/s
    /// (`bridge demo`'s rule; None: never within the 8 s watched).
    pub rest_after_s: Option<f64>,
    /// Controller steps and steps that held the last command (same joint-state sample).
    pub steps: u64,
    /// See `steps`.
    pub held_steps: u64,
    /// Largest |d_c| the world applied (rad/s²).
    pub max_disturbance: f64,
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * p).round() as usize;
    v[i]
}

/// Runs one closed loop to the end (the hand let go + 3 s, or `max_seconds`).
pub fn run(cfg: &ClosedLoopConfig) -> ClosedLoopReport {
    let p = cfg.params;
    let mut world = TransportWorld::new(cfg.world.clone());
    let mut ctl = TransportController::new(p);
    let mut jitter = SimRng::new(cfg.jitter_seed ^ 0x7157_7E12);
    let ts = p.ts;
    let h = cfg.world_dt;
    let state_period = 1.0 / cfg.joint_state_rate_hz;
    let limits = controllers::model::sawyer::limits();
    let refs = [p.roll.reference, p.pitch.reference, p.yaw.reference];

    // The published joint state: (sample index, q, dq).
    let mut js = (0u64, *world.sawyer().q(), *world.sawyer().dq());
    let mut next_state = 0.0;
    let mut ft_seq = 0u64;
    // The run biases the sensor before the hand grips (bias_on_start).
    let bias = world.reading();
    let mut target = JointTarget::Velocity([0.0; 7]);
    let mut last_step: Option<(u64, [f64; 7])> = None;
    let mut prev_step_time: Option<f64> = None;
    let mut next_tick = ts;
    let mut tick_time = next_tick;

    let mut r = ClosedLoopReport {
        max_dev_true_deg: [0.0; 3],
        max_dev_true_after_deg: [0.0; 3],
        max_dev_ctrl_deg: [0.0; 3],
        level1_active: 0.0,
        level2_active: 0.0,
        level1_active_each: [0.0; 3],
        level2_active_each: [0.0; 2],
        w2bar_start: p.w2bar,
        w2bar_end: p.w2bar,
        w2bar_max: p.w2bar,
        w2bar_trace: Vec::new(),
        force_median: 0.0,
        force_p95: 0.0,
        worst_lag: 0.0,
        extent: [0.0; 3],
        joint_margin: f64::INFINITY,
        max_command: 0.0,
        let_go: false,
        rest_after_s: None,
        steps: 0,
        held_steps: 0,
        max_disturbance: 0.0,
    };
    let (mut n_hold, mut n1, mut n2) = (0u64, 0u64, 0u64);
    let (mut n1e, mut n2e) = ([0u64; 3], [0u64; 2]);
    let mut forces = Vec::new();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut next_w2_trace = 0.0;
    let mut w2_started = false;
    let n_world = (cfg.max_seconds / h).ceil() as u64;
    for k in 1..=n_world {
        world.step(h, &target);
        let now = k as f64 * h;
        ft_seq += 1;
        if now + 1e-9 >= next_state {
            js = (js.0 + 1, *world.sawyer().q(), *world.sawyer().dq());
            next_state += state_period;
        }
        let holding = matches!(world.phase(), GripPhase::Holding(_));
        let since_grip = match world.phase() {
            GripPhase::Holding(t) => Some(now - t),
            _ => None,
        };
        // True orientation and path, every world step while the hand holds and after it.
        if holding || matches!(world.phase(), GripPhase::LetGo(_)) {
            let pose = world.sensor_pose();
            let rpy =
                controllers::model::rpy_from_rotation(pose.rotation.to_rotation_matrix().matrix());
            for (i, a) in [rpy.x, rpy.y, rpy.z].iter().enumerate() {
                let d = wrap(a - refs[i]).abs().to_degrees();
                let m = if holding {
                    &mut r.max_dev_true_deg[i]
                } else {
                    &mut r.max_dev_true_after_deg[i]
                };
                *m = m.max(d);
            }
            let q = world.sawyer().q();
            for j in 0..7 {
                r.joint_margin = r
                    .joint_margin
                    .min(q[j] - limits.q_min[j])
                    .min(limits.q_max[j] - q[j]);
            }
            r.max_disturbance = r.max_disturbance.max(world.sawyer().disturbance().amax());
        }
        if holding && let Some(op) = world.operator() {
            let grip = world.trace().last().map(|s| s.grip);
            if let Some(g) = grip {
                for i in 0..3 {
                    lo[i] = lo[i].min(g[i]);
                    hi[i] = hi[i].max(g[i]);
                }
                let hand = op.arm_hand().map_or(op.hand().0, |a| a.0);
                let d =
                    ((hand.x - g[0]).powi(2) + (hand.y - g[1]).powi(2) + (hand.z - g[2]).powi(2))
                        .sqrt();
                r.worst_lag = r.worst_lag.max(d);
            }
        }
        if let GripPhase::LetGo(t) = world.phase() {
            r.let_go = true;
            if now > t + 8.0 {
                break;
            }
        }
        if now + 1e-9 < tick_time {
            continue;
        }
        // Controller cycle (the bridge's TransportLoop::step).
        let dt = prev_step_time.map_or(ts, |t0| now - t0);
        let held = matches!(last_step, Some((seq, _)) if seq == js.0);
        let command = if let (true, Some((_, c))) = (held, last_step) {
            r.held_steps += 1;
            c
        } else {
            prev_step_time = Some(now);
            let w = world.reading() - bias;
            let out = ctl.step(&TransportInput {
                dt,
                q: js.1,
                dq: js.2,
                wrench: [w[0], w[1], w[2], w[3], w[4], w[5]],
                wrench_seq: Some(ft_seq),
            });
            r.steps += 1;
            let d = out.diagnostics;
            if holding {
                for (m, (a, rf)) in r.max_dev_ctrl_deg.iter_mut().zip(d.rpy.iter().zip(&refs)) {
                    *m = m.max(wrap(a - rf).abs().to_degrees());
                }
            }
            if holding {
                n_hold += 1;
                n1 += u64::from(d.active1.iter().any(|&a| a));
                n2 += u64::from(d.active2.iter().any(|&a| a));
                for (n, a) in n1e.iter_mut().zip(d.active1) {
                    *n += u64::from(a);
                }
                for (n, a) in n2e.iter_mut().zip(d.active2) {
                    *n += u64::from(a);
                }
                let f = (d.force[0].powi(2) + d.force[1].powi(2) + d.force[2].powi(2)).sqrt();
                forces.push(f);
                if !w2_started {
                    r.w2bar_start = d.w2bar;
                    w2_started = true;
                }
                r.w2bar_end = d.w2bar;
                for i in 0..2 {
                    r.w2bar_max[i] = r.w2bar_max[i].max(d.w2bar[i]);
                }
                if let Some(s) = since_grip
                    && s + 1e-9 >= next_w2_trace
                {
                    r.w2bar_trace.push([s, d.w2bar[0], d.w2bar[1]]);
                    next_w2_trace += 0.1;
                }
            }
            let c: [f64; 7] = out.dq_command.into();
            last_step = Some((js.0, c));
            c
        };
        r.max_command = command.iter().fold(r.max_command, |m, x| m.max(x.abs()));
        target = JointTarget::Velocity(command);
        next_tick += ts;
        let j = if cfg.ts_jitter > 0.0 {
            jitter
                .range(-cfg.ts_jitter, cfg.ts_jitter)
                .clamp(-ts / 2.0, ts / 2.0)
        } else {
            0.0
        };
        tick_time = next_tick + j;
    }
    let frac = |n: u64| {
        if n_hold > 0 {
            n as f64 / n_hold as f64
        } else {
            0.0
        }
    };
    r.level1_active = frac(n1);
    r.level2_active = frac(n2);
    r.level1_active_each = n1e.map(frac);
    r.level2_active_each = n2e.map(frac);
    r.force_p95 = percentile(&mut forces, 0.95);
    r.force_median = percentile(&mut forces, 0.5);
    for i in 0..3 {
        r.extent[i] = if hi[i] >= lo[i] { hi[i] - lo[i] } else { 0.0 };
    }
    if let GripPhase::LetGo(t0) = world.phase() {
        let after: Vec<_> = world.trace().iter().filter(|s| s.time >= t0).collect();
        let dist = |a: &[f64; 3], b: &[f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let mut speeds = Vec::new();
        let mut a = 0;
        for b in &after {
            while a + 1 < after.len() && b.time - after[a + 1].time >= 0.2 {
                a += 1;
            }
            let span = b.time - after[a].time;
            if span >= 0.2 {
                speeds.push((b.time - t0, dist(&after[a].grip, &b.grip) / span));
            }
        }
        r.rest_after_s = match speeds.iter().rposition(|(_, v)| *v >= 0.005) {
            None => speeds.first().map(|s| s.0),
            Some(i) => speeds.get(i + 1).map(|s| s.0),
        };
    }
    r
}

/// Median and worst (largest) of `v`.
pub fn median_worst(v: &[f64]) -> (f64, f64) {
    let mut s = v.to_vec();
    let med = percentile(&mut s, 0.5);
    (med, s.last().copied().unwrap_or(f64::NAN))
}
