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

use nalgebra::{SMatrix, SVector};

use crate::pinv::pinv_with_rank;

/// Stack-allocated solver for the recursion of paper B eqs. (6)–(7) over `N` joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskPriority<const N: usize> {
    /// `q̈_{c,i}` after the last added level.
    solution: SVector<f64, N>,
    /// `N_i` after the last added level.
    null_space: SMatrix<f64, N, N>,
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
            tolerance,
        }
    }

    /// Adds level `i` (`A_i q̈_c = b_i`, eq. 5): applies eq. (6) and then eq. (7).
    pub fn add_level<const R: usize>(
        &mut self,
        a: &SMatrix<f64, R, N>,
        b: &SVector<f64, R>,
    ) -> LevelResult<N> {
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
    pub fn null_space(&self) -> &SMatrix<f64, N, N> {
        &self.null_space
    }
}
