//! Paper B §2.3: SVD pseudoinverse with a singular-value tolerance.

use controllers::pinv::{pinv, pinv_with_rank, singular_values};
use nalgebra::{SMatrix, SVector};

/// Small deterministic generator (tests must be reproducible).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn matrix<const R: usize, const C: usize>(&mut self) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| self.next())
    }
}

/// The four Moore–Penrose conditions, to `tol` relative to the norms involved.
fn assert_moore_penrose<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    x: &SMatrix<f64, C, R>,
    tol: f64,
) {
    let axa = a * x * a;
    let xax = x * a * x;
    let ax = a * x;
    let xa = x * a;
    let scale_a = a.norm().max(1.0);
    let scale_x = x.norm().max(1.0);
    assert!(
        (axa - a).norm() <= tol * scale_a,
        "A X A != A: {}",
        (axa - a).norm()
    );
    assert!(
        (xax - x).norm() <= tol * scale_x,
        "X A X != X: {}",
        (xax - x).norm()
    );
    assert!(
        (ax - ax.transpose()).norm() <= tol * scale_a * scale_x,
        "A X not symmetric"
    );
    assert!(
        (xa - xa.transpose()).norm() <= tol * scale_a * scale_x,
        "X A not symmetric"
    );
}

#[test]
fn full_rank_wide_and_tall_match_the_closed_forms() {
    let mut g = Lcg(1);
    for _ in 0..50 {
        // Wide (full row rank): A† = Aᵀ (A Aᵀ)⁻¹.
        let a: SMatrix<f64, 3, 7> = g.matrix();
        let x = pinv(&a, 1e-12);
        let closed = a.transpose() * (a * a.transpose()).try_inverse().unwrap();
        assert!((x - closed).norm() < 1e-10 * closed.norm());
        assert_moore_penrose(&a, &x, 1e-12);
        // Tall (full column rank): A† = (Aᵀ A)⁻¹ Aᵀ.
        let b: SMatrix<f64, 7, 4> = g.matrix();
        let y = pinv(&b, 1e-12);
        let closed = (b.transpose() * b).try_inverse().unwrap() * b.transpose();
        assert!((y - closed).norm() < 1e-10 * closed.norm());
        assert_moore_penrose(&b, &y, 1e-12);
        // Square invertible: A† = A⁻¹.
        let c: SMatrix<f64, 7, 7> = g.matrix();
        let z = pinv(&c, 1e-12);
        let inv = c.try_inverse().unwrap();
        assert!((z - inv).norm() < 1e-8 * inv.norm());
    }
}

#[test]
fn singular_values_match_nalgebra_svd() {
    let mut g = Lcg(7);
    for _ in 0..20 {
        let a: SMatrix<f64, 6, 7> = g.matrix();
        let ours = singular_values(&a);
        let mut theirs: Vec<f64> = a
            .svd(false, false)
            .singular_values
            .iter()
            .copied()
            .collect();
        theirs.sort_by(|x, y| y.total_cmp(x));
        for k in 0..6 {
            assert!(
                (ours[k] - theirs[k]).abs() < 1e-12,
                "{ours:?} vs {theirs:?}"
            );
        }
        assert_eq!(ours[6], 0.0, "padding beyond min(R, C)");
    }
}

#[test]
fn rank_deficient_matrices_satisfy_moore_penrose() {
    let mut g = Lcg(3);
    for _ in 0..50 {
        // 6x7 of rank 3: product of 6x3 and 3x7.
        let l: SMatrix<f64, 6, 3> = g.matrix();
        let r: SMatrix<f64, 3, 7> = g.matrix();
        let a = l * r;
        let res = pinv_with_rank(&a, 1e-9);
        assert_eq!(res.rank, 3);
        assert_moore_penrose(&a, &res.matrix, 1e-9);
        // Matches nalgebra's SVD-based pseudoinverse.
        let reference = a.pseudo_inverse(1e-9).unwrap();
        assert!((res.matrix - reference).norm() < 1e-8 * reference.norm());
    }
}

#[test]
fn zero_and_zero_rows_give_zero_contribution() {
    let z = SMatrix::<f64, 3, 7>::zeros();
    let res = pinv_with_rank(&z, 1e-6);
    assert_eq!(res.rank, 0);
    assert_eq!(res.matrix, SMatrix::<f64, 7, 3>::zeros());
    // A matrix whose second row is all zeros (an inactive constraint): the corresponding column
    // of A† is zero, so b's second entry is ignored.
    let mut g = Lcg(11);
    let mut a: SMatrix<f64, 3, 7> = g.matrix();
    a.row_mut(1).fill(0.0);
    let x = pinv(&a, 1e-9);
    assert!(x.column(1).norm() == 0.0);
    assert_moore_penrose(&a, &x, 1e-12);
}

#[test]
fn near_singular_values_below_tolerance_are_zeroed_without_blow_up() {
    // A = U diag(1, 0.5, 1e-9) Vᵀ built from two orthogonal rotations.
    let mut g = Lcg(5);
    let u = g.matrix::<3, 3>().qr().q();
    let v = g.matrix::<7, 7>().qr().q();
    let mut s = SMatrix::<f64, 3, 7>::zeros();
    s[(0, 0)] = 1.0;
    s[(1, 1)] = 0.5;
    s[(2, 2)] = 1e-9;
    let a = u * s * v.transpose();
    // Without tolerance the tiny singular value is inverted: huge entries.
    let raw = pinv(&a, 0.0);
    assert!(raw.norm() > 1e8);
    // With tolerance 1e-6 it is dropped: ‖A†‖₂ = 1/0.5 = 2 and the result is the pseudoinverse
    // of the truncated matrix.
    let res = pinv_with_rank(&a, 1e-6);
    assert_eq!(res.rank, 2);
    let sv = singular_values(&res.matrix);
    assert!(
        (sv[0] - 2.0).abs() < 1e-9 && (sv[1] - 1.0).abs() < 1e-9 && sv[2] < 1e-9,
        "{sv:?}"
    );
    let mut s2 = s;
    s2[(2, 2)] = 0.0;
    let truncated = u * s2 * v.transpose();
    assert_moore_penrose(&truncated, &res.matrix, 1e-9);
    // A bounded right-hand side gives a bounded solution.
    let b = SVector::<f64, 3>::new(1.0, 1.0, 1.0);
    assert!(
        (res.matrix * b).norm() <= 2.0 * b.norm() + 1e-9,
        "‖A†‖₂ ‖b‖ bound"
    );
}

#[test]
fn deterministic_bit_for_bit() {
    let mut g = Lcg(9);
    let a: SMatrix<f64, 6, 7> = g.matrix();
    let x1 = pinv(&a, 1e-6);
    let x2 = pinv(&a, 1e-6);
    assert!(
        x1.iter()
            .zip(x2.iter())
            .all(|(p, q)| p.to_bits() == q.to_bits())
    );
}

#[test]
fn non_finite_input_does_not_panic() {
    let mut a = SMatrix::<f64, 3, 7>::zeros();
    a[(0, 0)] = f64::NAN;
    a[(1, 1)] = f64::INFINITY;
    let _ = pinv(&a, 1e-6);
}
