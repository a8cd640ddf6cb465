//! PG-ELLA's basis system `(A/T + λI) vec(L) = b/T`, maintained incrementally.
//!
//! # What is stored
//!
//! The system is kept in the equivalent form `(A + λT·I) vec(L) = b`. For each action block
//! `a` (see below) it stores the lower triangle of the exact matrix `A_a` and the vector `b_a`,
//! accumulated with compensated summation as pairs `hi + lo` kept normalized (`hi` is the sum
//! rounded to nearest, so it is what a dense solver would hold), and a Cholesky factor of
//! `A_a + c₀·I` for some shift `c₀` (the last shift the factor was built at). The factor is a
//! cache: the solution is always computed against the exact `A + λT·I` by preconditioned
//! conjugate gradients (PCG) with the factor as preconditioner, so a stale or drifted factor
//! costs iterations, never accuracy.
//!
//! On the update path the terms `(s sᵀ) ⊗ Γ_a` of a session are not added into the stored
//! matrix at once: up to [`MAX_DEFERRED`](deferred::MAX_DEFERRED) are held back and applied to vectors through their
//! Kronecker structure (`O(nk + n²)` each), then added all in one compensated pass
//! (`O(k²n²)` per term), the pass that also computes PCG's first residual. A revisit's passes
//! over the stored matrix then only read it.
//!
//! # The paths, and their cost (`N = n·k` per block, `r` the rank of the pending change)
//!
//! * **Revisit** (remove then add): `A` changes by `(s_new s_newᵀ) ⊗ Γ_new − (s_old s_oldᵀ) ⊗ Γ_old`,
//!   rank `≤ 2n` per block. The factor is updated and downdated in place by
//!   [`crate::update::rank_update`] (faer's column recurrence, reordered to keep `W` in
//!   registers across a panel of columns), `O(r·N²) = O(k²n³)`. Updates are applied before
//!   downdates so every intermediate matrix is positive definite. If a downdate loses positive
//!   definiteness numerically, the block is refactored.
//! * **New task**: `T` grows by one, so the shift `λT` changes — a full-rank change, handled
//!   exactly in one of two ways. Either the block is refactored at the new shift
//!   (`O(N³)`), or the factor keeps its shift `c₀` and PCG solves `A + c·I` with it as
//!   preconditioner: the preconditioned eigenvalues lie in `[1, κ]` with `κ = c/c₀`, so PCG
//!   reaches machine precision in `ln(ε)/ln((√κ−1)/(√κ+1))` iterations of `O(N²)` (8 for
//!   `κ = 1.05`, 20 for `κ = 2`). A factor older than `κ = 2` ([`MAX_SHIFT_RATIO`](cost::MAX_SHIFT_RATIO)) is always
//!   rebuilt; `T` doubles only `log₂ T` times, so on this path the amortized cost of a new
//!   task is `O(k²n³ + k²n²)` whatever `T` is. Which way is cheaper is the cost model's call.
//! * **Block structure**: `Γ` is block-diagonal across the `m` action dimensions (`m` blocks of
//!   `n` features, `d = n·m`). After permuting `vec(L)` the `dk × dk` system splits into `m`
//!   independent systems of size `nk`, which cuts factorization costs by `m²` and update costs
//!   by `m` (a revisit touches `m` blocks of rank `2n` instead of one of rank `2d`).
//! * **Cost model** ([`UpdateStrategy::CostModel`], per block and per solve): a rank-`r`
//!   update costs about `c_u·r·N²`, a PCG iteration `c_p·N²`, a refactor `N³/3`, in one unit.
//!   The constants [`UPDATE_TO_FACTOR_COST`](cost::UPDATE_TO_FACTOR_COST) (`c_u`) and [`PCG_ITERATION_COST`](cost::PCG_ITERATION_COST) (`c_p`) are
//!   measured: the blocked Cholesky runs at matrix-multiply speed while the rank update and
//!   PCG are bound by vector operations and memory traffic, so both are well above one. For a
//!   revisit (`r = 2n`, `N = nk`) the update wins when `k > 6·c_u ≈ 21`, for any `n`.

//!
//! # Files
//!
//! | file | contents |
//! | --- | --- |
//! | `mod.rs` | the public API and the solve's control flow |
//! | `block.rs` | a block's stored system, its factor, the operator `A + c·I` |
//! | `deferred.rs` | deferred terms: applied through their Kronecker structure, then flushed |
//! | `compensated.rs` | two-sum accumulation of `hi + lo` pairs |
//! | `kernels.rs` | the vectorized symmetric product |
//! | `pcg.rs` | PCG with the stale factor as preconditioner |
//! | `cost.rs` | the refactor-or-update decision |
//! | `snapshot.rs` | snapshot and restore |

mod block;
mod compensated;
mod cost;
mod deferred;
mod kernels;
mod pcg;
mod snapshot;

use faer::{Mat, Side};

use block::{Block, Pending, factor_block};
use cost::FactorState;
use deferred::{Flush, MAX_DEFERRED, flush_deferred};
use pcg::{Start, pcg, precondition};

use crate::contribution::Contribution;
use crate::error::{Error, Result};
use crate::update;

pub use pcg::SOLVE_TOL;
pub use snapshot::Snapshot;

/// How the system exploits the block structure of `Γ`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Structure {
    /// Detect it: start from the finest split and coarsen (exactly, by reassembling the
    /// blocks) whenever a `Γ` arrives that does not fit. The default.
    Auto,
    /// One block of size `dk`: the plain dense system.
    Dense,
    /// `m` action blocks of `d/m` features each, as declared by the caller. A `Γ` that is not
    /// block-diagonal this way is an error.
    ActionBlocks(usize),
}

/// Which exact path [`BasisSystem::solve`] takes to bring a block's factor up to date.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum UpdateStrategy {
    /// Per block, the cheaper of rank update and refactor by the cost model. The default.
    CostModel,
    /// Always update/downdate (refactor only on a failed downdate or a moved shift).
    AlwaysUpdate,
    /// Always refactor: the textbook `O(k³d³)` session, kept as the reference path.
    AlwaysRefactor,
}

/// Counters of what the solves did, for benchmarks and diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SolveStats {
    /// Full block factorizations.
    pub refactors: usize,
    /// Blocks brought up to date by a rank update/downdate.
    pub rank_updates: usize,
    /// Rank downdates that lost positive definiteness and fell back to a refactor.
    pub downdate_fallbacks: usize,
    /// PCG iterations summed over blocks and solves.
    pub pcg_iterations: usize,
    /// Solves in which PCG did not converge on the stale factor and the block was refactored.
    pub pcg_fallbacks: usize,
}

/// PG-ELLA's basis system: owns `A = Σ_t (s_t s_tᵀ) ⊗ Γ_t`, `b = Σ_t s_t ⊗ (Γ_t α_t)`, the
/// task count `T` and `λ`, and solves `(A/T + λI) vec(L) = b/T` for the basis `L ∈ R^{d×k}`.
///
/// See the module documentation for the paths and their costs. Every path returns the
/// solution of the same system as a dense Cholesky solve, to the accuracy of that solve.
///
/// ```
/// use faer::Mat;
/// use linalg_kron::{BasisSystem, Contribution};
///
/// let (d, k) = (3, 2);
/// let mut system = BasisSystem::new(d, k, 0.1).unwrap();
/// let gamma = Mat::<f64>::identity(d, d);
/// let task = Contribution::new(&[1.0, 0.5], gamma.as_ref(), &[1.0, 2.0, 3.0]).unwrap();
/// system.add(&task).unwrap();
/// system.set_task_count(1);
/// let basis = system.solve().unwrap();
/// assert_eq!((basis.nrows(), basis.ncols()), (d, k));
///
/// // A revisit: remove the old contribution, add the new one.
/// system.remove(&task).unwrap();
/// let task = Contribution::new(&[0.8, 0.0], gamma.as_ref(), &[1.5, 2.0, 2.5]).unwrap();
/// system.add(&task).unwrap();
/// let basis = system.solve().unwrap();
/// ```
#[derive(Debug, Clone)]
pub struct BasisSystem {
    d: usize,
    k: usize,
    lambda: f64,
    tasks: usize,
    structure: Structure,
    strategy: UpdateStrategy,
    /// Current number of blocks `m` (so `n = d/m`).
    m: usize,
    blocks: Vec<Block>,
    /// Contributions (with sign) not yet added into the stored `A` and `b`.
    terms: Vec<(Contribution, f64)>,
    /// Changes to the exact `A` not yet applied to the factors: additions first, removals after.
    pending_add: Vec<Pending>,
    pending_remove: Vec<Pending>,
    stats: SolveStats,
    /// An upper bound on every entry of `A` and `b`: the sum of the contributions' largest
    /// entries (`max|s|² max|Γ|` and `max|s| max|Γα|`) over every add and remove. An operation
    /// that would take it past [`MAX_MAGNITUDE`] is refused, so the stored sums never overflow.
    magnitude: f64,
    /// Scratch for the update vectors `W` of a rank update, kept between solves (a fresh
    /// allocation of this size is a fresh mapping, whose page faults cost more than the update's
    /// bookkeeping).
    scratch: Vec<f64>,
}

/// The bound on the entries of `A` and `b` that no add or remove may exceed: far below
/// `f64::MAX`, so that the solve's own sums (of up to `(dk)²` such entries) stay finite too.
pub const MAX_MAGNITUDE: f64 = 1e290;

impl BasisSystem {
    /// An empty system (`A = 0`, `b = 0`, `T = 0`) for a basis `L ∈ R^{d×k}` with ridge `λ`,
    /// with [`Structure::Auto`] and [`UpdateStrategy::CostModel`].
    ///
    /// # Errors
    /// [`Error::InvalidLambda`] if `λ` is not finite and positive.
    ///
    /// # Panics
    /// If `d == 0` or `k == 0`.
    #[track_caller]
    pub fn new(d: usize, k: usize, lambda: f64) -> Result<Self> {
        assert!(d > 0 && k > 0, "BasisSystem needs d > 0 and k > 0, got d = {d}, k = {k}");
        if !(lambda.is_finite() && lambda > 0.0) {
            return Err(Error::InvalidLambda(lambda));
        }
        let mut system = Self {
            d,
            k,
            lambda,
            tasks: 0,
            structure: Structure::Auto,
            strategy: UpdateStrategy::CostModel,
            m: d,
            blocks: Vec::new(),
            terms: Vec::new(),
            pending_add: Vec::new(),
            pending_remove: Vec::new(),
            stats: SolveStats::default(),
            magnitude: 0.0,
            scratch: Vec::new(),
        };
        system.reset_blocks(d);
        Ok(system)
    }

    /// Sets how block structure is used. Only allowed on an empty system.
    ///
    /// # Panics
    /// If `ActionBlocks(m)` has an `m` that does not divide `d`, or contributions were added.
    #[must_use]
    #[track_caller]
    pub fn with_structure(mut self, structure: Structure) -> Self {
        assert!(self.is_empty(), "with_structure must be called before any contribution is added");
        let m = match structure {
            Structure::Auto => self.d,
            Structure::Dense => 1,
            Structure::ActionBlocks(m) => {
                assert!(
                    m > 0 && self.d.is_multiple_of(m),
                    "ActionBlocks({m}) does not divide d = {}",
                    self.d
                );
                m
            }
        };
        self.structure = structure;
        self.reset_blocks(m);
        self
    }

    /// Sets which exact path the solve takes.
    #[must_use]
    pub fn with_strategy(mut self, strategy: UpdateStrategy) -> Self {
        self.strategy = strategy;
        self
    }

    /// `d`, rows of the basis.
    pub fn dim(&self) -> usize {
        self.d
    }

    /// `k`, columns of the basis (latent components).
    pub fn latent_dim(&self) -> usize {
        self.k
    }

    /// `λ`.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// `T`, the number of tasks the objective averages over.
    pub fn task_count(&self) -> usize {
        self.tasks
    }

    /// Current number of independent blocks the system is split into.
    pub fn block_count(&self) -> usize {
        self.m
    }

    /// What the solves have done so far.
    pub fn stats(&self) -> SolveStats {
        self.stats
    }

    /// Sets `T`. This changes the diagonal shift `λT`, which the next solve handles exactly.
    pub fn set_task_count(&mut self, tasks: usize) {
        self.tasks = tasks;
    }

    /// Adds a task's contribution: `A += (s sᵀ) ⊗ Γ`, `b += s ⊗ (Γ α)`.
    ///
    /// # Errors
    /// [`Error::NotBlockDiagonal`] if the system was declared with [`Structure::ActionBlocks`]
    /// and `Γ` does not have that structure; [`Error::EigenFailed`]; [`Error::NonFinite`] if
    /// the stored sums could exceed [`MAX_MAGNITUDE`]. The system is unchanged.
    ///
    /// # Panics
    /// If the contribution's `d` or `k` differs from the system's.
    #[track_caller]
    pub fn add(&mut self, c: &Contribution) -> Result<()> {
        self.apply(c, 1.0)
    }

    /// Removes a contribution added earlier (for a revisit): `A −= (s sᵀ) ⊗ Γ`,
    /// `b −= s ⊗ (Γ α)`. Pass the same [`Contribution`] that was added.
    ///
    /// # Errors
    /// As [`BasisSystem::add`]. The system is unchanged on error.
    ///
    /// # Panics
    /// If the contribution's `d` or `k` differs from the system's.
    #[track_caller]
    pub fn remove(&mut self, c: &Contribution) -> Result<()> {
        self.apply(c, -1.0)
    }

    /// Solves `(A/T + λI) vec(L) = b/T` and returns `L` (`d × k`).
    ///
    /// # Errors
    /// [`Error::NoTasks`] if `T = 0`; [`Error::NotPositiveDefinite`] if the system is not
    /// positive definite, which only a removal of a never-added contribution can cause.
    pub fn solve(&mut self) -> Result<Mat<f64>> {
        if self.tasks == 0 {
            return Err(Error::NoTasks);
        }
        let shift = self.lambda * self.tasks as f64;
        let n = self.d / self.m;
        let pending_add = std::mem::take(&mut self.pending_add);
        let pending_remove = std::mem::take(&mut self.pending_remove);
        let terms = std::mem::take(&mut self.terms);
        let flush = (!terms.is_empty()).then(|| Flush::new(&terms, self.k, n));
        let mut basis = Mat::zeros(self.d, self.k);
        for index in 0..self.m {
            let x = match self.solve_block(index, shift, &pending_add, &pending_remove, flush.as_ref()) {
                Ok(x) => x,
                Err(e) => {
                    // The failing block has its terms; the remaining ones get theirs, so the
                    // stored `A` and `b` stay the exact sums of what was added.
                    if let Some(flush) = &flush {
                        for (later, block) in self.blocks.iter_mut().enumerate().skip(index + 1) {
                            flush.b(block, later);
                            flush.a(block, later, None);
                        }
                    }
                    return Err(e);
                }
            };
            for j in 0..self.k {
                for i in 0..n {
                    basis[(index * n + i, j)] = x[(j * n + i, 0)];
                }
            }
            // Never a non-finite basis: the sums can overflow even when every contribution is
            // finite. The stored A and b are unchanged by this check (they hold their terms).
            if let Some(at) = (0..n * self.k).find(|&r| !x[(r, 0)].is_finite()) {
                if let Some(flush) = &flush {
                    for (later, block) in self.blocks.iter_mut().enumerate().skip(index + 1) {
                        flush.b(block, later);
                        flush.a(block, later, None);
                    }
                }
                let (j, i) = (at / n, at % n);
                return Err(Error::NonFinite {
                    what: "basis",
                    index: (index * n + i) + j * self.d,
                    value: x[(at, 0)],
                });
            }
        }
        Ok(basis)
    }

    /// The dense `dk × dk` matrix `A` in the natural `vec(L)` order (for inspection and tests).
    pub fn a_dense(&mut self) -> Mat<f64> {
        self.flush_terms();
        let (d, k, n) = (self.d, self.k, self.d / self.m);
        let mut a = Mat::zeros(d * k, d * k);
        for (index, block) in self.blocks.iter().enumerate() {
            for j2 in 0..k {
                for i2 in 0..n {
                    for j1 in 0..k {
                        for i1 in 0..n {
                            // Lower triangle stored; the upper one mirrors it.
                            let (r, c) = (j1 * n + i1, j2 * n + i2);
                            let at = if r >= c { (r, c) } else { (c, r) };
                            a[(j1 * d + index * n + i1, j2 * d + index * n + i2)] =
                                block.a[at] + block.a_lo[at];
                        }
                    }
                }
            }
        }
        a
    }

    /// The vector `b` in the natural `vec(L)` order.
    pub fn b_dense(&mut self) -> faer::Col<f64> {
        self.flush_terms();
        let (d, k, n) = (self.d, self.k, self.d / self.m);
        let mut b = faer::Col::zeros(d * k);
        for (index, block) in self.blocks.iter().enumerate() {
            for j in 0..k {
                for i in 0..n {
                    b[j * d + index * n + i] = block.b[(j * n + i, 0)] + block.b_lo[(j * n + i, 0)];
                }
            }
        }
        b
    }

    fn is_empty(&self) -> bool {
        self.blocks.iter().all(|b| b.a.norm_max() == 0.0 && b.b.norm_max() == 0.0)
            && self.terms.is_empty()
            && self.pending_add.is_empty()
            && self.pending_remove.is_empty()
    }

    fn reset_blocks(&mut self, m: usize) {
        let size = self.d / m * self.k;
        self.m = m;
        let n = self.d / m;
        self.blocks = (0..m)
            .map(|index| Block {
                a: Mat::zeros(size, size),
                a_lo: Mat::zeros(size, size),
                b: Mat::zeros(size, 1),
                b_lo: Mat::zeros(size, 1),
                b_eff: Mat::zeros(size, 1),
                factor: None,
                deferred: Vec::new(),
                index,
                n,
            })
            .collect();
        self.pending_add.clear();
        self.pending_remove.clear();
    }

    #[track_caller]
    fn apply(&mut self, c: &Contribution, sign: f64) -> Result<()> {
        assert!(c.dim() == self.d, "contribution has d = {}, system has d = {}", c.dim(), self.d);
        assert!(c.s.len() == self.k, "contribution has k = {}, system has k = {}", c.s.len(), self.k);

        // Everything that can fail happens before the system is touched.
        let s_max = c.s.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let bound = s_max * s_max * c.gamma.norm_max()
            + s_max * c.gamma_alpha.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let magnitude = self.magnitude + bound;
        if magnitude.is_nan() || magnitude > MAX_MAGNITUDE {
            return Err(Error::NonFinite {
                what: "the sums A and b (they would overflow)",
                index: 0,
                value: magnitude,
            });
        }
        let m = self.fitting_blocks(c)?;
        let n = self.d / m;
        let live: Vec<usize> = (0..self.k).filter(|&j| c.s[j] != 0.0).collect();
        let mut factors = Vec::with_capacity(m);
        if !live.is_empty() {
            for index in 0..m {
                let g = c.gamma.as_ref().submatrix(index * n, index * n, n, n);
                let eig = g.self_adjoint_eigen(Side::Lower).map_err(|_| Error::EigenFailed)?;
                let (u, vals) = (eig.U(), eig.S().column_vector());
                let top = (0..n).map(|i| vals[i].abs()).fold(0.0, f64::max);
                let keep: Vec<usize> =
                    (0..n).filter(|&i| vals[i] > crate::contribution::PSD_TOL * top).collect();
                let v = Mat::from_fn(n, keep.len(), |i, col| u[(i, keep[col])]);
                factors.push((v, keep.iter().map(|&i| sign * vals[i]).collect::<Vec<f64>>()));
            }
        }

        if m != self.m {
            self.coarsen(m);
        }
        self.magnitude = magnitude;
        if !live.is_empty() {
            self.terms.push((c.clone(), sign));
        }
        if !live.is_empty() {
            let pending = Pending { s: c.s.clone(), blocks: factors };
            if sign > 0.0 { self.pending_add.push(pending) } else { self.pending_remove.push(pending) }
        }
        Ok(())
    }

    /// Adds the blocks' deferred terms to their stored `A`, and the pending contributions'
    /// terms to the stored `A` and `b`, in one pass over each column of `A` for all of them (a
    /// revisit's removal and addition cost one pass, not two).
    fn flush_terms(&mut self) {
        let (k, n) = (self.k, self.d / self.m);
        for (index, block) in self.blocks.iter_mut().enumerate() {
            flush_deferred(block, index, k, n);
        }
        if self.terms.is_empty() {
            return;
        }
        let terms = std::mem::take(&mut self.terms);
        let flush = Flush::new(&terms, k, n);
        for (index, block) in self.blocks.iter_mut().enumerate() {
            flush.b(block, index);
            flush.a(block, index, None);
        }
    }

    /// The number of blocks the system must have to hold `c` exactly.
    fn fitting_blocks(&self, c: &Contribution) -> Result<usize> {
        match self.structure {
            Structure::Dense => Ok(1),
            Structure::ActionBlocks(m) => match c.off_block_entry(m) {
                None => Ok(m),
                Some((row, col, value)) => {
                    Err(Error::NotBlockDiagonal { blocks: m, block_size: self.d / m, row, col, value })
                }
            },
            Structure::Auto => {
                // The largest divisor of the current block count that Γ fits.
                let m = (1..=self.m)
                    .rev()
                    .filter(|&m| self.m.is_multiple_of(m))
                    .find(|&m| c.off_block_entry(m).is_none())
                    .unwrap_or(1);
                Ok(m)
            }
        }
    }

    /// Reassembles the blocks into `m` coarser ones (`m` divides the current count). Exact:
    /// entries between old blocks are zero. Factors are dropped and rebuilt on the next solve.
    fn coarsen(&mut self, m: usize) {
        let (k, old_n, new_n) = (self.k, self.d / self.m, self.d / m);
        for (index, block) in self.blocks.iter_mut().enumerate() {
            flush_deferred(block, index, k, old_n);
        }
        let ratio = self.m / m;
        let old = std::mem::take(&mut self.blocks);
        self.reset_blocks(m);
        for (old_index, block) in old.iter().enumerate() {
            let target = &mut self.blocks[old_index / ratio];
            let off = (old_index % ratio) * old_n;
            for j2 in 0..k {
                for i2 in 0..old_n {
                    for j1 in 0..k {
                        for i1 in 0..old_n {
                            let (to, from) = (
                                (j1 * new_n + off + i1, j2 * new_n + off + i2),
                                (j1 * old_n + i1, j2 * old_n + i2),
                            );
                            target.a[to] = block.a[from];
                            target.a_lo[to] = block.a_lo[from];
                        }
                    }
                    let (to, from) = ((j2 * new_n + off + i2, 0), (j2 * old_n + i2, 0));
                    target.b[to] = block.b[from];
                    target.b_lo[to] = block.b_lo[from];
                    target.b_eff[to] = block.b_eff[from];
                }
            }
        }
    }

    fn solve_block(
        &mut self,
        index: usize,
        shift: f64,
        pending_add: &[Pending],
        pending_remove: &[Pending],
        flush: Option<&Flush<'_>>,
    ) -> Result<Mat<f64>> {
        let n = self.d / self.m;
        let size = n * self.k;
        let rank: usize = pending_add.iter().chain(pending_remove).map(|p| p.blocks[index].1.len()).sum();
        let strategy = self.strategy;
        let block = &mut self.blocks[index];

        let state = block
            .factor
            .as_ref()
            .map(|f| FactorState { kappa: (shift / f.shift).max(f.shift / shift), drifted: f.drifted });
        let refactor = cost::refactor(strategy, state, rank, size);

        if let Some(flush) = flush {
            flush.b(block, index);
            block.deferred.extend(flush.terms.iter().cloned());
        }
        // The stored `A` is brought up to date before a refactor reads it. On the update path
        // the factor is updated from the pending changes alone, and the terms of `A` are
        // deferred until `MAX_DEFERRED` accumulate; then they are added in the same pass that
        // computes PCG's first residual.
        let mut flush_now = block.deferred.len() > MAX_DEFERRED;
        if refactor {
            flush_deferred(block, index, self.k, n);
            factor_block(block, index, shift, &mut self.stats)?;
        } else if rank > 0 {
            let factor = block.factor.as_mut().expect("factor exists on the update path");
            let ld = factor.ld;
            if self.scratch.len() < ld * rank {
                self.scratch.resize(ld * rank, 0.0);
            }
            // `W` (`size × rank`, leading dimension `ld`, as the factor) and its weights.
            let w = &mut self.scratch[..ld * rank];
            w.fill(0.0);
            let mut alpha = vec![0.0; rank];
            let mut col = 0;
            for p in pending_add.iter().chain(pending_remove) {
                let (v, vals) = &p.blocks[index];
                for (c, &val) in vals.iter().enumerate() {
                    for (j, &sj) in p.s.iter().enumerate() {
                        if sj != 0.0 {
                            for i in 0..n {
                                w[col * ld + j * n + i] = sj * v[(i, c)];
                            }
                        }
                    }
                    alpha[col] = val;
                    col += 1;
                }
            }
            if update::rank_update(&mut factor.l, w, &mut alpha, size, ld).is_ok() {
                self.stats.rank_updates += 1;
            } else {
                self.stats.downdate_fallbacks += 1;
                flush_deferred(block, index, self.k, n);
                factor_block(block, index, shift, &mut self.stats)?;
                flush_now = false;
            }
        }

        let start = flush_now.then(|| {
            let deferred = std::mem::take(&mut block.deferred);
            let l = block.factor.as_ref().expect("a factor exists before PCG").view();
            let mut x = block.b_eff.to_owned();
            precondition(l, x.as_mut());
            let mut y: Vec<f64> = x.col_as_slice(0).iter().map(|v| shift * v).collect();
            let norm_sq = Flush::new(&deferred, self.k, n).a(block, index, Some((x.col_as_slice(0), &mut y)));
            Start { x, ax: y, a_norm_sq: norm_sq }
        });
        let (x, iterations, converged) = pcg(block, shift, start);
        self.stats.pcg_iterations += iterations;
        if converged {
            let factor = block.factor.as_mut().expect("a factor exists after PCG");
            if !refactor && iterations > 0 && factor.shift == shift {
                factor.drifted = true;
            }
            return Ok(x);
        }
        // The stale factor was not a good enough preconditioner (drift after very many
        // updates): rebuild it at the current shift, where PCG is iterative refinement of a
        // direct Cholesky solve and cannot be less accurate than the dense reference.
        self.stats.pcg_fallbacks += 1;
        flush_deferred(block, index, self.k, n);
        factor_block(block, index, shift, &mut self.stats)?;
        let (x, iterations, _) = pcg(block, shift, None);
        self.stats.pcg_iterations += iterations;
        Ok(x)
    }
}
