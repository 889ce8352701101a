//! Paper B §6: speed control of a DC motor with the (adaptive) one-side SMC, and the comparison
//! with conventional SMC of §6.3.
//!
//! * Plant: eqs. (44)–(45) with the §6.1 parameters, integrated with classical RK4 under a
//!   zero-order hold on the voltage (`substeps` RK4 steps per control period).
//! * Constraint: eq. (46) on the speed error `e = ω_ref − ω` in deg/s:
//!   `σ = |e| − e_max`, `φ = σ + K σ̇` with `σ̇ = sign(e) ė`.
//! * Control: eq. (49) `u = sign(e) pos(φ) u⁺` (one-side) or eq. (50) `ū = sign(φ̄) u⁺`
//!   (conventional, with `φ̄ = e + K ė`, see [`ControlLaw::Conventional`]); `u⁺` fixed (FSG) or
//!   adapted by eq. (21) (ASG).
//!
//! `ė = ω̇_ref − ω̇` uses the analytic derivative of the reference and `ω̇` from eq. (44) evaluated
//! at the measured state `(ω, i)` with the controller's copy of the motor parameters.

use serde::{Deserialize, Serialize};

use crate::one_side_smc::{AdaptiveGain, AsgParams, modified_constraint, pos, sign};

/// Degrees per radian.
const DEG: f64 = 180.0 / core::f64::consts::PI;

/// Motor constants of paper B eqs. (44)–(45), SI units; defaults are §6.1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotorParams {
    /// Rotor inertia `J` (kg·m²); §6.1: `J(t₀) = 0.1` (kept constant, see docs/paper-b.md).
    pub inertia: f64,
    /// Viscous friction `b` (N·m·s).
    pub friction: f64,
    /// Back-EMF constant `K_e` (V·s).
    pub back_emf: f64,
    /// Torque constant `K_t` (N·m/A).
    pub torque_constant: f64,
    /// Armature resistance `R` (Ω).
    pub resistance: f64,
    /// Armature inductance `L` (H).
    pub inductance: f64,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            inertia: 0.1,
            friction: 0.1,
            back_emf: 0.01,
            torque_constant: 0.01,
            resistance: 1.0,
            inductance: 0.5,
        }
    }
}

impl MotorParams {
    /// Paper B eq. (44): `ω̇ = (K_t i − b ω) / J` (rad/s²).
    pub fn omega_dot(&self, omega: f64, current: f64) -> f64 {
        (self.torque_constant * current - self.friction * omega) / self.inertia
    }

    /// Paper B eq. (45): `i̇ = (−R i + u_m − K_e ω) / L` (A/s).
    pub fn current_dot(&self, omega: f64, current: f64, voltage: f64) -> f64 {
        (-self.resistance * current + voltage - self.back_emf * omega) / self.inductance
    }
}

/// State of the simulated motor of paper B eqs. (44)–(45).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DcMotor {
    /// Motor constants.
    pub params: MotorParams,
    /// Rotor speed `ω` (rad/s).
    pub omega: f64,
    /// Armature current `i` (A).
    pub current: f64,
}

impl DcMotor {
    /// A motor at rest (`ω = 0`, `i = 0`).
    pub fn new(params: MotorParams) -> Self {
        Self {
            params,
            omega: 0.0,
            current: 0.0,
        }
    }

    /// Advances eqs. (44)–(45) by `dt` with the voltage held constant, using `substeps` RK4 steps.
    pub fn step(&mut self, voltage: f64, dt: f64, substeps: u32) {
        let n = substeps.max(1);
        let h = dt / f64::from(n);
        let p = self.params;
        let f = |w: f64, i: f64| (p.omega_dot(w, i), p.current_dot(w, i, voltage));
        for _ in 0..n {
            let (w, i) = (self.omega, self.current);
            let (k1w, k1i) = f(w, i);
            let (k2w, k2i) = f(w + 0.5 * h * k1w, i + 0.5 * h * k1i);
            let (k3w, k3i) = f(w + 0.5 * h * k2w, i + 0.5 * h * k2i);
            let (k4w, k4i) = f(w + h * k3w, i + h * k3i);
            self.omega = w + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
            self.current = i + h / 6.0 * (k1i + 2.0 * k2i + 2.0 * k3i + k4i);
        }
    }
}

/// Sinusoidal speed reference `ω_ref(t) = offset + amplitude · sin(rate · t + phase)` in deg/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpeedReference {
    /// Offset (deg/s).
    pub offset: f64,
    /// Amplitude (deg/s).
    pub amplitude: f64,
    /// Angular frequency (rad/s); §6.1: `1.33 π`.
    pub rate: f64,
    /// Phase (rad).
    pub phase: f64,
}

impl SpeedReference {
    /// §6.1: `25 + 25 sin(1.33 π t − π/2)` deg/s.
    pub fn section_6_1() -> Self {
        Self {
            offset: 25.0,
            amplitude: 25.0,
            rate: 1.33 * core::f64::consts::PI,
            phase: -core::f64::consts::FRAC_PI_2,
        }
    }

    /// §6.3: `5 + 25 sin(1.33 π t)` deg/s.
    pub fn section_6_3() -> Self {
        Self {
            offset: 5.0,
            amplitude: 25.0,
            rate: 1.33 * core::f64::consts::PI,
            phase: 0.0,
        }
    }

    /// `ω_ref(t)` (deg/s).
    pub fn value(&self, t: f64) -> f64 {
        self.offset + self.amplitude * (self.rate * t + self.phase).sin()
    }

    /// `ω̇_ref(t)` (deg/s²).
    pub fn derivative(&self, t: f64) -> f64 {
        self.amplitude * self.rate * (self.rate * t + self.phase).cos()
    }
}

/// Which switching law the motor controller applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlLaw {
    /// Paper B eq. (49): `u = sign(e) pos(φ) u⁺` with `φ` of eq. (46).
    OneSide,
    /// Paper B eq. (50): `ū = sign(φ̄) u⁺`. The paper reuses the symbol `φ_m`; for an *equality*
    /// constraint `e = 0` the sliding variable is read as `φ̄ = e + K ė` (eq. 19 with `σ = e`),
    /// which is what pushes `e` to zero from both sides.
    Conventional,
}

/// Settings of the motor speed controller (paper B §6.1 / §6.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotorControlParams {
    /// Switching law.
    pub law: ControlLaw,
    /// Approach parameter `K_m` of eq. (46) (s); §6.1: 0.1.
    pub approach: f64,
    /// Maximum allowed error `e_max` (deg/s); §6.1: 2.
    pub e_max: f64,
    /// Initial switching gain `u⁺(0)` (V).
    pub u_plus: f64,
    /// ASG settings of eq. (21); `mu = 0` is a fixed switching gain (FSG).
    pub asg: AsgParams,
    /// Controller's copy of the motor constants (for `ω̇` in `ė`).
    pub motor: MotorParams,
}

/// Measurements for one step of [`MotorController`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotorControlInput {
    /// Sampling period `T_s` (s).
    pub dt: f64,
    /// Reference `ω_ref` (deg/s).
    pub omega_ref: f64,
    /// Reference derivative `ω̇_ref` (deg/s²).
    pub omega_ref_dot: f64,
    /// Measured rotor speed `ω` (rad/s).
    pub omega: f64,
    /// Measured armature current `i` (A).
    pub current: f64,
}

/// Result of one step of [`MotorController`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotorControlOutput {
    /// Voltage `u_m` (V).
    pub voltage: f64,
    /// Error `e = ω_ref − ω` (deg/s).
    pub error: f64,
    /// Original constraint `σ = |e| − e_max` (deg/s), eq. (46).
    pub sigma: f64,
    /// Modified constraint `φ = σ + K σ̇` (deg/s), eq. (46); for the conventional law `e + K ė`.
    pub phi: f64,
    /// Whether the switching term was applied: `pos(φ) = 1` (one-side) or `sign(φ̄) ≠ 0`.
    pub active: bool,
    /// Switching gain `u⁺(k)` used this step (V).
    pub u_plus: f64,
}

/// Paper B §6 speed controller: one-side SMC (eqs. 46–49) or conventional SMC (eq. 50), with
/// FSG or ASG (eq. 21).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorController {
    params: MotorControlParams,
    gain: AdaptiveGain,
}

impl MotorController {
    /// A controller with `u⁺ = params.u_plus`.
    pub fn new(params: MotorControlParams) -> Self {
        Self {
            params,
            gain: AdaptiveGain::new(params.u_plus, params.asg),
        }
    }

    /// One control period.
    pub fn step(&mut self, input: &MotorControlInput) -> MotorControlOutput {
        let p = &self.params;
        let e = input.omega_ref - input.omega * DEG;
        let omega_dot = p.motor.omega_dot(input.omega, input.current) * DEG;
        let e_dot = input.omega_ref_dot - omega_dot;
        let sigma = e.abs() - p.e_max; // eq. (46)
        let sigma_dot = sign(e) * e_dot; // d|e|/dt
        let one_side_phi = modified_constraint(sigma, sigma_dot, p.approach); // eq. (46)
        let (phi, voltage, active) = match p.law {
            ControlLaw::OneSide => {
                let u_plus = self.gain.update(one_side_phi, input.dt); // eq. (21)
                let z = pos(one_side_phi);
                (one_side_phi, sign(e) * z * u_plus, z > 0.0) // eq. (49)
            }
            ControlLaw::Conventional => {
                let phi_bar = modified_constraint(e, e_dot, p.approach);
                let u_plus = self.gain.update(phi_bar, input.dt);
                let s = sign(phi_bar);
                (phi_bar, s * u_plus, s != 0.0) // eq. (50)
            }
        };
        MotorControlOutput {
            voltage,
            error: e,
            sigma,
            phi,
            active,
            u_plus: self.gain.value(),
        }
    }
}

/// The simulation cases of paper B §6.2 and §6.3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Case {
    /// §6.2, one-side SMC, fixed switching gain `u⁺ = 200`.
    FsgHigh,
    /// §6.2, one-side SMC, fixed switching gain `u⁺ = 45`.
    FsgLow,
    /// §6.2, one-side SMC, adaptive switching gain `u⁺(0) = 45`, `μ = 3000`.
    Asg,
    /// §6.3, conventional SMC (eq. 50), `u⁺ = 250`, reference `5 + 25 sin(1.33πt)`.
    Conventional,
    /// §6.3, one-side SMC, `u⁺ = 250`, reference `5 + 25 sin(1.33πt)`.
    OneSide,
}

impl Case {
    /// Every case, in the paper's order.
    pub const ALL: [Case; 5] = [
        Case::FsgHigh,
        Case::FsgLow,
        Case::Asg,
        Case::Conventional,
        Case::OneSide,
    ];

    /// The command-line name (`fsg-high`, `fsg-low`, `asg`, `conventional`, `one-side`).
    pub fn name(self) -> &'static str {
        match self {
            Case::FsgHigh => "fsg-high",
            Case::FsgLow => "fsg-low",
            Case::Asg => "asg",
            Case::Conventional => "conventional",
            Case::OneSide => "one-side",
        }
    }

    /// Parses a command-line name.
    pub fn from_name(name: &str) -> Option<Case> {
        Case::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The full set-up of this case (§6.1 conditions plus the case's gains).
    pub fn setup(self) -> Simulation {
        let fixed = AsgParams::default();
        let (law, reference, u_plus, asg) = match self {
            Case::FsgHigh => (
                ControlLaw::OneSide,
                SpeedReference::section_6_1(),
                200.0,
                fixed,
            ),
            Case::FsgLow => (
                ControlLaw::OneSide,
                SpeedReference::section_6_1(),
                45.0,
                fixed,
            ),
            Case::Asg => (
                ControlLaw::OneSide,
                SpeedReference::section_6_1(),
                45.0,
                AsgParams {
                    mu: 3000.0,
                    ..fixed
                },
            ),
            Case::Conventional => (
                ControlLaw::Conventional,
                SpeedReference::section_6_3(),
                250.0,
                fixed,
            ),
            Case::OneSide => (
                ControlLaw::OneSide,
                SpeedReference::section_6_3(),
                250.0,
                fixed,
            ),
        };
        Simulation {
            motor: MotorParams::default(),
            control: MotorControlParams {
                law,
                approach: 0.1,
                e_max: 2.0,
                u_plus,
                asg,
                motor: MotorParams::default(),
            },
            reference,
            ts: 1e-3,
            substeps: 4,
        }
    }
}

/// A §6 simulation set-up: plant, controller, reference and timing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Simulation {
    /// Simulated motor constants.
    pub motor: MotorParams,
    /// Controller settings.
    pub control: MotorControlParams,
    /// Speed reference.
    pub reference: SpeedReference,
    /// Control period `T_s` (s); §6.1: 1 ms.
    pub ts: f64,
    /// RK4 steps per control period for the plant.
    pub substeps: u32,
}

/// One sample of a §6 simulation (the columns of the CSV).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Reference speed (deg/s).
    pub omega_ref: f64,
    /// Rotor speed (deg/s).
    pub omega: f64,
    /// Armature current (A).
    pub current: f64,
    /// Controller output at this sample.
    pub control: MotorControlOutput,
}

impl Simulation {
    /// Runs `seconds` of simulation from rest, calling `sink` with every control sample
    /// (`t = 0, T_s, 2T_s, …`). Allocation-free.
    pub fn run(&self, seconds: f64, mut sink: impl FnMut(&Sample)) {
        let mut motor = DcMotor::new(self.motor);
        let mut controller = MotorController::new(self.control);
        let steps = (seconds / self.ts).round().max(0.0) as u64;
        for k in 0..=steps {
            let t = k as f64 * self.ts;
            let input = MotorControlInput {
                dt: self.ts,
                omega_ref: self.reference.value(t),
                omega_ref_dot: self.reference.derivative(t),
                omega: motor.omega,
                current: motor.current,
            };
            let out = controller.step(&input);
            sink(&Sample {
                t,
                omega_ref: input.omega_ref,
                omega: motor.omega * DEG,
                current: motor.current,
                control: out,
            });
            motor.step(out.voltage, self.ts, self.substeps);
        }
    }

    /// Runs the simulation and summarises the samples with `t ≥ from` (the task uses 0.5 s).
    pub fn metrics(&self, seconds: f64, from: f64) -> Metrics {
        let mut acc = MetricsAccumulator::new(from, self.control.e_max);
        self.run(seconds, |s| acc.push(s));
        acc.finish()
    }
}

/// Summary of a §6 run over `t ≥ from` (what `bridge sim dc-motor` prints).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Largest `|e|` (deg/s).
    pub max_abs_e: f64,
    /// Fraction of samples with `|e| > e_max`.
    pub frac_violation: f64,
    /// Fraction of samples where the switching term was applied (`pos(φ) = 1`).
    pub frac_active: f64,
    /// RMS of the voltage (V).
    pub rms_u: f64,
    /// Largest `|u|` (V).
    pub max_abs_u: f64,
    /// Mean switching gain `u⁺` (V).
    pub mean_u_plus: f64,
    /// Largest switching gain `u⁺` (V).
    pub max_u_plus: f64,
    /// Sign changes of `u` between consecutive non-zero values, per second.
    pub switches_per_s: f64,
    /// Number of samples summarised.
    pub samples: u64,
}

/// Streaming computation of [`Metrics`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsAccumulator {
    from: f64,
    e_max: f64,
    n: u64,
    max_abs_e: f64,
    violations: u64,
    active: u64,
    sum_u2: f64,
    max_abs_u: f64,
    sum_u_plus: f64,
    max_u_plus: f64,
    switches: u64,
    last_sign: f64,
    first_t: f64,
    last_t: f64,
}

impl MetricsAccumulator {
    /// Counts samples with `t ≥ from`, violations against `e_max` (deg/s).
    pub fn new(from: f64, e_max: f64) -> Self {
        Self {
            from,
            e_max,
            n: 0,
            max_abs_e: 0.0,
            violations: 0,
            active: 0,
            sum_u2: 0.0,
            max_abs_u: 0.0,
            sum_u_plus: 0.0,
            max_u_plus: 0.0,
            switches: 0,
            last_sign: 0.0,
            first_t: f64::NAN,
            last_t: f64::NAN,
        }
    }

    /// Adds one sample.
    pub fn push(&mut self, s: &Sample) {
        if s.t < self.from {
            return;
        }
        if self.n == 0 {
            self.first_t = s.t;
        }
        self.last_t = s.t;
        self.n += 1;
        let c = &s.control;
        let abs_e = c.error.abs();
        self.max_abs_e = self.max_abs_e.max(abs_e);
        if abs_e > self.e_max {
            self.violations += 1;
        }
        if c.active {
            self.active += 1;
        }
        self.sum_u2 += c.voltage * c.voltage;
        self.max_abs_u = self.max_abs_u.max(c.voltage.abs());
        self.sum_u_plus += c.u_plus;
        self.max_u_plus = self.max_u_plus.max(c.u_plus);
        let sg = sign(c.voltage);
        if sg != 0.0 {
            if self.last_sign != 0.0 && sg != self.last_sign {
                self.switches += 1;
            }
            self.last_sign = sg;
        }
    }

    /// The summary (all zeros if no sample had `t ≥ from`).
    pub fn finish(&self) -> Metrics {
        let n = self.n.max(1) as f64;
        let duration = self.last_t - self.first_t;
        Metrics {
            max_abs_e: self.max_abs_e,
            frac_violation: self.violations as f64 / n,
            frac_active: self.active as f64 / n,
            rms_u: (self.sum_u2 / n).sqrt(),
            max_abs_u: self.max_abs_u,
            mean_u_plus: self.sum_u_plus / n,
            max_u_plus: self.max_u_plus,
            switches_per_s: if duration > 0.0 {
                self.switches as f64 / duration
            } else {
                0.0
            },
            samples: self.n,
        }
    }
}
