//! Moore–Penrose pseudoinverse through a singular value decomposition with a singular-value
//! tolerance (paper B §2.3: "the mentioned pseudoinverse may be computed via the SVD method and
//! using a tolerance to set to zero the very small singular values in order to avoid extremely
//! large values for the commanded accelerations").
//!
//! The SVD is a QR-preconditioned one-sided (Hestenes) Jacobi SVD written for fixed-size nalgebra
//! matrices: a Householder QR of `A` (tall) or `Aᵀ` (wide) reduces the problem to the square
//! triangular `R` of size `min(R, C)`, and the Jacobi rotations run on the columns of `Rᵀ`, which
//! converges in fewer sweeps than on `A` itself. Everything is on the stack: no allocation, a
//! bounded number of sweeps, deterministic (same input bits, same output bits). Jacobi computes
//! small singular values to high relative accuracy, which is what the tolerance test needs.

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
        // A P = Q R_A, so (A P)† = Pᵀ A† = (Q (R_Aᵀ)†)ᵀ and A† = P zᵀ: row i of zᵀ is row
        // perm[i] of A†.
        let (z, perm, rank) = q_times_pinv_of_rt(a, tolerance);
        let mut matrix = SMatrix::<f64, C, R>::zeros();
        for (i, &pi) in perm.iter().enumerate() {
            for j in 0..R {
                matrix[(pi, j)] = z[(j, i)];
            }
        }
        Pinv { matrix, rank }
    } else {
        // Aᵀ P = Q R_A, so A = P R_Aᵀ Qᵀ and A† = Q (R_Aᵀ)† Pᵀ = z Pᵀ: column i of z is column
        // perm[i] of A†.
        let (z, perm, rank) = q_times_pinv_of_rt(&a.transpose(), tolerance);
        let mut matrix = SMatrix::<f64, C, R>::zeros();
        for (i, &pi) in perm.iter().enumerate() {
            for j in 0..C {
                matrix[(j, pi)] = z[(j, i)];
            }
        }
        Pinv { matrix, rank }
    }
}

/// For `x` (`M x N`, `M ≥ N`) with column-pivoted thin QR `x P = Q R`: returns `Q (Rᵀ)†`, the
/// permutation (`perm[i]` = original column of pivoted column `i`) and the rank.
///
/// Householder QR with column pivoting first, then the one-sided Jacobi SVD of the lower-triangular `L = Rᵀ`
/// (`L V = B`, `L† = V diag(1/s²) Bᵀ`): Jacobi on `Rᵀ` needs markedly fewer sweeps than on `x`
/// itself (Drmač & Veselić), on `N`-long instead of `M`-long columns.
fn q_times_pinv_of_rt<const M: usize, const N: usize>(
    x: &SMatrix<f64, M, N>,
    tolerance: f64,
) -> (SMatrix<f64, M, N>, [usize; N], usize) {
    // Householder QR in place: column k of `hv` is the unit reflector v_k (H_k = I − 2 v_k v_kᵀ).
    let mut r = *x;
    let mut hv = SMatrix::<f64, M, N>::zeros();
    let mut perm: [usize; N] = core::array::from_fn(|i| i);
    for k in 0..N {
        // Pivot: bring the remaining column of largest norm to position k (first one on ties).
        let mut best = k;
        let mut best_norm = -1.0;
        for j in k..N {
            let mut n2 = 0.0;
            for i in k..M {
                n2 += r[(i, j)] * r[(i, j)];
            }
            if n2 > best_norm {
                best_norm = n2;
                best = j;
            }
        }
        if best != k {
            r.swap_columns(k, best);
            perm.swap(k, best);
        }
        let mut norm2 = 0.0;
        for i in k..M {
            norm2 += r[(i, k)] * r[(i, k)];
        }
        let norm = norm2.sqrt();
        if norm == 0.0 || !norm.is_finite() {
            continue;
        }
        let alpha = if r[(k, k)] > 0.0 { -norm } else { norm };
        // v = x − α e₁, ‖v‖² = 2‖x‖² − 2 α x₀ = 2 (norm² − α x₀)
        let vnorm2 = 2.0 * (norm2 - alpha * r[(k, k)]);
        if vnorm2 <= 0.0 {
            continue;
        }
        let scale = 1.0 / vnorm2.sqrt();
        hv[(k, k)] = (r[(k, k)] - alpha) * scale;
        for i in (k + 1)..M {
            hv[(i, k)] = r[(i, k)] * scale;
        }
        // Apply H_k to the remaining columns.
        r[(k, k)] = alpha;
        for i in (k + 1)..M {
            r[(i, k)] = 0.0;
        }
        for j in (k + 1)..N {
            let mut dot = 0.0;
            for i in k..M {
                dot += hv[(i, k)] * r[(i, j)];
            }
            let d2 = 2.0 * dot;
            for i in k..M {
                r[(i, j)] -= d2 * hv[(i, k)];
            }
        }
    }
    // L = Rᵀ (N x N lower triangular).
    let mut b = SMatrix::<f64, N, N>::from_fn(|i, j| if i >= j { r[(j, i)] } else { 0.0 });
    let v = jacobi_columns(&mut b);
    // Z = [L†; 0] (M x N), L† = V diag(1/s²) Bᵀ over the kept singular values.
    let mut z = SMatrix::<f64, M, N>::zeros();
    let mut rank = 0;
    for j in 0..N {
        let s2 = b.column(j).norm_squared();
        if s2.sqrt() > tolerance {
            rank += 1;
            for col in 0..N {
                let bj = b[(col, j)] / s2;
                for row in 0..N {
                    z[(row, col)] += v[(row, j)] * bj;
                }
            }
        }
    }
    // Z ← H_0 ⋯ H_{N−1} Z = Q [L†; 0].
    for k in (0..N).rev() {
        for col in 0..N {
            let mut dot = 0.0;
            for i in k..M {
                dot += hv[(i, k)] * z[(i, col)];
            }
            if dot != 0.0 {
                let d2 = 2.0 * dot;
                for i in k..M {
                    z[(i, col)] -= d2 * hv[(i, k)];
                }
            }
        }
    }
    (z, perm, rank)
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
        for (j, n) in norms.iter_mut().enumerate() {
            *n = bs[j * M..(j + 1) * M].iter().map(|x| x * x).sum();
        }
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
                // Rotated squared norms (Hestenes): ‖b_p‖² − tγ, ‖b_q‖² + tγ; refreshed exactly
                // at the start of each sweep.
                norms[p] = alpha - t * gamma;
                norms[q] = beta + t * gamma;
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
