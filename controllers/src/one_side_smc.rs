//! One-side sliding mode control for inequality constraints `φ_i(x) ≤ 0`, paper B §3:
//! the control equality (eq. 10), the modified constraint with its approach speed (eq. 19) and
//! the adaptive switching gain (ASG, eq. 21, also used per weight as eqs. 31 and 41), with the
//! optional "relaxed" commutation over a few steps described at the end of §3.7.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// The commutation function `pos(x)` of paper B eq. (10): 1 if `x ≥ 0`, else 0.
///
/// Paper B footnote 1: `pos(0) = 1` "to be conservative ... in order to guarantee the
/// fulfillment of the inequality constraints". `NaN` gives 0.
#[inline]
pub fn pos(x: f64) -> f64 {
    if x >= 0.0 { 1.0 } else { 0.0 }
}

/// The sign function of paper B eqs. (29), (39), (42), (49), (50): −1, 0 (at 0 and `NaN`) or 1.
#[inline]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Paper B eq. (19): the modified constraint `φ = σ + K σ̇`, where `K` sets how fast the boundary
/// `σ = 0` of the original constraint may be approached.
#[inline]
pub fn modified_constraint(sigma: f64, sigma_dot: f64, approach: f64) -> f64 {
    sigma + approach * sigma_dot
}

/// Paper B eq. (21): `f_ASG(A, B)` with `A = φ(k)`, `B = φ(k−1)`: 1 if `B > 0` and `A > 0`
/// (still outside after one step: raise the gain), −1 if `B > 0` and `A < 0` (crossed back: lower
/// the gain), 0 otherwise.
#[inline]
pub fn f_asg(current: f64, previous: f64) -> f64 {
    if previous > 0.0 && current > 0.0 {
        1.0
    } else if previous > 0.0 && current < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Paper B eq. (10): the control equality `v2m(pos(φ)) L_gφ u = −W pos(φ) u⁺` as `(A, b)` with
/// `A u = b`. `weights` is the diagonal of `W`; `u_plus` the switching gain `u⁺`.
///
/// Rows of inactive constraints (`φ_i < 0`) are zero in both `A` and `b`, so a pseudoinverse
/// gives them no degree of freedom.
pub fn one_side_equality<const R: usize, const N: usize>(
    lg_phi: &SMatrix<f64, R, N>,
    phi: &SVector<f64, R>,
    weights: &SVector<f64, R>,
    u_plus: f64,
) -> (SMatrix<f64, R, N>, SVector<f64, R>) {
    let mut a = *lg_phi;
    let mut b = SVector::<f64, R>::zeros();
    for i in 0..R {
        let z = pos(phi[i]);
        a.row_mut(i).scale_mut(z); // v2m(pos(φ)) L_gφ
        b[i] = -weights[i] * z * u_plus; // −W pos(φ) u⁺
    }
    (a, b)
}

/// Settings of one adaptive switching gain (paper B eq. 21).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AsgParams {
    /// Adaptation speed `μ` (gain units per second); 0 disables adaptation.
    pub mu: f64,
    /// Commutation window `k ≥ 1`: the gain rises only after the constraint stayed violated for
    /// `k` consecutive steps; `k = 1` is eq. (21) exactly, 2 or 3 is the "relaxed" variant of §3.7.
    pub relax_steps: u32,
    /// Lowest value the gain may take (not in the paper; 0 keeps the gain from changing sign).
    pub min: f64,
    /// Highest value the gain may take (not in the paper; `None` = unbounded).
    pub max: Option<f64>,
}

impl Default for AsgParams {
    fn default() -> Self {
        Self {
            mu: 0.0,
            relax_steps: 1,
            min: 0.0,
            max: None,
        }
    }
}

/// One adaptive switching gain (or one diagonal weight of `W`), paper B eq. (21):
/// `u⁺(k) = u⁺(k−1) + T_s μ f_ASG(φ(k), φ(k−1))`.
///
/// With `relax_steps = k > 1` the "raise" branch needs `φ > 0` over the last `k + 1` samples
/// (the boundary was not crossed within `k` steps); the "lower" branch is unchanged (`φ(k−1) > 0`,
/// `φ(k) < 0`). The first update after construction only records `φ` (there is no `φ(k−1)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveGain {
    value: f64,
    params: AsgParams,
    previous: Option<f64>,
    /// Consecutive samples with `φ > 0`, up to and including the previous one.
    violated_run: u32,
}

impl AdaptiveGain {
    /// A gain starting at `initial` (`u⁺(0)` or `W(0)`).
    pub fn new(initial: f64, params: AsgParams) -> Self {
        Self {
            value: initial,
            params,
            previous: None,
            violated_run: 0,
        }
    }

    /// Current value `u⁺(k)`.
    pub fn value(&self) -> f64 {
        self.value
    }

    /// `φ(k−1)`, if a sample was seen.
    pub fn previous_phi(&self) -> Option<f64> {
        self.previous
    }

    /// Paper B eq. (21): feeds `φ(k)` and the step `T_s`, returns `u⁺(k)`.
    pub fn update(&mut self, phi: f64, ts: f64) -> f64 {
        if let Some(prev) = self.previous {
            let window = self.params.relax_steps.max(1);
            let f = if prev > 0.0 && phi > 0.0 {
                // The run includes φ(k−1); with φ(k) it is run + 1 samples long.
                if self.violated_run + 1 > window {
                    1.0
                } else {
                    0.0
                }
            } else {
                f_asg(phi, prev)
            };
            let mut v = self.value + ts * self.params.mu * f;
            if v < self.params.min {
                v = self.params.min;
            }
            if let Some(max) = self.params.max
                && v > max
            {
                v = max;
            }
            self.value = v;
        }
        self.violated_run = if phi > 0.0 {
            self.violated_run.saturating_add(1)
        } else {
            0
        };
        self.previous = Some(phi);
        self.value
    }
}
