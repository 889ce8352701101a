//! Task-priority redundancy resolution, paper B eqs. (5)–(7) (Siciliano & Slotine 1991).
//!
//! Each level `i` asks for `A_i q̈_c = b_i` (eq. 5). Levels are added from the highest priority
//! down; level `i` may only use the degrees of freedom left in the null space `N_{i-1}` of the
//! levels above it:
//!
//! ```text
//! q̈_{c,i} = q̈_{c,i-1} + (A_i N_{i-1})† (b_i − A_i q̈_{c,i-1})      (6)
//! N_i      = N_{i-1} (I − (A_i N_{i-1})† (A_i N_{i-1}))               (7)
//! q̈_{c,0} = 0,  N_0 = I
//! ```
//!
//! Rows of `A_i` that are all zero (an inactive one-side SMC constraint, whose row is multiplied
//! by `pos(φ) = 0`, see eq. 10) contribute nothing: their singular values are zero, so they are
//! dropped by the pseudoinverse tolerance and take no degree of freedom from the lower levels.
//!
//! Level sizes are const generics: one solver handles levels of any row count over the same `N`
//! joints, on the stack.
//!
//! **Fast path (same result, no SVD).** While every level so far had full numerical rank, the
//! solver keeps an orthonormal basis `Z` of what is left (`N_{i−1} = Z Zᵀ`) instead of the
//! projector. With the nonzero rows `A_k` of a level and `M = A_k Z`:
//! `(A_i N_{i−1})† = Z M†` (`Zᵀ` has orthonormal rows; `A_i N_{i−1}` and `M` have the same
//! nonzero singular values). `M†` comes from a complete orthogonal decomposition: a
//! column-pivoted Householder QR `M P = H₁ [R₁₁ R₁₂; 0 R₂₂]` stopped at rank `r` when
//! `‖R₂₂‖_F ≤ tolerance`, then a QR `[R₁₁ R₁₂]ᵀ = H₂ [T; 0]`, so `M† = P H₂ [T⁻ᵀ; 0] H₁ᵀ` and
//! the new basis is `Z P H₂[:, r..]`. The rank is certified to be the SVD's
//! (`σ_{r+1} ≤ ‖R₂₂‖_F ≤ tolerance < 1/‖R₁₁⁻¹‖_F ≤ σ_r`), and the path is taken only when
//! dropping `R₂₂` moves `M†` by rounding only (`‖R₂₂‖_F ‖R₁₁⁻¹‖_F² ≤ 1e-10`, Wedin's bound: full
//! rank, or a structural rank loss such as the yaw-rate row of `J` against the yaw-torque row
//! of Level 2), so the result is the SVD path's (tested against it). Otherwise this level and
//! every level below it take the SVD path (`pinv_with_rank`) on the explicit projector.

use nalgebra::{SMatrix, SVector};

use crate::pinv::pinv_with_rank;

/// Stack-allocated solver for the recursion of paper B eqs. (6)–(7) over `N` joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskPriority<const N: usize> {
    /// `q̈_{c,i}` after the last added level.
    solution: SVector<f64, N>,
    /// `N_i` after the last added level (valid once `basis_valid` is false).
    null_space: SMatrix<f64, N, N>,
    /// Orthogonal `[Y Z]`: columns `used..N` are the basis `Z` of the free directions
    /// (`N_i = Z Zᵀ`), valid while `basis_valid`.
    basis: SMatrix<f64, N, N>,
    /// Columns of `basis` consumed by the levels so far.
    used: usize,
    /// Every level so far took the fast path.
    basis_valid: bool,
    /// Singular-value tolerance of every pseudoinverse.
    tolerance: f64,
}

/// What one level did, returned by [`TaskPriority::add_level`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelResult<const N: usize> {
    /// This level's contribution `q̈_{c,i} − q̈_{c,i-1}` to the command.
    pub contribution: SVector<f64, N>,
    /// Numerical rank of `A_i N_{i-1}`: the degrees of freedom this level consumed.
    pub rank: usize,
}

impl<const N: usize> TaskPriority<N> {
    /// Starts the recursion: `q̈_{c,0} = 0`, `N_0 = I`; `tolerance` is the pseudoinverse's
    /// singular-value tolerance (paper B §2.3).
    pub fn new(tolerance: f64) -> Self {
        Self {
            solution: SVector::zeros(),
            null_space: SMatrix::identity(),
            basis: SMatrix::identity(),
            used: 0,
            basis_valid: true,
            tolerance,
        }
    }

    /// Leaves the fast path: the explicit projector `Z Zᵀ` from here on.
    fn drop_basis(&mut self) {
        if self.basis_valid {
            self.null_space = self.projector();
            self.basis_valid = false;
        }
    }

    /// `Z Zᵀ` from the basis.
    fn projector(&self) -> SMatrix<f64, N, N> {
        let mut n = SMatrix::<f64, N, N>::zeros();
        for r in 0..N {
            for c in r..N {
                let mut s = 0.0;
                for j in self.used..N {
                    s += self.basis[(r, j)] * self.basis[(c, j)];
                }
                n[(r, c)] = s;
                n[(c, r)] = s;
            }
        }
        n
    }

    /// The fast path of one level (module doc); `None` (nothing changed) when a singular value
    /// of `A_i N_{i−1}` may be at or below the tolerance.
    fn add_level_basis<const R: usize>(
        &mut self,
        a: &SMatrix<f64, R, N>,
        b: &SVector<f64, R>,
    ) -> Option<LevelResult<N>> {
        let used = self.used;
        let m = N - used;
        // The nonzero rows of A_i (an inactive constraint's row is exactly zero).
        let mut rows = [0usize; R];
        let mut k = 0;
        for i in 0..R {
            if (0..N).any(|j| a[(i, j)] != 0.0) {
                rows[k] = i;
                k += 1;
            }
        }
        if k == 0 || m == 0 {
            // A_i N_{i−1} = 0: (·)† = 0, nothing changes.
            return Some(LevelResult {
                contribution: SVector::zeros(),
                rank: 0,
            });
        }
        // c = b_k − A_k q̈_{c,i−1}
        let mut c = [0.0; R];
        for t in 0..k {
            let i = rows[t];
            let mut s = b[i];
            for j in 0..N {
                s -= a[(i, j)] * self.solution[j];
            }
            c[t] = s;
        }
        // A Z for every row and column at once (a vectorised product), then the block M.
        let az = a * self.basis;
        let tol = self.tolerance;
        // M = A_k Z (k × m), then a column-pivoted Householder QR M P = H₁ [R₁₁ R₁₂; 0 R₂₂],
        // stopped when the trailing block's ‖R₂₂‖_F ≤ tolerance (σ_{r+1}(M) ≤ ‖R₂₂‖_F: the SVD
        // drops every singular value left there).
        let mut t = SMatrix::<f64, R, N>::zeros();
        for tt in 0..k {
            for s in 0..m {
                t[(tt, s)] = az[(rows[tt], used + s)];
            }
        }
        let mut perm = [0usize; N];
        for (s, p) in perm.iter_mut().enumerate() {
            *p = s;
        }
        let mut hv1 = SMatrix::<f64, R, N>::zeros();
        let mut r = 0;
        let mut r22 = 0.0;
        for j in 0..k.min(m) {
            let (mut best, mut best_n, mut total) = (j, -1.0, 0.0);
            for s in j..m {
                let mut n2 = 0.0;
                for i in j..k {
                    n2 += t[(i, s)] * t[(i, s)];
                }
                total += n2;
                if n2 > best_n {
                    best_n = n2;
                    best = s;
                }
            }
            if !total.is_finite() {
                return None;
            }
            if total.sqrt() <= tol {
                r22 = total.sqrt();
                break;
            }
            if best != j {
                t.swap_columns(j, best);
                perm.swap(j, best);
            }
            householder_step(&mut t, &mut hv1, j, k, m)?;
            r = j + 1;
        }
        if r == 0 {
            // Every singular value ≤ tolerance: (A_i N_{i−1})† = 0.
            return Some(LevelResult {
                contribution: SVector::zeros(),
                rank: 0,
            });
        }
        // σ_r(M) ≥ σ_min(R₁₁) ≥ 1/‖R₁₁⁻¹‖_F > tolerance: the SVD keeps exactly r. Dropping R₂₂
        // changes M† by O(‖R₂₂‖·‖R₁₁⁻¹‖²) (Wedin): only when that is at rounding level (a
        // structural rank loss, e.g. the yaw-rate row of J against the yaw-torque row above).
        let u = upper_inverse(&t, r)?;
        if !kept_all(tol * tol, &u) || r22 * u.norm_squared() > 1e-10 {
            return None;
        }
        // S = [R₁₁ R₁₂] (r × m); Sᵀ = H₂ [T; 0]; M̃† = P H₂ [T⁻ᵀ; 0] H₁ᵀ (first r rows).
        let mut t2 = SMatrix::<f64, N, R>::zeros();
        for i in 0..r {
            for s in i..m {
                t2[(s, i)] = t[(i, s)];
            }
        }
        let mut hv2 = SMatrix::<f64, N, R>::zeros();
        householder(&mut t2, &mut hv2, m, r)?;
        let v = upper_inverse(&t2, r)?;
        for j in 0..r {
            reflect(&hv1, j, k, &mut c);
        }
        let mut y = [0.0; N];
        for s in 0..r {
            let mut x = 0.0;
            for tt in 0..=s {
                x += v[(tt, s)] * c[tt];
            }
            y[s] = x;
        }
        for j in (0..r).rev() {
            reflect(&hv2, j, m, &mut y);
        }
        let mut x = [0.0; N];
        for j in 0..m {
            x[perm[j]] = y[j];
        }
        let contribution = self.in_basis(&x, m);
        // Z ← Z P H₂: its last m − r columns span what is left. Each reflector is a rank-one
        // update Z ← Z − 2 (Z v) vᵀ with v zero outside the block.
        let block = self.basis;
        for (j, &pj) in perm.iter().enumerate().take(m) {
            self.basis.set_column(used + j, &block.column(used + pj));
        }
        for j in 0..r {
            let v = SVector::<f64, N>::from_fn(|i, _| {
                if i >= used + j && i < used + m {
                    hv2[(i - used, j)]
                } else {
                    0.0
                }
            });
            let zv = self.basis * v;
            self.basis -= zv * (v.transpose() * 2.0);
        }
        self.used += r;
        self.solution += contribution;
        Some(LevelResult {
            contribution,
            rank: r,
        })
    }

    /// `Z y` for the first `m` entries of `y`.
    fn in_basis(&self, y: &[f64; N], m: usize) -> SVector<f64, N> {
        SVector::<f64, N>::from_fn(|r, _| {
            let mut x = 0.0;
            for (s, ys) in y.iter().enumerate().take(m) {
                x += self.basis[(r, self.used + s)] * ys;
            }
            x
        })
    }

    /// Adds level `i` (`A_i q̈_c = b_i`, eq. 5): applies eq. (6) and then eq. (7).
    pub fn add_level<const R: usize>(
        &mut self,
        a: &SMatrix<f64, R, N>,
        b: &SVector<f64, R>,
    ) -> LevelResult<N> {
        if self.basis_valid {
            if let Some(r) = self.add_level_basis(a, b) {
                return r;
            }
            self.drop_basis();
        }
        let an = a * self.null_space; // A_i N_{i-1}
        let p = pinv_with_rank(&an, self.tolerance); // (A_i N_{i-1})†
        if p.rank == 0 {
            // (A_i N_{i-1})† = 0 exactly: no contribution and N_i = N_{i-1} (e.g. every
            // constraint of a one-side SMC level inactive).
            return LevelResult {
                contribution: SVector::zeros(),
                rank: 0,
            };
        }
        let contribution = p.matrix * (b - a * self.solution); // eq. (6)
        self.solution += contribution;
        // eq. (7): N_i = N_{i-1} (I − (A_i N_{i-1})† (A_i N_{i-1}))
        self.null_space *= SMatrix::<f64, N, N>::identity() - p.matrix * an;
        LevelResult {
            contribution,
            rank: p.rank,
        }
    }

    /// Adds the lowest-priority level: eq. (6) only. `N_M` is never used (paper B §7, line 23 has
    /// no `N_4`), so it is not computed; further levels would see the old `N_{M-1}`.
    pub fn add_last_level<const R: usize>(
        &mut self,
        a: &SMatrix<f64, R, N>,
        b: &SVector<f64, R>,
    ) -> LevelResult<N> {
        self.drop_basis();
        let an = a * self.null_space;
        let p = pinv_with_rank(&an, self.tolerance);
        let contribution = p.matrix * (b - a * self.solution);
        self.solution += contribution;
        LevelResult {
            contribution,
            rank: p.rank,
        }
    }

    /// Adds a lowest-priority level with `A = I` (paper B line 23, eq. 43): eq. (6) with
    /// `(I N_{i-1})† = N_{i-1}`, which is exact because `N_{i-1}` is an orthogonal projector
    /// (symmetric, idempotent: singular values 1 or 0). Saves the `N x N` SVD.
    pub fn add_last_level_identity(&mut self, b: &SVector<f64, N>) -> LevelResult<N> {
        if self.basis_valid {
            // Z (Zᵀ (b − q̈_{c,i−1})), rank = the columns of Z.
            let d = b - self.solution;
            let m = N - self.used;
            let mut y = [0.0; N];
            for (s, ys) in y.iter_mut().enumerate().take(m) {
                let mut x = 0.0;
                for r in 0..N {
                    x += self.basis[(r, self.used + s)] * d[r];
                }
                *ys = x;
            }
            let contribution = self.in_basis(&y, m);
            self.solution += contribution;
            return LevelResult {
                contribution,
                rank: m,
            };
        }
        let contribution = self.null_space * (b - self.solution);
        self.solution += contribution;
        // rank of a projector = its trace (rounded; entries are 1 or 0 up to rounding)
        let rank = self.null_space.trace().round().max(0.0) as usize;
        LevelResult { contribution, rank }
    }

    /// `q̈_{c,i}`: the hierarchical solution of the levels added so far.
    pub fn solution(&self) -> &SVector<f64, N> {
        &self.solution
    }

    /// `N_i`: the projector onto what the levels added so far leave free.
    pub fn null_space(&self) -> SMatrix<f64, N, N> {
        if self.basis_valid {
            self.projector()
        } else {
            self.null_space
        }
    }
}

/// Whether every singular value of `R₁` is above the tolerance for sure:
/// `σ_min ≥ 1/‖R₁⁻¹‖_F > tolerance` (a relative margin of 1e-9 against rounding; NaN: no).
fn kept_all<const B: usize>(tol2: f64, r1_inv: &SMatrix<f64, B, B>) -> bool {
    tol2 * r1_inv.norm_squared() * (1.0 + 1e-9) < 1.0
}

/// Householder QR in place of the leading `rows × cols` block of `t` (`rows ≥ cols`): reflector
/// `j` (unit, rows `j..rows`) in column `j` of `hv`, `R₁` left in the top `cols × cols` of `t`.
/// `None` on a zero or non-finite column (rank-deficient: the SVD path decides).
fn householder<const A: usize, const B: usize>(
    t: &mut SMatrix<f64, A, B>,
    hv: &mut SMatrix<f64, A, B>,
    rows: usize,
    cols: usize,
) -> Option<()> {
    for j in 0..cols {
        householder_step(t, hv, j, rows, cols)?;
    }
    Some(())
}

/// Step `j` of [`householder`]: reflects column `j` (rows `j..rows`) onto `α e_j` and applies
/// the reflector to columns `j+1..cols`.
fn householder_step<const A: usize, const B: usize>(
    t: &mut SMatrix<f64, A, B>,
    hv: &mut SMatrix<f64, A, B>,
    j: usize,
    rows: usize,
    cols: usize,
) -> Option<()> {
    {
        let mut norm2 = 0.0;
        for i in j..rows {
            norm2 += t[(i, j)] * t[(i, j)];
        }
        let norm = norm2.sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        let alpha = if t[(j, j)] > 0.0 { -norm } else { norm };
        // ‖x − α e₁‖² = 2 (‖x‖² − α x₀) > 0 since α x₀ ≤ 0.
        let scale = 1.0 / (2.0 * (norm2 - alpha * t[(j, j)])).sqrt();
        hv[(j, j)] = (t[(j, j)] - alpha) * scale;
        for i in (j + 1)..rows {
            hv[(i, j)] = t[(i, j)] * scale;
        }
        t[(j, j)] = alpha;
        for i in (j + 1)..rows {
            t[(i, j)] = 0.0;
        }
        for col in (j + 1)..cols {
            let mut dot = 0.0;
            for i in j..rows {
                dot += hv[(i, j)] * t[(i, col)];
            }
            let d2 = 2.0 * dot;
            for i in j..rows {
                t[(i, col)] -= d2 * hv[(i, j)];
            }
        }
    }
    Some(())
}

/// Applies reflector `j` of `hv` (rows `j..rows`) to `x`.
fn reflect<const A: usize, const B: usize, const L: usize>(
    hv: &SMatrix<f64, A, B>,
    j: usize,
    rows: usize,
    x: &mut [f64; L],
) {
    let mut dot = 0.0;
    for i in j..rows {
        dot += hv[(i, j)] * x[i];
    }
    let d2 = 2.0 * dot;
    for i in j..rows {
        x[i] -= d2 * hv[(i, j)];
    }
}

/// Inverse of the upper-triangular top `n × n` block of `t` (back substitution), in the top
/// `n × n` of a `B × B` matrix; `None` if it is not finite.
fn upper_inverse<const A: usize, const B: usize>(
    t: &SMatrix<f64, A, B>,
    n: usize,
) -> Option<SMatrix<f64, B, B>> {
    let mut u = SMatrix::<f64, B, B>::zeros();
    for col in 0..n {
        for row in (0..=col).rev() {
            let mut rhs = if row == col { 1.0 } else { 0.0 };
            for l in (row + 1)..=col {
                rhs -= t[(row, l)] * u[(l, col)];
            }
            let x = rhs / t[(row, row)];
            if !x.is_finite() {
                return None;
            }
            u[(row, col)] = x;
        }
    }
    Some(u)
}
