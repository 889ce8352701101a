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

#[cfg(test)]
thread_local! {
    static SWEEPS: core::cell::Cell<usize> = const { core::cell::Cell::new(0) };
}

/// One-sided Jacobi: rotates pairs of columns of `b` (`M x N`, `M >= N` for efficiency) until
/// they are mutually orthogonal, and returns the accumulated orthogonal `V` with `b_out = b_in V`.
fn jacobi_columns<const M: usize, const N: usize>(
    b: &mut SMatrix<f64, M, N>,
) -> SMatrix<f64, N, N> {
    let mut v = SMatrix::<f64, N, N>::identity();
    // Squared column norms, kept up to date through the rotations.
    let mut norms = [0.0; N];
    for (j, n) in norms.iter_mut().enumerate() {
        *n = b.column(j).norm_squared();
    }
    // All-zero matrix (e.g. every constraint of a level inactive): nothing to do.
    if norms.iter().all(|&n| n == 0.0) {
        return v;
    }
    // Orthogonality threshold: |b_p·b_q| ≤ M ε ‖b_p‖ ‖b_q‖ (rounding of an M-term dot product).
    let threshold = M as f64 * f64::EPSILON;
    let bs = b.as_mut_slice();
    let vs = v.as_mut_slice();
    for _sweep in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..N {
            for q in (p + 1)..N {
                let (alpha, beta) = (norms[p], norms[q]);
                if alpha == 0.0 || beta == 0.0 {
                    continue;
                }
                let (head, tail) = bs.split_at_mut(q * M);
                let cp = &mut head[p * M..(p + 1) * M];
                let cq = &mut tail[..M];
                let mut gamma = 0.0;
                for (x, y) in cp.iter().zip(cq.iter()) {
                    gamma += x * y;
                }
                // Converged pair: the columns are orthogonal to working precision (NaN skips).
                let converged = gamma
                    .abs()
                    .partial_cmp(&(threshold * (alpha * beta).sqrt()))
                    != Some(core::cmp::Ordering::Greater);
                if converged {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                for (x, y) in cp.iter_mut().zip(cq.iter_mut()) {
                    let (bp, bq) = (*x, *y);
                    *x = c * bp - s * bq;
                    *y = s * bp + c * bq;
                }
                norms[p] = cp.iter().map(|x| x * x).sum();
                norms[q] = cq.iter().map(|x| x * x).sum();
                let (vhead, vtail) = vs.split_at_mut(q * N);
                let vp = &mut vhead[p * N..(p + 1) * N];
                let vq = &mut vtail[..N];
                for (x, y) in vp.iter_mut().zip(vq.iter_mut()) {
                    let (a, bb) = (*x, *y);
                    *x = c * a - s * bb;
                    *y = s * a + c * bb;
                }
            }
        }
        #[cfg(test)]
        SWEEPS.with(|c| c.set(_sweep + 1));
        if !rotated {
            break;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_converges_in_a_few_sweeps() {
        let m = SMatrix::<f64, 7, 7>::from_fn(|i, j| ((i * 7 + j) as f64 * 0.37).sin());
        let mut b = m;
        let _ = jacobi_columns(&mut b);
        let sweeps = SWEEPS.with(|c| c.get());
        println!("{sweeps} sweeps");
        assert!(sweeps <= 12, "{sweeps} sweeps");
        let mut b = m.fixed_rows::<6>(0).transpose();
        let _ = jacobi_columns(&mut b);
        let sweeps = SWEEPS.with(|c| c.get());
        println!("{sweeps} sweeps");
        assert!(sweeps <= 12, "{sweeps} sweeps");
    }
}
