//! The scripted human, seeded: the handover partner of paper A and the guiding hand of paper B.
//!
//! - [`HandoverOperator`]: the hand waits at p_h, turns, offers an object, and takes it back where
//!   the robot places it; it outputs what an MTw on the back of the hand would report
//!   ([`HandSample`]: Euler angles relative to the calibration frame as in paper A eq. (18),
//!   angular rate and specific force in sensor axes) and hands objects to a [`PandaWorld`].
//! - [`TransportOperator`]: a hand coupled to the tool by springs (paper B eq. (32),
//!   F = K_s·Δs, with a torsional spring for the yaw twist) walking a scripted path.
//! - [`SensorModel`]: seeded noise plus the first-order 73 Hz low-pass of the sensor
//!   electronics (paper B §8.2 i).
//!
//! Every trajectory is an analytic function of time (minimum-jerk segments plus a tremor made
//! of seeded sinusoids), so velocities and accelerations are exact, not differentiated.

use std::sync::Arc;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::hand_replay::HandOrientationReplay;
use super::panda::{GraspObject, PandaWorld};
use super::rng::SimRng;
use super::{Wrench, gravity_vector};

// ------------------------------------------------------------------ trajectory pieces

/// Minimum-jerk profile on s ∈ [0, 1]: (position, d/ds, d²/ds²).
fn min_jerk(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (
        10.0 * s3 - 15.0 * s2 * s2 + 6.0 * s3 * s2,
        30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2,
        60.0 * s - 180.0 * s2 + 120.0 * s3,
    )
}

/// A minimum-jerk move of a 3-vector from `from` (at `t0`) to `to` (at `t1`), constant outside.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Move3 {
    t0: f64,
    t1: f64,
    from: Vector3<f64>,
    to: Vector3<f64>,
}

impl Move3 {
    fn hold(at: Vector3<f64>) -> Self {
        Self {
            t0: 0.0,
            t1: 0.0,
            from: at,
            to: at,
        }
    }

    /// Value, first and second time derivative at `t`.
    fn eval(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let dur = self.t1 - self.t0;
        if dur <= 0.0 || t >= self.t1 {
            return (self.to, Vector3::zeros(), Vector3::zeros());
        }
        if t <= self.t0 {
            return (self.from, Vector3::zeros(), Vector3::zeros());
        }
        let (p, v, a) = min_jerk((t - self.t0) / dur);
        let d = self.to - self.from;
        (self.from + d * p, d * (v / dur), d * (a / (dur * dur)))
    }
}

/// Band-limited tremor: per axis a sum of three sinusoids with seeded frequencies and phases,
/// RMS `rms` per axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Tremor {
    /// (amplitude, angular frequency rad/s, phase rad) per axis and component.
    comps: [[(f64, f64, f64); 3]; 3],
}

impl Tremor {
    fn new(rng: &mut SimRng, rms: f64, f_lo: f64, f_hi: f64) -> Self {
        // Three equal sinusoids of amplitude A have RMS A·sqrt(3/2).
        let amp = rms / 1.5f64.sqrt();
        let mut comps = [[(0.0, 0.0, 0.0); 3]; 3];
        for axis in comps.iter_mut() {
            for c in axis.iter_mut() {
                let f = rng.range(f_lo, f_hi);
                *c = (
                    amp,
                    std::f64::consts::TAU * f,
                    rng.range(0.0, std::f64::consts::TAU),
                );
            }
        }
        Self { comps }
    }

    fn eval(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (mut p, mut v, mut a) = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
        for (i, axis) in self.comps.iter().enumerate() {
            for &(amp, w, ph) in axis {
                let (s, c) = (w * t + ph).sin_cos();
                p[i] += amp * s;
                v[i] += amp * w * c;
                a[i] -= amp * w * w * s;
            }
        }
        (p, v, a)
    }
}

/// Wraps an angle into (−π, π].
fn wrap_pi(a: f64) -> f64 {
    let y = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if y == -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        y
    }
}

/// R = Rz(γ)·Ry(β)·Rx(α) for `e = (α, β, γ)`.
fn rot_zyx(e: &Vector3<f64>) -> Matrix3<f64> {
    (Rotation3::from_axis_angle(&Vector3::z_axis(), e.z)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), e.y)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), e.x))
    .into_inner()
}

/// Body-axes angular velocity of R = Rz(γ)Ry(β)Rx(α) for Euler rates `de`:
/// ω = (α̇ − γ̇ sβ, β̇ cα + γ̇ sα cβ, −β̇ sα + γ̇ cα cβ).
fn body_rate_zyx(e: &Vector3<f64>, de: &Vector3<f64>) -> Vector3<f64> {
    let (sa, ca) = e.x.sin_cos();
    let (sb, cb) = e.y.sin_cos();
    Vector3::new(
        de.x - de.z * sb,
        de.y * ca + de.z * sa * cb,
        -de.y * sa + de.z * ca * cb,
    )
}

// ------------------------------------------------------------------ handover

/// Script of the handover partner. Times in s, positions in the robot base frame (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandoverConfig {
    /// Where the hand waits for the handover; paper A §VI p_h = (0.47, 0.18, 0.47).
    pub p_h: Vector3<f64>,
    /// Where the hand rests between handovers.
    pub p_rest: Vector3<f64>,
    /// Where the hand waits to take the object back (the robot's placing pose).
    pub p_take_back: Vector3<f64>,
    /// R_calib of eq. (18): the hand (= sensor) frame in the base frame at calibration.
    pub r_calib: Matrix3<f64>,
    /// The objects offered, in order.
    pub objects: Vec<GraspObject>,
    /// Euler angles (α, β, γ) (rad) relative to calibration the hand turns to for each object;
    /// cycled if shorter than `objects`.
    pub offer_euler: Vec<Vector3<f64>>,
    /// Seeded uniform jitter added to each offer angle (rad, ±).
    pub euler_jitter: f64,
    /// Time before the first reach.
    pub t_start: f64,
    /// Duration of every hand move (reach, withdraw, return).
    pub move_duration: f64,
    /// Duration of the turn at p_h before the object is offered.
    pub turn_duration: f64,
    /// Rest between handing an object back and the next reach.
    pub pause: f64,
    /// The robot's TCP must be this close to the hand to grasp or hand back (m).
    pub reach_radius: f64,
    /// Hand position tremor, RMS per axis (m).
    pub tremor_position: f64,
    /// Hand angle tremor, RMS per Euler angle (rad).
    pub tremor_angle: f64,
    /// A recorded hand orientation that replaces the scripted turns and the angle tremor,
    /// replayed from the script's start relative to its first sample (R_h^b = R_calib·R_rel,
    /// see [`HandOrientationReplay`]); the positions keep the script. Not serialised.
    #[serde(skip)]
    pub hand_orientation: Option<Arc<HandOrientationReplay>>,
}

impl Default for HandoverConfig {
    fn default() -> Self {
        let d = f64::to_radians;
        Self {
            p_h: Vector3::new(0.47, 0.18, 0.47),
            p_rest: Vector3::new(0.55, 0.45, 0.30),
            p_take_back: Vector3::new(0.45, -0.30, 0.35),
            // The back of the hand facing up, palm down: the sensor z points down like the
            // Panda's TCP at the ready pose, so zero Euler angles match the robot's grasp.
            r_calib: Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0),
            objects: GraspObject::presets().to_vec(),
            offer_euler: vec![
                Vector3::new(0.0, 0.0, d(30.0)),
                Vector3::new(d(20.0), 0.0, d(-20.0)),
                Vector3::new(0.0, d(-25.0), d(45.0)),
                Vector3::new(d(-15.0), d(15.0), 0.0),
            ],
            euler_jitter: d(5.0),
            t_start: 1.0,
            move_duration: 1.5,
            turn_duration: 2.0,
            pause: 2.0,
            reach_radius: 0.03,
            tremor_position: 0.0002,
            tremor_angle: d(0.3),
            hand_orientation: None,
        }
    }
}

/// Where the handover script is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HandoverPhase {
    /// Hand at rest, holding the next object.
    Resting,
    /// Moving to p_h.
    Reaching,
    /// At p_h, turning to the offer orientation.
    Turning,
    /// At p_h, offering the object; the robot may grasp it.
    Offering,
    /// The robot took it; the hand goes to the take-back place.
    Withdrawing,
    /// Waiting at the take-back place for the robot to release the object.
    WaitingAtPlace,
    /// Got the object back, returning to rest.
    Returning,
    /// All objects handed over and back.
    Done,
}

/// What the MTw on the back of the hand and a motion-capture system would see.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandSample {
    /// Simulated time (s).
    pub time: f64,
    /// Hand position, base frame (m).
    pub position: Vector3<f64>,
    /// Hand linear velocity, base frame (m/s).
    pub velocity: Vector3<f64>,
    /// Hand linear acceleration, base frame (m/s²).
    pub acceleration: Vector3<f64>,
    /// True hand orientation R_h^b = R_calib·Rz(γ)Ry(β)Rx(α) (paper A eq. (18)).
    pub orientation: Matrix3<f64>,
    /// MTw Euler angles (α roll, β pitch, γ yaw) relative to the calibration frame (rad).
    pub euler: Vector3<f64>,
    /// The same relative orientation Rz(γ)Ry(β)Rx(α) as a unit quaternion `[w, x, y, z]`.
    pub quaternion: [f64; 4],
    /// True angular rate in sensor axes (rad/s), what the gyroscopes measure.
    pub angular_rate: Vector3<f64>,
    /// True specific force Rᵀ(a − g) in sensor axes (m/s²), what the accelerometers measure.
    pub specific_force: Vector3<f64>,
    /// Script phase.
    pub phase: HandoverPhase,
    /// Index of the object in the hand, if any.
    pub holding: Option<usize>,
}

/// The scripted handover partner. Call [`HandoverOperator::step`] then
/// [`HandoverOperator::interact`] every world step.
#[derive(Debug, Clone)]
pub struct HandoverOperator {
    cfg: HandoverConfig,
    time: f64,
    phase: HandoverPhase,
    phase_end: f64,
    position: Move3,
    angles: Move3,
    pos_tremor: Tremor,
    ang_tremor: Tremor,
    targets: Vec<Vector3<f64>>,
    current: usize,
    holding: Option<usize>,
    offered_to_robot: bool,
    returned: Vec<usize>,
    dropped: Vec<usize>,
}

impl HandoverOperator {
    /// A partner following `cfg`, its tremor and angle jitter fixed by `seed`.
    pub fn new(cfg: HandoverConfig, seed: u64) -> Self {
        let mut rng = SimRng::new(seed);
        let pos_tremor = Tremor::new(&mut rng.fork(1), cfg.tremor_position, 1.0, 8.0);
        let ang_tremor = Tremor::new(&mut rng.fork(2), cfg.tremor_angle, 0.5, 8.0);
        let mut jr = rng.fork(3);
        let targets = (0..cfg.objects.len())
            .map(|i| {
                let base = if cfg.offer_euler.is_empty() {
                    Vector3::zeros()
                } else {
                    cfg.offer_euler[i % cfg.offer_euler.len()]
                };
                base + Vector3::from_fn(|_, _| jr.range(-cfg.euler_jitter, cfg.euler_jitter))
            })
            .collect();
        let holding = if cfg.objects.is_empty() {
            None
        } else {
            Some(0)
        };
        Self {
            time: 0.0,
            phase: if holding.is_some() {
                HandoverPhase::Resting
            } else {
                HandoverPhase::Done
            },
            phase_end: cfg.t_start,
            position: Move3::hold(cfg.p_rest),
            angles: Move3::hold(Vector3::zeros()),
            pos_tremor,
            ang_tremor,
            targets,
            current: 0,
            holding,
            offered_to_robot: false,
            returned: Vec::new(),
            dropped: Vec::new(),
            cfg,
        }
    }

    /// The script.
    pub fn config(&self) -> &HandoverConfig {
        &self.cfg
    }

    /// Current phase.
    pub fn phase(&self) -> HandoverPhase {
        self.phase
    }

    /// The offer orientation (α, β, γ) used for object `i`, jitter included.
    pub fn offer_euler(&self, i: usize) -> Option<Vector3<f64>> {
        self.targets.get(i).copied()
    }

    /// Indices of the objects handed back to the hand so far.
    pub fn returned(&self) -> &[usize] {
        &self.returned
    }

    /// Indices of the objects the robot let go away from the hand.
    pub fn dropped(&self) -> &[usize] {
        &self.dropped
    }

    fn go(&mut self, phase: HandoverPhase, to: Vector3<f64>, euler: Vector3<f64>, dur: f64) {
        let (p, _, _) = self.position.eval(self.time);
        let (e, _, _) = self.angles.eval(self.time);
        self.position = Move3 {
            t0: self.time,
            t1: self.time + dur,
            from: p,
            to,
        };
        self.angles = Move3 {
            t0: self.time,
            t1: self.time + dur,
            from: e,
            to: euler,
        };
        self.phase = phase;
        self.phase_end = self.time + dur;
    }

    /// Advance the script by `dt` and report the hand.
    pub fn step(&mut self, dt: f64) -> HandSample {
        if dt > 0.0 && dt.is_finite() {
            self.time += dt;
        }
        if self.time >= self.phase_end {
            let target = self.targets.get(self.current).copied().unwrap_or_default();
            match self.phase {
                HandoverPhase::Resting => {
                    self.go(
                        HandoverPhase::Reaching,
                        self.cfg.p_h,
                        Vector3::zeros(),
                        self.cfg.move_duration,
                    );
                }
                HandoverPhase::Reaching => {
                    self.go(
                        HandoverPhase::Turning,
                        self.cfg.p_h,
                        target,
                        self.cfg.turn_duration,
                    );
                }
                HandoverPhase::Turning => {
                    self.phase = HandoverPhase::Offering;
                    self.phase_end = f64::INFINITY;
                }
                HandoverPhase::Withdrawing => {
                    self.phase = HandoverPhase::WaitingAtPlace;
                    self.phase_end = f64::INFINITY;
                }
                HandoverPhase::Returning => {
                    self.current += 1;
                    if self.current < self.cfg.objects.len() {
                        // The returned object is put down; the next one is picked up.
                        self.holding = Some(self.current);
                        self.phase = HandoverPhase::Resting;
                        self.phase_end = self.time + self.cfg.pause;
                    } else {
                        self.holding = None;
                        self.phase = HandoverPhase::Done;
                        self.phase_end = f64::INFINITY;
                    }
                }
                HandoverPhase::Offering | HandoverPhase::WaitingAtPlace | HandoverPhase::Done => {}
            }
        }
        self.sample()
    }

    /// The hand at the current time, without advancing.
    pub fn sample(&self) -> HandSample {
        let t = self.time;
        let (p, v, a) = self.position.eval(t);
        let (tp, tv, ta) = self.pos_tremor.eval(t);
        let (e, de, _) = self.angles.eval(t);
        let (te, tde, _) = self.ang_tremor.eval(t);
        let (e, de) = (e + te, de + tde);
        let (e, rel, quat, rate) = match &self.cfg.hand_orientation {
            Some(rec) => rec.hand_at(t),
            None => {
                let rel = rot_zyx(&e);
                let q =
                    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rel));
                (e, rel, [q.w, q.i, q.j, q.k], body_rate_zyx(&e, &de))
            }
        };
        let r = self.cfg.r_calib * rel;
        let acc = a + ta;
        HandSample {
            time: t,
            position: p + tp,
            velocity: v + tv,
            acceleration: acc,
            orientation: r,
            euler: e,
            quaternion: quat,
            angular_rate: rate,
            specific_force: r.transpose() * (acc - gravity_vector()),
            phase: self.phase,
            holding: self.holding,
        }
    }

    /// Exchange objects with the robot: while offering, the object is between the fingers
    /// whenever the TCP is within `reach_radius` of the hand; once the robot holds it the hand
    /// withdraws to the take-back place; an object the robot releases there within reach is
    /// taken back, anywhere else it is dropped.
    pub fn interact(&mut self, robot: &mut PandaWorld) {
        let hand = self.sample().position;
        let tcp = robot
            .frame_pose(controllers::model::panda::Frame::Tcp)
            .translation
            .vector;
        let near = (tcp - hand).norm() <= self.cfg.reach_radius;
        if let Some(obj) = robot.take_released_object() {
            let idx = self.cfg.objects.iter().position(|o| *o == obj);
            if self.phase == HandoverPhase::WaitingAtPlace && near {
                if let Some(i) = idx {
                    self.returned.push(i);
                }
                self.holding = idx;
                self.go(
                    HandoverPhase::Returning,
                    self.cfg.p_rest,
                    Vector3::zeros(),
                    self.cfg.move_duration,
                );
            } else if let Some(i) = idx {
                self.dropped.push(i);
            }
        }
        if self.phase == HandoverPhase::Offering {
            if let (Some(held), Some(i)) = (robot.held_object(), self.holding)
                && self.cfg.objects.get(i) == Some(held)
            {
                self.holding = None;
                self.offered_to_robot = false;
                self.go(
                    HandoverPhase::Withdrawing,
                    self.cfg.p_take_back,
                    Vector3::zeros(),
                    self.cfg.move_duration,
                );
                return;
            }
            if robot.held_object().is_none() {
                let offer = if near {
                    self.holding.and_then(|i| self.cfg.objects.get(i)).cloned()
                } else {
                    None
                };
                if offer.is_some() || self.offered_to_robot {
                    self.offered_to_robot = offer.is_some();
                    robot.set_object_between_fingers(offer);
                }
            }
        }
    }
}

// ------------------------------------------------------------------ transport

/// One point of the guiding hand's path, relative to where the grip started.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    /// Position offset in the base frame (m).
    pub offset: Vector3<f64>,
    /// Yaw twist about the base z axis relative to the start (rad).
    pub yaw: f64,
    /// Pause after arriving (s).
    pub pause: f64,
}

/// Script of the transport partner (paper B §8.3: ≈ 1 m in X and Y, 0.25 m in Z, yaw guided).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransportConfig {
    /// The path after the start point; moves are minimum-jerk, timed in proportion to length.
    pub waypoints: Vec<Waypoint>,
    /// Duration of the whole path, moves and pauses (s).
    pub duration: f64,
    /// Diagonal K_s of eq. (32) in sensor axes: N/m for x, y, z, N·m/rad for rotations.
    pub stiffness: [f64; 6],
    /// Where the hand grips, in the sensor frame (m).
    pub grip_offset: Vector3<f64>,
    /// While the linear spring force exceeds this (N) the hand waits for the robot.
    pub patience_force: f64,
    /// After the path ends, the hand lets go this much later (s).
    pub let_go_after: f64,
    /// Hand position tremor, RMS per axis (m).
    pub tremor_position: f64,
    /// How the hand acts on the tool: today's position-driven spring, or a human arm.
    #[serde(default)]
    pub profile: OperatorProfile,
    /// The human arm of [`OperatorProfile::Paper`].
    #[serde(default)]
    pub arm: HumanArmConfig,
}

/// How the transport partner's hand acts on the tool.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorProfile {
    /// The hand is a point driven along the path, coupled to the grip by the spring K_s of
    /// eq. (32) (and a torsional spring about the tool's z): stiff, slow, rarely above F_l0
    /// for long.
    #[default]
    Gentle,
    /// A human arm ([`HumanArmConfig`]): an impedance (mass–spring–damper) driven by the
    /// intended path, pushing the tool through a finger-pad contact, with physiological tremor.
    /// Like paper B §8.3's operator ("just one finger"), it pushes a little above F_l0 while
    /// it leads the tool.
    Paper,
}

impl std::str::FromStr for OperatorProfile {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "gentle" => Ok(Self::Gentle),
            other => Err(format!(
                "operator profile `{other}`: expected paper or gentle"
            )),
        }
    }
}

/// The human arm of [`OperatorProfile::Paper`], translational and about the base z axis:
///
/// m·ẍ_h = K_h·(x_d − x_h) + D_h·(ẋ_d − ẋ_h) − F_c + F_tremor,
/// F_c = K_c·(x_h − x_grip) + D_c·(ẋ_h − ẋ_grip)   (the force on the tool),
///
/// and the same for the yaw twist θ_h with inertia I_h, K_hθ, D_hθ, K_cθ, D_cθ. x_d is the
/// intended path (the waypoints, with the slow wander of `tremor_position`); F_tremor is
/// physiological tremor, seeded sinusoids in 8–12 Hz. Figures: an arm relaxed for guiding
/// (Hogan; Tsumugiwa et al.: stiffness 10²–10³ N/m, damping 10–30 N·s/m, 1–2 kg at the hand),
/// a finger pad on a joystick knob (10³ N/m); tremor 0.05–0.2 N (our choice), see
/// docs/world.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HumanArmConfig {
    /// Effective mass at the hand (kg).
    pub mass: f64,
    /// Arm stiffness towards the intended path K_h (N/m).
    pub stiffness: f64,
    /// Arm damping D_h (N·s/m).
    pub damping: f64,
    /// Contact stiffness K_c, finger on the tool (N/m).
    pub contact_stiffness: f64,
    /// Contact damping D_c (N·s/m).
    pub contact_damping: f64,
    /// Effective yaw inertia of the hand (kg·m²).
    pub yaw_inertia: f64,
    /// Arm torsional stiffness K_hθ (N·m/rad) and damping D_hθ (N·m·s/rad).
    pub yaw_stiffness: f64,
    /// See `yaw_stiffness`.
    pub yaw_damping: f64,
    /// Contact torsional stiffness K_cθ (N·m/rad) and damping D_cθ (N·m·s/rad).
    pub yaw_contact_stiffness: f64,
    /// See `yaw_contact_stiffness`.
    pub yaw_contact_damping: f64,
    /// Physiological tremor force, RMS per axis (N).
    pub tremor_force: f64,
    /// Tremor band (Hz).
    pub tremor_band: [f64; 2],
}

impl Default for HumanArmConfig {
    fn default() -> Self {
        Self {
            mass: 1.5,
            stiffness: 300.0,
            damping: 25.0,
            contact_stiffness: 1500.0,
            contact_damping: 5.0,
            yaw_inertia: 0.003,
            yaw_stiffness: 3.0,
            yaw_damping: 0.15,
            yaw_contact_stiffness: 5.0,
            yaw_contact_damping: 0.02,
            tremor_force: 0.1,
            tremor_band: [8.0, 12.0],
        }
    }
}

/// State of the human arm (translation and yaw about the base z), base frame.
#[derive(Debug, Clone, PartialEq)]
struct ArmState {
    x: Vector3<f64>,
    v: Vector3<f64>,
    yaw: f64,
    yaw_rate: f64,
    /// Previous intended point, intended yaw, grip point and tool yaw (for the rates).
    prev: Option<(Vector3<f64>, f64, Vector3<f64>, f64)>,
    /// Force tremor (N) per axis.
    tremor: Tremor,
    /// The last contact wrench on the tool, sensor axes.
    wrench: Wrench,
}

impl Default for TransportConfig {
    fn default() -> Self {
        let wp = |x: f64, y: f64, z: f64, yaw: f64, pause: f64| Waypoint {
            offset: Vector3::new(x, y, z),
            yaw,
            pause,
        };
        Self {
            // Relative to the start; from paper B's q0 (tool near (0.45, 0.16, 0.21) m) the
            // path stays in front of the Sawyer: far points at small |y|, near points at large y.
            waypoints: vec![
                wp(0.45, -0.1, 0.0, 0.0, 3.0),
                wp(0.2, -0.5, 0.15, 0.0, 4.0),
                wp(0.0, 0.1, 0.25, 0.5, 4.0),
                wp(-0.55, 0.5, 0.2, 0.5, 3.0),
                wp(-0.1, 0.3, 0.05, -0.3, 4.0),
                wp(0.0, 0.0, 0.0, 0.0, 3.0),
            ],
            duration: 120.0,
            stiffness: [300.0, 300.0, 300.0, 0.0, 0.0, 2.0],
            grip_offset: Vector3::new(0.0, 0.0, 0.05),
            patience_force: 20.0,
            let_go_after: 2.0,
            tremor_position: 0.0005,
            profile: OperatorProfile::Gentle,
            arm: HumanArmConfig::default(),
        }
    }
}

/// One output of the transport partner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransportSample {
    /// Simulated time (s).
    pub time: f64,
    /// Time along the script (stops while the hand waits for the robot) (s).
    pub path_time: f64,
    /// Where the hand wants the grip point, base frame (m).
    pub hand_position: Vector3<f64>,
    /// The hand's yaw twist relative to the start (rad).
    pub hand_yaw: f64,
    /// Wrench the hand exerts on the tool, sensor axes, torque about the sensor origin
    /// `[fx fy fz tx ty tz]` (N, N·m); eq. (32) plus the lever of the grip offset.
    pub wrench: Wrench,
    /// The hand still holds the tool.
    pub holding: bool,
}

/// The scripted transport partner.
#[derive(Debug, Clone)]
pub struct TransportOperator {
    cfg: TransportConfig,
    /// Segments on the path clock: a move of (x, y, yaw), and z from / to on the same profile.
    segments: Vec<(Move3, f64, f64)>,
    anchor: Vector3<f64>,
    start_rotation: UnitQuaternion<f64>,
    tremor: Tremor,
    time: f64,
    path_time: f64,
    holding: bool,
    arm: Option<ArmState>,
}

impl TransportOperator {
    /// A partner gripping the tool whose sensor frame is at `sensor_pose` (base frame) now;
    /// `seed` fixes its tremor.
    pub fn new(cfg: TransportConfig, seed: u64, sensor_pose: &Isometry3<f64>) -> Self {
        let mut rng = SimRng::new(seed);
        let tremor = Tremor::new(&mut rng.fork(1), cfg.tremor_position, 0.5, 6.0);
        let anchor = (sensor_pose * Point3::from(cfg.grip_offset)).coords;
        let arm = (cfg.profile == OperatorProfile::Paper).then(|| ArmState {
            x: anchor,
            v: Vector3::zeros(),
            yaw: 0.0,
            yaw_rate: 0.0,
            prev: None,
            tremor: Tremor::new(
                &mut rng.fork(2),
                cfg.arm.tremor_force,
                cfg.arm.tremor_band[0],
                cfg.arm.tremor_band[1],
            ),
            wrench: Wrench::zeros(),
        });
        // Time the moves in proportion to their length (yaw counted at 0.3 m/rad).
        let mut prev = Waypoint {
            offset: Vector3::zeros(),
            yaw: 0.0,
            pause: 0.0,
        };
        let lengths: Vec<f64> = cfg
            .waypoints
            .iter()
            .map(|w| {
                let l = (w.offset - prev.offset).norm() + 0.3 * (w.yaw - prev.yaw).abs();
                prev = *w;
                l.max(1e-3)
            })
            .collect();
        let pauses: f64 = cfg.waypoints.iter().map(|w| w.pause.max(0.0)).sum();
        let total_len: f64 = lengths.iter().sum();
        let move_time = (cfg.duration - pauses).max(1.0);
        let mut t = 0.0;
        let mut from = Vector3::zeros();
        let mut yaw_from = 0.0;
        let mut segments = Vec::with_capacity(cfg.waypoints.len());
        for (w, l) in cfg.waypoints.iter().zip(lengths.iter()) {
            let dur = move_time * l / total_len;
            let to = Vector3::new(w.offset.x, w.offset.y, w.offset.z);
            segments.push((
                Move3 {
                    t0: t,
                    t1: t + dur,
                    from: Vector3::new(from.x, from.y, yaw_from),
                    to: Vector3::new(to.x, to.y, w.yaw),
                },
                from.z,
                to.z,
            ));
            t += dur + w.pause.max(0.0);
            from = to;
            yaw_from = w.yaw;
        }
        Self {
            segments,
            anchor,
            start_rotation: sensor_pose.rotation,
            tremor,
            time: 0.0,
            path_time: 0.0,
            holding: true,
            arm,
            cfg,
        }
    }

    /// Where the human arm's hand is (base frame) and its yaw twist, for
    /// [`OperatorProfile::Paper`]; `None` for the gentle profile.
    pub fn arm_hand(&self) -> Option<(Vector3<f64>, f64)> {
        self.arm.as_ref().map(|a| (a.x, a.yaw))
    }

    /// One step of the human arm against the tool at `sensor_pose`: contact wrench from the
    /// state, then the arm's semi-implicit Euler step (see [`HumanArmConfig`]).
    fn step_arm(&mut self, dt: f64, sensor_pose: &Isometry3<f64>) {
        let (xd, yaw_d) = self.hand();
        let grip = (sensor_pose * Point3::from(self.cfg.grip_offset)).coords;
        let rel = sensor_pose.rotation * self.start_rotation.inverse();
        let m = rel.to_rotation_matrix();
        let tool_yaw = m[(1, 0)].atan2(m[(0, 0)]);
        let c = self.cfg.arm.clone();
        let holding = self.holding;
        let Some(arm) = self.arm.as_mut() else {
            return;
        };
        let (vd, yaw_rate_d, v_grip, tool_yaw_rate) = match arm.prev {
            Some((xd0, yd0, g0, ty0)) => (
                (xd - xd0) / dt,
                (yaw_d - yd0) / dt,
                (grip - g0) / dt,
                wrap_pi(tool_yaw - ty0) / dt,
            ),
            None => (Vector3::zeros(), 0.0, Vector3::zeros(), 0.0),
        };
        arm.prev = Some((xd, yaw_d, grip, tool_yaw));
        if !holding {
            arm.wrench = Wrench::zeros();
            return;
        }
        let f_c = (arm.x - grip) * c.contact_stiffness + (arm.v - v_grip) * c.contact_damping;
        let t_c = c.yaw_contact_stiffness * wrap_pi(arm.yaw - tool_yaw)
            + c.yaw_contact_damping * (arm.yaw_rate - tool_yaw_rate);
        let (tremor, _, _) = arm.tremor.eval(self.time);
        let acc = ((xd - arm.x) * c.stiffness + (vd - arm.v) * c.damping - f_c + tremor)
            / c.mass.max(1e-3);
        arm.v += acc * dt;
        arm.x += arm.v * dt;
        let yaw_acc = (c.yaw_stiffness * (yaw_d - arm.yaw)
            + c.yaw_damping * (yaw_rate_d - arm.yaw_rate)
            - t_c)
            / c.yaw_inertia.max(1e-6);
        arm.yaw_rate += yaw_acc * dt;
        arm.yaw += arm.yaw_rate * dt;
        let inv = sensor_pose.rotation.inverse();
        let f = inv * f_c;
        let t = inv * Vector3::new(0.0, 0.0, t_c) + self.cfg.grip_offset.cross(&f);
        arm.wrench = Wrench::new(f.x, f.y, f.z, t.x, t.y, t.z);
    }

    /// The script.
    pub fn config(&self) -> &TransportConfig {
        &self.cfg
    }

    /// Path offset (x, y, z) and yaw at path time `s`.
    fn path(&self, s: f64) -> (Vector3<f64>, f64) {
        let mut out = (Vector3::zeros(), 0.0);
        for (m, z0, z1) in &self.segments {
            if s < m.t0 {
                break;
            }
            let (v, _, _) = m.eval(s);
            // z rides the same minimum-jerk profile as x, y and yaw.
            let frac = if m.t1 > m.t0 {
                min_jerk((s - m.t0) / (m.t1 - m.t0)).0
            } else {
                1.0
            };
            out = (Vector3::new(v.x, v.y, z0 + (z1 - z0) * frac), v.z);
        }
        out
    }

    /// The hand's target grip position and yaw twist now.
    pub fn hand(&self) -> (Vector3<f64>, f64) {
        let (off, yaw) = self.path(self.path_time);
        (self.anchor + off + self.tremor.eval(self.time).0, yaw)
    }

    /// Wrench on the tool, sensor axes, for the sensor frame at `sensor_pose`: paper B
    /// eq. (32) F = K_s·Δs with Δs the grip point's offset from the hand and the rotation
    /// vector from the sensor frame to the hand's, both in sensor axes.
    ///
    /// For [`OperatorProfile::Paper`]: the human arm's contact wrench of the last step (the arm
    /// has a state; `sensor_pose` is not used).
    pub fn wrench_at(&self, sensor_pose: &Isometry3<f64>) -> Wrench {
        if !self.holding {
            return Wrench::zeros();
        }
        if let Some(arm) = &self.arm {
            return arm.wrench;
        }
        let (hand, yaw) = self.hand();
        let grip = (sensor_pose * Point3::from(self.cfg.grip_offset)).coords;
        let dp = sensor_pose.rotation.inverse() * (hand - grip);
        let hand_rot =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * self.start_rotation;
        let dr = (sensor_pose.rotation.inverse() * hand_rot).scaled_axis();
        let k = &self.cfg.stiffness;
        let f = Vector3::new(k[0] * dp.x, k[1] * dp.y, k[2] * dp.z);
        let m =
            Vector3::new(k[3] * dr.x, k[4] * dr.y, k[5] * dr.z) + self.cfg.grip_offset.cross(&f);
        Wrench::new(f.x, f.y, f.z, m.x, m.y, m.z)
    }

    /// End of the path on the path clock (s).
    pub fn path_end(&self) -> f64 {
        self.segments.last().map(|(m, _, _)| m.t1).unwrap_or(0.0)
            + self
                .cfg
                .waypoints
                .last()
                .map(|w| w.pause.max(0.0))
                .unwrap_or(0.0)
    }

    /// Advance by `dt` with the sensor frame now at `sensor_pose`. The path clock runs only
    /// while the linear spring force is below `patience_force`; `let_go_after` seconds past
    /// the end of the path the hand lets go and the wrench drops to zero.
    pub fn step(&mut self, dt: f64, sensor_pose: &Isometry3<f64>) -> TransportSample {
        if dt > 0.0 && dt.is_finite() {
            self.time += dt;
            self.step_arm(dt, sensor_pose);
            let w = self.wrench_at(sensor_pose);
            if w.fixed_rows::<3>(0).norm() <= self.cfg.patience_force {
                self.path_time += dt;
            }
            if self.path_time >= self.path_end() + self.cfg.let_go_after {
                self.holding = false;
            }
        }
        let (hand_position, hand_yaw) = self.hand();
        TransportSample {
            time: self.time,
            path_time: self.path_time,
            hand_position,
            hand_yaw,
            wrench: self.wrench_at(sensor_pose),
            holding: self.holding,
        }
    }
}

// ------------------------------------------------------------------ sensor

/// A force/torque sensor's signal chain: bias and seeded Gaussian noise, then the first-order
/// low-pass of the sensor electronics (paper B §8.2 i, f_FC = 73 Hz), discretised exactly for a
/// held input: y ← y + (1 − e^(−2π·f_c·dt))·(x − y).
#[derive(Debug, Clone)]
pub struct SensorModel {
    /// Cut-off frequency (Hz).
    pub cutoff_hz: f64,
    /// Noise standard deviation per axis (N, N·m).
    pub noise_std: Wrench,
    /// Constant offset per axis (N, N·m).
    pub bias: Wrench,
    rng: SimRng,
    state: Option<Wrench>,
}

impl SensorModel {
    /// Default noise of the order of a Nano25's resolution (force 0.02 N, torque 0.0004 N·m
    /// RMS; not from a datasheet), no bias, 73 Hz.
    pub fn new(seed: u64) -> Self {
        Self {
            cutoff_hz: 73.0,
            noise_std: Wrench::new(0.02, 0.02, 0.03, 0.0004, 0.0004, 0.0003),
            bias: Wrench::zeros(),
            rng: SimRng::new(seed),
            state: None,
        }
    }

    /// One reading `dt` after the previous for the true wrench `w`. The filter starts at the
    /// first noisy reading.
    pub fn sample(&mut self, w: &Wrench, dt: f64) -> Wrench {
        let mut x = w + self.bias;
        for i in 0..6 {
            x[i] += self.noise_std[i] * self.rng.normal();
        }
        let y = match self.state {
            None => x,
            Some(y) => {
                let a = if dt > 0.0 && dt.is_finite() {
                    1.0 - (-std::f64::consts::TAU * self.cutoff_hz * dt).exp()
                } else {
                    0.0
                };
                y + (x - y) * a
            }
        };
        self.state = Some(y);
        y
    }
}
