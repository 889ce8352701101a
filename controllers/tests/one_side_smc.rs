//! Paper B eqs. (10), (19), (21): one-side SMC and adaptive switching gain.

use controllers::one_side_smc::{
    AdaptiveGain, AsgParams, f_asg, modified_constraint, one_side_equality, pos, sign,
};
use nalgebra::{SMatrix, SVector};

#[test]
fn pos_is_one_at_zero_and_sign_is_zero_at_zero() {
    assert_eq!(pos(0.0), 1.0, "footnote 1: pos(0) = 1");
    assert_eq!(pos(-0.0), 1.0);
    assert_eq!(pos(1e-300), 1.0);
    assert_eq!(pos(-1e-300), 0.0);
    assert_eq!(pos(f64::NAN), 0.0);
    assert_eq!(sign(0.0), 0.0);
    assert_eq!(sign(-2.0), -1.0);
    assert_eq!(sign(3.0), 1.0);
}

#[test]
fn modified_constraint_eq19() {
    assert!((modified_constraint(-0.1, 3.0, 0.05) - 0.05).abs() < 1e-15);
    // Approaching the boundary fast activates the constraint before σ reaches 0.
    assert!(modified_constraint(-0.01, 1.0, 0.05) > 0.0);
    assert!(modified_constraint(-0.01, -1.0, 0.05) < 0.0);
}

#[test]
fn control_equality_eq10_rows_and_values() {
    let lg = SMatrix::<f64, 3, 2>::from_row_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let phi = SVector::<f64, 3>::new(0.2, -0.1, 0.0);
    let w = SVector::<f64, 3>::new(2.0, 3.0, 4.0);
    let (a, b) = one_side_equality(&lg, &phi, &w, 0.5);
    assert_eq!(a.row(0), lg.row(0));
    assert_eq!(a.row(1).norm(), 0.0, "inactive row is zero");
    assert_eq!(a.row(2), lg.row(2), "φ = 0 counts as active");
    assert_eq!(b, SVector::<f64, 3>::new(-1.0, 0.0, -2.0));
}

#[test]
fn one_side_smc_keeps_a_drifting_integrator_in_the_allowed_region() {
    // ẋ = d + u with drift d = 1 pushing out of x ≤ 1; φ = x − 1 (K = 0), L_gφ = 1.
    // Theorem 1: u⁺ > max(L_fφ, 0) / W = 1 suffices; the state then chatters at the boundary
    // within T_s u⁺ W (eq. 20) and never leaves it by more.
    let ts = 1e-3;
    let u_plus = 2.0;
    let mut x = 0.0;
    let mut max_x: f64 = 0.0;
    let mut active = 0;
    for _ in 0..5000 {
        let phi = SVector::<f64, 1>::new(x - 1.0);
        let (a, b) = one_side_equality(
            &SMatrix::<f64, 1, 1>::new(1.0),
            &phi,
            &SVector::<f64, 1>::new(1.0),
            u_plus,
        );
        let u = if a[(0, 0)] != 0.0 {
            b[0] / a[(0, 0)]
        } else {
            0.0
        };
        if u != 0.0 {
            active += 1;
        }
        x += ts * (1.0 + u);
        max_x = max_x.max(x);
    }
    assert!(max_x <= 1.0 + ts * u_plus + 1e-12, "max x = {max_x}");
    assert!(
        active > 1000 && active < 5000,
        "acts only part of the time: {active}"
    );
}

#[test]
fn f_asg_table_eq21() {
    assert_eq!(f_asg(0.1, 0.2), 1.0);
    assert_eq!(f_asg(-0.1, 0.2), -1.0);
    assert_eq!(f_asg(0.1, -0.2), 0.0);
    assert_eq!(f_asg(-0.1, -0.2), 0.0);
    assert_eq!(f_asg(0.0, 0.2), 0.0, "remaining cases");
    assert_eq!(f_asg(0.1, 0.0), 0.0);
}

#[test]
fn adaptive_gain_eq21_increments() {
    let params = AsgParams {
        mu: 100.0,
        ..AsgParams::default()
    };
    let mut g = AdaptiveGain::new(5.0, params);
    let ts = 0.01;
    assert_eq!(g.update(0.5, ts), 5.0, "first sample: no φ(k−1)");
    assert_eq!(g.update(0.4, ts), 6.0, "still outside: +T_s μ");
    assert_eq!(g.update(0.3, ts), 7.0);
    assert_eq!(g.update(-0.1, ts), 6.0, "crossed: −T_s μ");
    assert_eq!(g.update(0.2, ts), 6.0, "entered from inside: 0");
    assert_eq!(g.update(-0.2, ts), 5.0);
    assert_eq!(g.update(-0.3, ts), 5.0);
}

#[test]
fn adaptive_gain_relaxed_commutation_and_floor() {
    let params = AsgParams {
        mu: 100.0,
        relax_steps: 3,
        min: 0.5,
        max: Some(2.5),
    };
    let mut g = AdaptiveGain::new(1.0, params);
    let ts = 0.01;
    g.update(0.1, ts); // run 1
    assert_eq!(g.update(0.1, ts), 1.0, "2 samples outside < 3 + 1");
    assert_eq!(g.update(0.1, ts), 1.0, "3 samples outside < 4");
    assert_eq!(g.update(0.1, ts), 2.0, "4 samples outside: raise");
    assert_eq!(g.update(0.1, ts), 2.5, "capped at max");
    assert_eq!(g.update(-0.1, ts), 1.5, "crossed: lower");
    g.update(0.1, ts);
    assert_eq!(g.update(-0.1, ts), 0.5);
    g.update(0.1, ts);
    assert_eq!(g.update(-0.1, ts), 0.5, "floored at min");
}
