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
    let n = *tp.null_space();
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
    let n1 = *tp.null_space();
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
