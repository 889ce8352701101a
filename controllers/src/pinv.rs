//! Moore–Penrose pseudoinverse through a singular value decomposition with a singular-value
//! tolerance (paper B §2.3: "the mentioned pseudoinverse may be computed via the SVD method and
//! using a tolerance to set to zero the very small singular values in order to avoid extremely
//! large values for the commanded accelerations").
//!
//! The SVD is a one-sided (Hestenes) Jacobi SVD written for fixed-size nalgebra matrices: it works
//! in place on a stack copy, allocates nothing, runs a bounded number of sweeps and is
//! deterministic (same input bits, same output bits). One-sided Jacobi computes small singular
//! values to high relative accuracy, which is what the tolerance test needs.
//!
//! For an `R x C` matrix the rotations are applied to the columns of `A` when `R >= C` and to the
//! columns of `Aᵀ` otherwise, so the work scales with `min(R, C)²`.

use nalgebra::SMatrix;

/// Upper bound on Jacobi sweeps. Quadratic convergence needs about 6–10 sweeps for the sizes used
/// here (≤ 7); the bound only guards against non-finite input.
const MAX_SWEEPS: usize = 40;

/// Result of [`pinv_with_rank`]: the pseudoinverse and how many singular values were kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinv<const R: usize, const C: usize> {
    /// The pseudoinverse `A†` (`C x R`).
    pub matrix: SMatrix<f64, C, R>,
    /// Number of singular values strictly above the tolerance (the numerical rank).
    pub rank: usize,
}

/// Paper B §2.3: the Moore–Penrose pseudoinverse `A†` of `a`, with every singular value
/// `s <= tolerance` treated as zero (absolute tolerance, in the units of `a`).
///
/// A zero matrix gives a zero pseudoinverse (paper B uses `(0)† = 0`, eq. 49). Non-finite input
/// gives non-finite output; the routine never panics and never allocates.
pub fn pinv<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    tolerance: f64,
) -> SMatrix<f64, C, R> {
    pinv_with_rank(a, tolerance).matrix
}

/// Paper B §2.3: as [`pinv`], also returning the numerical rank (singular values above
/// `tolerance`).
pub fn pinv_with_rank<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    tolerance: f64,
) -> Pinv<R, C> {
    if R >= C {
        // A = B Vᵀ with B = A V having orthogonal columns b_j = s_j u_j.
        // A† = V diag(1/s_j²) Bᵀ over the kept j.
        let mut b = *a;
        let v = jacobi_columns(&mut b);
        let mut out = SMatrix::<f64, C, R>::zeros();
        let mut rank = 0;
        for j in 0..C {
            let s2 = b.column(j).norm_squared();
            if s2.sqrt() > tolerance {
                rank += 1;
                out += (v.column(j) / s2) * b.column(j).transpose();
            }
        }
        Pinv { matrix: out, rank }
    } else {
        // Aᵀ = B Vᵀ, so A† = ((Aᵀ)†)ᵀ = B diag(1/s_j²) Vᵀ.
        let mut b = a.transpose();
        let v = jacobi_columns(&mut b);
        let mut out = SMatrix::<f64, C, R>::zeros();
        let mut rank = 0;
        for j in 0..R {
            let s2 = b.column(j).norm_squared();
            if s2.sqrt() > tolerance {
                rank += 1;
                out += (b.column(j) / s2) * v.column(j).transpose();
            }
        }
        Pinv { matrix: out, rank }
    }
}

/// Singular values of `a`, in decreasing order, padded with zeros to `C` entries when `R < C`
/// (only the first `min(R, C)` are meaningful).
pub fn singular_values<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>) -> [f64; C] {
    let mut out = [0.0; C];
    if R >= C {
        let mut b = *a;
        let _ = jacobi_columns(&mut b);
        for (j, o) in out.iter_mut().enumerate() {
            *o = b.column(j).norm();
        }
    } else {
        let mut b = a.transpose();
        let _ = jacobi_columns(&mut b);
        for (j, o) in out.iter_mut().enumerate().take(R) {
            *o = b.column(j).norm();
        }
    }
    out.sort_by(|x, y| y.total_cmp(x));
    out
}

/// One-sided Jacobi: rotates pairs of columns of `b` (`M x N`, `M >= N` for efficiency) until
/// they are mutually orthogonal, and returns the accumulated orthogonal `V` with `b_out = b_in V`.
fn jacobi_columns<const M: usize, const N: usize>(
    b: &mut SMatrix<f64, M, N>,
) -> SMatrix<f64, N, N> {
    let mut v = SMatrix::<f64, N, N>::identity();
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..N {
            for q in (p + 1)..N {
                let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
                for i in 0..M {
                    let bp = b[(i, p)];
                    let bq = b[(i, q)];
                    alpha += bp * bp;
                    beta += bq * bq;
                    gamma += bp * bq;
                }
                // Converged pair: the columns are orthogonal to working precision.
                if !(gamma.abs() > f64::EPSILON * (alpha * beta).sqrt()) || gamma == 0.0 {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                for i in 0..M {
                    let bp = b[(i, p)];
                    let bq = b[(i, q)];
                    b[(i, p)] = c * bp - s * bq;
                    b[(i, q)] = s * bp + c * bq;
                }
                for i in 0..N {
                    let vp = v[(i, p)];
                    let vq = v[(i, q)];
                    v[(i, p)] = c * vp - s * vq;
                    v[(i, q)] = s * vp + c * vq;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    v
}
