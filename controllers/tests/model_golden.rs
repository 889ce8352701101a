//! Robot models against the reference values (Pinocchio 4.1.0 on the public URDFs), copied into
//! `tests/data/` from the project's shared golden files.

use controllers::model::panda::{Frame, Panda};
use controllers::model::{Jacobian, JointMatrix, Joints, sawyer};
use nalgebra::{Isometry3, Matrix4};
use serde_json::Value;

const PANDA: &str = include_str!("data/panda_golden.json");
const SAWYER: &str = include_str!("data/sawyer_golden.json");

fn parse(s: &str) -> Value {
    serde_json::from_str(s).expect("golden JSON parses")
}

fn matrix<const R: usize, const C: usize>(v: &Value) -> nalgebra::SMatrix<f64, R, C> {
    let rows = v.as_array().expect("rows");
    assert_eq!(rows.len(), R);
    nalgebra::SMatrix::<f64, R, C>::from_fn(|i, j| {
        let row = rows[i].as_array().expect("row");
        assert_eq!(row.len(), C);
        row[j].as_f64().expect("number")
    })
}

fn vector7(v: &Value) -> Joints {
    let a = v.as_array().expect("array");
    assert_eq!(a.len(), 7);
    Joints::from_fn(|i, _| a[i].as_f64().expect("number"))
}

fn homogeneous(t: &Isometry3<f64>) -> Matrix4<f64> {
    t.to_homogeneous()
}

fn max_abs_diff<const R: usize, const C: usize>(
    a: &nalgebra::SMatrix<f64, R, C>,
    b: &nalgebra::SMatrix<f64, R, C>,
) -> f64 {
    (a - b).abs().max()
}

fn check<const R: usize, const C: usize>(
    what: &str,
    got: &nalgebra::SMatrix<f64, R, C>,
    want: &nalgebra::SMatrix<f64, R, C>,
    tol: f64,
) {
    let d = max_abs_diff(got, want);
    assert!(
        d <= tol,
        "{what}: max |diff| = {d:e} > {tol:e}\ngot {got}\nwant {want}"
    );
}

const PANDA_CONFIGS: [&str; 3] = ["q_zero", "q_ready", "q_c"];
const SAWYER_CONFIGS: [&str; 4] = ["q_zero", "q_neutral", "q_seed", "q_c"];
const FRAMES: [(Frame, &str); 3] = [
    (Frame::Flange, "panda_link8"),
    (Frame::Hand, "panda_hand"),
    (Frame::Tcp, "panda_hand_tcp"),
];

#[test]
fn panda_poses_match_golden_to_1e9() {
    let g = parse(PANDA);
    for with_hand in [false, true] {
        let panda = Panda::new(with_hand);
        for name in PANDA_CONFIGS {
            let c = &g["configs"][name];
            let q = vector7(&c["q"]);
            for (frame, urdf) in FRAMES {
                let want: Matrix4<f64> = matrix(&c[format!("T_{urdf}")]);
                check(
                    &format!("{name} T {urdf}"),
                    &homogeneous(&panda.pose(&q, frame)),
                    &want,
                    1e-9,
                );
                check(
                    &format!("{name} T {urdf} (matrix)"),
                    &panda.pose_matrix(&q, frame),
                    &want,
                    1e-9,
                );
            }
        }
    }
}

#[test]
fn panda_jacobians_match_golden_to_1e9() {
    let g = parse(PANDA);
    let panda = Panda::new(true);
    for name in PANDA_CONFIGS {
        let c = &g["configs"][name];
        let q = vector7(&c["q"]);
        for (frame, urdf) in FRAMES {
            let want: Jacobian = matrix(&c[format!("J_{urdf}")]);
            check(
                &format!("{name} J {urdf}"),
                &panda.jacobian(&q, frame),
                &want,
                1e-9,
            );
            let (t, j) = panda.pose_and_jacobian(&q, frame);
            check(&format!("{name} J {urdf} (pair)"), &j, &want, 1e-9);
            check(
                &format!("{name} T {urdf} (pair)"),
                &homogeneous(&t),
                &matrix(&c[format!("T_{urdf}")]),
                1e-9,
            );
            // Tool-axes Jacobian = blockdiag(Rᵀ, Rᵀ)·J_base with R from the golden pose.
            let t: Matrix4<f64> = matrix(&c[format!("T_{urdf}")]);
            let rt = t.fixed_view::<3, 3>(0, 0).transpose();
            let mut want_tool = Jacobian::zeros();
            want_tool
                .fixed_view_mut::<3, 7>(0, 0)
                .copy_from(&(rt * want.fixed_view::<3, 7>(0, 0)));
            want_tool
                .fixed_view_mut::<3, 7>(3, 0)
                .copy_from(&(rt * want.fixed_view::<3, 7>(3, 0)));
            check(
                &format!("{name} J_tool {urdf}"),
                &panda.jacobian_tool(&q, frame),
                &want_tool,
                1e-9,
            );
        }
    }
}

#[test]
fn panda_mass_matrix_and_gravity_match_golden_to_1e6() {
    let g = parse(PANDA);
    for (with_hand, suffix) in [(false, "arm_only"), (true, "arm_hand")] {
        let panda = Panda::new(with_hand);
        for name in PANDA_CONFIGS {
            let c = &g["configs"][name];
            let q = vector7(&c["q"]);
            let m_want: JointMatrix = matrix(&c[format!("M_{suffix}")]);
            check(
                &format!("{name} M {suffix}"),
                &panda.mass_matrix(&q),
                &m_want,
                1e-6,
            );
            let g_want = vector7(&c[format!("g_{suffix}")]);
            check(
                &format!("{name} g {suffix}"),
                &panda.gravity(&q),
                &g_want,
                1e-6,
            );
            // Full inverse dynamics at rest is gravity.
            let z = Joints::zeros();
            check(
                &format!("{name} rnea(q,0,0) {suffix}"),
                &panda.rnea(&q, &z, &z),
                &g_want,
                1e-6,
            );
        }
    }
}

#[test]
fn sawyer_kinematics_match_golden_to_1e9() {
    let g = parse(SAWYER);
    for name in SAWYER_CONFIGS {
        let c = &g["configs"][name];
        let q = vector7(&c["q"]);
        let t_want: Matrix4<f64> = matrix(&c["T_base_right_hand"]);
        let jb_want: Jacobian = matrix(&c["J_base"]);
        let jt_want: Jacobian = matrix(&c["J_tool"]);
        check(
            &format!("{name} T"),
            &homogeneous(&sawyer::forward_kinematics(&q)),
            &t_want,
            1e-9,
        );
        check(
            &format!("{name} T (matrix)"),
            &sawyer::forward_kinematics_matrix(&q),
            &t_want,
            1e-9,
        );
        check(
            &format!("{name} J_base"),
            &sawyer::jacobian_base(&q),
            &jb_want,
            1e-9,
        );
        check(
            &format!("{name} J_tool"),
            &sawyer::jacobian_tool(&q),
            &jt_want,
            1e-9,
        );
        let (t, jb, jt) = sawyer::kinematics(&q);
        check(&format!("{name} T (kin)"), &homogeneous(&t), &t_want, 1e-9);
        check(&format!("{name} J_base (kin)"), &jb, &jb_want, 1e-9);
        check(&format!("{name} J_tool (kin)"), &jt, &jt_want, 1e-9);
    }
}

#[test]
fn sawyer_neutral_hand_position_matches_spec() {
    // Spec §3: at neutral, right_hand sits at (0.4496, 0.1603, 0.2158) m in base.
    let q = Joints::from_column_slice(&sawyer::NEUTRAL);
    let p = sawyer::forward_kinematics(&q).translation.vector;
    assert!((p.x - 0.4496).abs() < 1e-4, "{p}");
    assert!((p.y - 0.1603).abs() < 1e-4, "{p}");
    assert!((p.z - 0.2158).abs() < 1e-4, "{p}");
}

#[test]
fn sawyer_seed_home_is_inside_limits_without_wrapping() {
    // Paper B's home q0 has j6 = 190.22° (> π): inside the ±270° range, and not wrapped.
    let deg = [0.17, -67.15, -0.12, 124.73, 0.12, 32.32, 190.22_f64];
    let q = Joints::from_fn(|i, _| deg[i].to_radians());
    let lim = sawyer::limits();
    assert!(lim.position_ok(&q));
    let wrapped = {
        let mut w = q;
        w[6] -= 2.0 * std::f64::consts::PI;
        w
    };
    // The wrapped angle has the same pose (up to rounding), but is a different joint position.
    let a = sawyer::forward_kinematics(&q).to_homogeneous();
    let b = sawyer::forward_kinematics(&wrapped).to_homogeneous();
    assert!((a - b).abs().max() < 1e-12);
    assert_eq!(sawyer::JOINT_NAMES[6], "right_j6");
}

#[test]
fn panda_friction_matches_authors_code() {
    // Spec §1.3 check: the authors' C++ Friction() at this dq.
    let dq = Joints::from_column_slice(&[0.5, -0.5, 1.0, -1.0, 0.1, 0.0, -0.05]);
    let want = Joints::from_column_slice(&[
        0.213076, -0.475355, 0.393763, -0.698375, 0.156863, 0.0, -0.071710,
    ]);
    let got = Panda::friction(&dq);
    check("friction", &got, &want, 1e-6);
    assert_eq!(Panda::friction(&Joints::zeros()), Joints::zeros());
}

#[test]
fn panda_limits_match_fci_table() {
    let l = Panda::limits();
    assert_eq!(l.q_max[3], -0.0698);
    assert_eq!(l.q_min[5], -0.0175);
    assert_eq!(l.dq_max[4], 2.61);
    assert_eq!(l.tau_max[4], 12.0);
    assert_eq!(l.ddq_max.map(|a| a[1]), Some(7.5));
    assert_eq!(l.dtau_max, Some(Joints::from_element(1000.0)));
    // q = 0 violates J4's upper limit; the docs' ready pose does not.
    assert!(!l.position_ok(&Joints::zeros()));
    let ready = Joints::from_column_slice(&[
        0.0,
        -std::f64::consts::FRAC_PI_4,
        0.0,
        -3.0 * std::f64::consts::FRAC_PI_4,
        0.0,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::FRAC_PI_4,
    ]);
    assert!(l.position_ok(&ready));
}
