//! Paper B §6: one-side SMC of a DC motor; the paper's claims as assertions.

use controllers::dc_motor::{Case, DcMotor, Metrics, MotorParams, Sample, Simulation};

/// Discrete-time chattering allowance on |e| (deg/s), §3.6: the boundary is crossed by a band of
/// the order of T_s u⁺ (eq. 20) mapped through K_m.
const CHATTER: f64 = 0.01;

fn metrics(case: Case) -> Metrics {
    case.setup().metrics(6.0, 0.5)
}

#[test]
fn motor_model_eqs_44_45_steady_state_and_rk4() {
    let p = MotorParams::default();
    // Steady state under u: ω = K_t u / (b R + K_t K_e).
    let u = 10.0;
    let expected =
        p.torque_constant * u / (p.friction * p.resistance + p.torque_constant * p.back_emf);
    let mut m = DcMotor::new(p);
    for _ in 0..40_000 {
        m.step(u, 1e-3, 4);
    }
    assert!(
        (m.omega - expected).abs() < 1e-9,
        "{} vs {expected}",
        m.omega
    );
    assert!((p.omega_dot(m.omega, m.current)).abs() < 1e-9);
    assert!((p.current_dot(m.omega, m.current, u)).abs() < 1e-9);
}

#[test]
fn fsg_low_exceeds_e_max_during_some_phases() {
    let m = metrics(Case::FsgLow);
    assert!(m.max_abs_e > 2.0 + 1.0, "max |e| = {}", m.max_abs_e);
    assert!(
        m.frac_violation > 0.05,
        "violation fraction {}",
        m.frac_violation
    );
    assert!(
        m.frac_violation < 0.95,
        "only in some phases: {}",
        m.frac_violation
    );
}

#[test]
fn fsg_high_and_asg_keep_the_error_in_the_band() {
    for case in [Case::FsgHigh, Case::Asg] {
        let m = metrics(case);
        assert!(
            m.max_abs_e <= 2.0 + CHATTER,
            "{}: max |e| = {}",
            case.name(),
            m.max_abs_e
        );
        assert!(
            m.frac_active > 0.0 && m.frac_active < 1.0,
            "{}: one-side acts part time",
            case.name()
        );
    }
}

#[test]
fn asg_uses_less_gain_and_less_control_than_fsg_high() {
    let high = metrics(Case::FsgHigh);
    let asg = metrics(Case::Asg);
    assert!(
        asg.max_u_plus < high.max_u_plus,
        "{} vs {}",
        asg.max_u_plus,
        high.max_u_plus
    );
    assert!(asg.mean_u_plus < 0.5 * high.mean_u_plus);
    assert!(asg.rms_u < high.rms_u, "{} vs {}", asg.rms_u, high.rms_u);
    assert!(asg.max_abs_u < high.max_abs_u);
}

#[test]
fn asg_gain_actually_adapts() {
    let setup = Case::Asg.setup();
    let mut min = f64::INFINITY;
    let mut max: f64 = 0.0;
    setup.run(6.0, |s: &Sample| {
        min = min.min(s.control.u_plus);
        max = max.max(s.control.u_plus);
    });
    assert!(max > 45.0 + 10.0, "raised when needed: {max}");
    assert!(min < 45.0, "lowered when not: {min}");
}

#[test]
fn conventional_holds_zero_error_while_switching_continually() {
    let conv = metrics(Case::Conventional);
    assert!(conv.max_abs_e < 0.25 * 2.0, "e near 0: {}", conv.max_abs_e);
    assert_eq!(conv.frac_active, 1.0, "always switching");
    assert!(
        conv.switches_per_s > 100.0,
        "{} switches/s",
        conv.switches_per_s
    );
    let one = metrics(Case::OneSide);
    assert!(
        one.max_abs_e <= 2.0 + CHATTER,
        "one-side stays in band: {}",
        one.max_abs_e
    );
    assert!(one.max_abs_e > 1.0, "but uses the band: {}", one.max_abs_e);
    assert!(
        one.frac_active < 0.5,
        "acts only part of the time: {}",
        one.frac_active
    );
    assert!(one.rms_u < conv.rms_u);
}

#[test]
fn conventional_case_starts_with_a_reaching_phase() {
    // §6.3: ω_ref(0) = 5 deg/s while the motor is at rest: |e(0)| > e_max.
    let mut first = None;
    Case::Conventional
        .setup()
        .run(0.0, |s| first = Some(s.control.error));
    assert_eq!(first, Some(5.0));
}

#[test]
fn simulation_is_deterministic() {
    let setup: Simulation = Case::Asg.setup();
    let mut a = Vec::new();
    setup.run(1.0, |s| {
        a.push(s.control.voltage.to_bits() ^ s.omega.to_bits())
    });
    let mut b = Vec::new();
    setup.run(1.0, |s| {
        b.push(s.control.voltage.to_bits() ^ s.omega.to_bits())
    });
    assert_eq!(a, b);
}

#[test]
fn case_names_round_trip() {
    for c in Case::ALL {
        assert_eq!(Case::from_name(c.name()), Some(c));
    }
    assert_eq!(Case::from_name("nope"), None);
}
