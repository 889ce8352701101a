//! Paper B eqs. (5)–(7): task-priority redundancy resolution.

use controllers::one_side_smc::one_side_equality;
use controllers::task_priority::TaskPriority;
use nalgebra::{SMatrix, SVector};

fn a1() -> SMatrix<f64, 2, 7> {
    SMatrix::<f64, 2, 7>::from_row_slice(&[
        1.0, 0.5, 0.0, -0.3, 0.2, 0.0, 0.1, //
        0.0, 1.0, 0.7, 0.0, -0.4, 0.3, 0.0,
    ])
}

fn a2() -> SMatrix<f64, 3, 7> {
    SMatrix::<f64, 3, 7>::from_row_slice(&[
        0.2, 0.0, 1.0, 0.4, 0.0, -0.6, 0.3, //
        0.0, 0.3, 0.0, 1.0, 0.5, 0.0, -0.2, //
        0.6, -0.1, 0.2, 0.0, 1.0, 0.4, 0.0,
    ])
}

#[test]
fn first_level_is_exact_and_second_uses_only_the_null_space() {
    let b1 = SVector::<f64, 2>::new(0.3, -0.2);
    let b2 = SVector::<f64, 3>::new(1.0, 0.5, -0.7);
    let mut tp = TaskPriority::<7>::new(1e-9);
    let l1 = tp.add_level(&a1(), &b1);
    assert_eq!(l1.rank, 2);
    assert!(
        (a1() * tp.solution() - b1).norm() < 1e-12,
        "level 1 solved exactly"
    );
    let l2 = tp.add_level(&a2(), &b2);
    assert_eq!(l2.rank, 3, "2 + 3 rows on 7 joints: all feasible");
    // Level 2 does not disturb level 1: its contribution is in the null space of A1.
    assert!((a1() * l2.contribution).norm() < 1e-12);
    assert!((a1() * tp.solution() - b1).norm() < 1e-12);
    assert!(
        (a2() * tp.solution() - b2).norm() < 1e-10,
        "level 2 also exact here"
    );
    // N_2 is a projector orthogonal to both row spaces.
    let n = tp.null_space();
    assert!((n * n - n).norm() < 1e-10);
    assert!((a1() * n).norm() < 1e-12 && (a2() * n).norm() < 1e-10);
    assert!(
        (n.trace() - 2.0).abs() < 1e-10,
        "7 - 2 - 3 = 2 free directions"
    );
}

#[test]
fn conflicting_lower_level_is_minimised_not_imposed() {
    // Level 2 asks for the same row as level 1 with a different value: level 1 wins.
    let a = SMatrix::<f64, 1, 7>::from_row_slice(&[1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let mut tp = TaskPriority::<7>::new(1e-9);
    tp.add_level(&a, &SVector::<f64, 1>::new(1.0));
    let l2 = tp.add_level(&a, &SVector::<f64, 1>::new(-5.0));
    assert_eq!(l2.rank, 0, "no freedom left in that direction");
    assert!((a * tp.solution())[0] - 1.0 < 1e-12);
    assert!(l2.contribution.norm() < 1e-12);
}

#[test]
fn inactive_constraint_rows_take_no_degree_of_freedom() {
    // Level 1: two one-side constraints, the second inactive (φ < 0) -> its row is zeroed by
    // the activation matrix v2m(pos(φ)) of eq. (10).
    let lg = a1();
    let phi = SVector::<f64, 2>::new(0.01, -0.5);
    let w = SVector::<f64, 2>::new(1.0, 1.0);
    let (a, b) = one_side_equality(&lg, &phi, &w, 0.2);
    assert_eq!(a.row(1).norm(), 0.0);
    assert_eq!(b[1], 0.0);
    let mut tp = TaskPriority::<7>::new(1e-9);
    let l1 = tp.add_level(&a, &b);
    assert_eq!(l1.rank, 1);
    assert!(
        (tp.null_space().trace() - 6.0).abs() < 1e-10,
        "only one DOF used"
    );
    // The lower level gets exactly what it asks for in the direction of the inactive row.
    let a_low = lg.fixed_rows::<1>(1).into_owned();
    tp.add_level(&a_low, &SVector::<f64, 1>::new(0.4));
    assert!(((a_low * tp.solution())[0] - 0.4).abs() < 1e-12);
    assert!(
        ((lg.row(0) * tp.solution())[0] + 0.2).abs() < 1e-12,
        "active row: −W u⁺"
    );
}

#[test]
fn last_level_with_identity_fills_the_remaining_null_space() {
    // The pattern of paper B line 23 (A4 = I): the home-posture level is projected.
    let b1 = SVector::<f64, 2>::new(0.3, -0.2);
    let b4 = SVector::<f64, 7>::from_fn(|i, _| i as f64 * 0.1 - 0.3);
    let mut tp = TaskPriority::<7>::new(1e-9);
    tp.add_level(&a1(), &b1);
    let n1 = tp.null_space();
    let before = *tp.solution();
    let l4 = tp.add_last_level(&SMatrix::<f64, 7, 7>::identity(), &b4);
    assert_eq!(l4.rank, 5);
    assert!((l4.contribution - n1 * (b4 - before)).norm() < 1e-12);
    assert!((a1() * tp.solution() - b1).norm() < 1e-12);
}

#[test]
fn identity_last_level_shortcut_equals_the_svd_path() {
    // Three levels stacked, then A4 = I both ways: (I N3)† = N3 for a projector.
    let mut a = TaskPriority::<7>::new(1e-9);
    a.add_level(&a1(), &SVector::<f64, 2>::new(0.3, -0.2));
    a.add_level(&a2(), &SVector::<f64, 3>::new(1.0, 0.5, -0.7));
    let mut b = a;
    let b4 = SVector::<f64, 7>::from_fn(|i, _| (i as f64).sin());
    let la = a.add_last_level(&SMatrix::<f64, 7, 7>::identity(), &b4);
    let lb = b.add_last_level_identity(&b4);
    assert_eq!(la.rank, 2);
    assert_eq!(lb.rank, 2);
    assert!((la.contribution - lb.contribution).norm() < 1e-12);
}

/// The recursion of eqs. (6)–(7) written out with the SVD pseudoinverse on the explicit
/// projector: the reference the solver's QR fast path must equal.
fn reference_levels(
    levels: &[(SMatrix<f64, 6, 7>, SVector<f64, 6>)],
    b4: &SVector<f64, 7>,
    tol: f64,
) -> (Vec<(SVector<f64, 7>, usize)>, SVector<f64, 7>) {
    use controllers::pinv::pinv_with_rank;
    let mut x = SVector::<f64, 7>::zeros();
    let mut n = SMatrix::<f64, 7, 7>::identity();
    let mut out = Vec::new();
    for (a, b) in levels {
        let an = a * n;
        let p = pinv_with_rank(&an, tol);
        let c = p.matrix * (b - a * x);
        x += c;
        n *= SMatrix::<f64, 7, 7>::identity() - p.matrix * an;
        out.push((c, p.rank));
    }
    let c4 = n * (b4 - x);
    out.push((c4, n.trace().round() as usize));
    (out, x + c4)
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(400))]
    /// The QR fast path (full-rank levels) and the SVD fallback (a level with a repeated row, a
    /// tiny singular value, or one more row than freedom left) give the SVD recursion's ranks
    /// and contributions, level by level, for levels with inactive (zero) rows as in eq. (10).
    #[test]
    fn the_solver_equals_the_svd_recursion(
        entries in proptest::collection::vec(-1.0f64..1.0, 3 * 42 + 3 * 6 + 7),
        rows in proptest::collection::vec(0usize..=6, 3),
        zero_mask in proptest::collection::vec(proptest::bool::weighted(0.3), 18),
        degenerate in 0usize..4,
    ) {
        let tol = 1e-3;
        let mut levels = Vec::new();
        for l in 0..3 {
            let mut a = SMatrix::<f64, 6, 7>::from_fn(|i, j| entries[l * 42 + i * 7 + j]);
            let b = SVector::<f64, 6>::from_fn(|i, _| entries[126 + l * 6 + i]);
            for i in rows[l]..6 {
                a.row_mut(i).fill(0.0);
            }
            for i in 0..6 {
                if zero_mask[l * 6 + i] {
                    a.row_mut(i).fill(0.0);
                }
            }
            match (degenerate, l) {
                // A row repeated: rank-deficient level (SVD path).
                (1, 1) => { let r = a.row(0).into_owned(); a.set_row(1, &r); }
                // A row that is almost the first: a singular value near the tolerance.
                (2, 0) => { let r = a.row(0).into_owned() + a.row(1).into_owned() * 1e-4; a.set_row(2, &r); }
                _ => {}
            }
            levels.push((a, b));
        }
        let b4 = SVector::<f64, 7>::from_fn(|i, _| entries[144 + i]);
        let (want, want_x) = reference_levels(&levels, &b4, tol);
        let mut tp = TaskPriority::<7>::new(tol);
        for (k, (a, b)) in levels.iter().enumerate() {
            let got = tp.add_level(a, b);
            proptest::prop_assert_eq!(got.rank, want[k].1, "level {} rank", k);
            let err = (got.contribution - want[k].0).norm();
            proptest::prop_assert!(err < 1e-8 * (1.0 + want[k].0.norm()), "level {k}: {err}");
        }
        let got4 = tp.add_last_level_identity(&b4);
        proptest::prop_assert_eq!(got4.rank, want[3].1);
        proptest::prop_assert!((got4.contribution - want[3].0).norm() < 1e-8 * (1.0 + want[3].0.norm()));
        proptest::prop_assert!((tp.solution() - want_x).norm() < 1e-8 * (1.0 + want_x.norm()));
    }
}
