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
//! matrix at once: up to [`MAX_DEFERRED`] are held back and applied to vectors through their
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
//!   `κ = 1.05`, 20 for `κ = 2`). A factor older than `κ = 2` ([`MAX_SHIFT_RATIO`]) is always
//!   rebuilt; `T` doubles only `log₂ T` times, so on this path the amortized cost of a new
//!   task is `O(k²n³ + k²n²)` whatever `T` is. Which way is cheaper is the cost model's call.
//! * **Block structure**: `Γ` is block-diagonal across the `m` action dimensions (`m` blocks of
//!   `n` features, `d = n·m`). After permuting `vec(L)` the `dk × dk` system splits into `m`
//!   independent systems of size `nk`, which cuts factorization costs by `m²` and update costs
//!   by `m` (a revisit touches `m` blocks of rank `2n` instead of one of rank `2d`).
//! * **Cost model** ([`UpdateStrategy::CostModel`], per block and per solve): a rank-`r`
//!   update costs about `c_u·r·N²`, a PCG iteration `c_p·N²`, a refactor `N³/3`, in one unit.
//!   The constants [`UPDATE_TO_FACTOR_COST`] (`c_u`) and [`PCG_ITERATION_COST`] (`c_p`) are
//!   measured: the blocked Cholesky runs at matrix-multiply speed while the rank update and
//!   PCG are bound by vector operations and memory traffic, so both are well above one. For a
//!   revisit (`r = 2n`, `N = nk`) the update wins when `k > 6·c_u ≈ 21`, for any `n`.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::reborrow::ReborrowMut;
use faer::{Mat, MatMut, MatRef, Par, Side, Spec};

use crate::contribution::Contribution;
use crate::error::{Error, Result};
use crate::update;

/// Cost of one column of a rank update, per `N²`, in units where a refactorization costs
/// `N³/3`. Measured for whole revisit sessions (benchmark `basis_update/crossover_*`): the
/// two paths cost the same at `k ≈ 20` for both `d = 4` and `d = 16` (at `k = 16` the update
/// is 8–13% slower, at `k = 32` 8–22% faster), so `6·c_u ≈ 21`. The rank update alone
/// ([`crate::update::rank_update`], benchmark `basis_update/rank_update`) measures
/// `c_u ≈ 2.7` at `N = 1024`; the rest is the revisit's extra solve pass.
pub(crate) const UPDATE_TO_FACTOR_COST: f64 = 3.5;

/// Cost of one PCG iteration (two passes over `N²` entries: the product with `A` and the two
/// triangular solves) in the same units as [`UPDATE_TO_FACTOR_COST`]: about 14 at `N = 512`,
/// where everything sits in cache, and about 45 at `N ≥ 1024`, where it streams from memory
/// (benchmark `basis_update/new_task_*` against `basis_update/dense_refactor_*`). A
/// refactorization runs at matrix-multiply speed, so at the sizes of the paper's experiments
/// the cost model prefers a refactor to a long PCG solve after a new task.
pub(crate) const PCG_ITERATION_COST: f64 = 40.0;

/// PCG iterations to reach [`SOLVE_TOL`] on a system of condition number `κ`, from the
/// classical bound `2((√κ − 1)/(√κ + 1))^i`; one when `κ = 1` (the confirming residual).
fn expected_pcg_iterations(kappa: f64) -> f64 {
    if kappa <= 1.0 + 1e-12 {
        return 1.0;
    }
    let rate = (kappa.sqrt() - 1.0) / (kappa.sqrt() + 1.0);
    (SOLVE_TOL.ln() / rate.ln()).ceil().max(1.0)
}

/// The factor is refactored when the shift has moved by more than this ratio since it was
/// built: PCG's condition number is bounded by the ratio.
pub(crate) const MAX_SHIFT_RATIO: f64 = 2.0;

/// Backward-error tolerance of the solve: it stops when
/// `‖b − (A + λT·I)x‖ ≤ SOLVE_TOL · (‖A + λT·I‖_F ‖x‖ + ‖b‖)`.
pub const SOLVE_TOL: f64 = 1e-15;

const MAX_PCG_ITERATIONS: usize = 60;

/// Terms of `A` a block holds back before adding them into its stored matrix (eight revisits).
/// Until then the solve applies them through their Kronecker structure, so a revisit's pass
/// over the stored matrix only reads it; the pass that adds them writes it, once for all.
pub(crate) const MAX_DEFERRED: usize = 16;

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

/// One action block's system of size `N = n·k`.
///
/// `A_a` and `b_a` are accumulated with compensated (two-sum) summation, as `hi + lo`: a
/// revisit subtracts exactly what it added, so the stored system stays equal to the sum over
/// live tasks even when a removed contribution dwarfed the rest. Only the lower triangle of
/// `A_a` is stored (the upper one is zero), which halves the memory traffic of an update.
#[derive(Debug, Clone)]
struct Block {
    /// `A_a = a + a_lo`, lower triangles of `N × N` matrices.
    a: Mat<f64>,
    a_lo: Mat<f64>,
    /// `b_a = b + b_lo`, `N × 1`.
    b: Mat<f64>,
    b_lo: Mat<f64>,
    /// `b + b_lo` rounded once.
    b_eff: Mat<f64>,
    /// Lower Cholesky factor of `A_a,applied + shift·I`, if built.
    factor: Option<Factor>,
    /// Terms of `A_a` not yet added into `a`/`a_lo` (their `b` part is): the exact `A_a` is
    /// the stored one plus these. Applied to vectors through their Kronecker structure
    /// (`O(nk + n²)` each) until [`MAX_DEFERRED`] accumulate.
    deferred: Vec<(Contribution, f64)>,
    /// This block's index among the `m` and its feature count `n` (where its terms sit in `Γ`).
    index: usize,
    n: usize,
}

#[derive(Debug, Clone)]
struct Factor {
    /// The lower triangle, column-major with leading dimension `ld`
    /// ([`update::leading_dimension`], which keeps the rank update's columns from aliasing).
    l: Vec<f64>,
    size: usize,
    ld: usize,
    shift: f64,
    /// The factor has drifted from the exact matrix by the rounding of its updates far enough
    /// that a direct solve no longer meets [`SOLVE_TOL`] on an unchanged shift, so every solve
    /// pays a PCG step; the cost model rebuilds it at the next change.
    drifted: bool,
}

impl Factor {
    fn zeros(size: usize, shift: f64) -> Self {
        let ld = update::leading_dimension(size);
        Self { l: vec![0.0; ld * size], size, ld, shift, drifted: false }
    }

    fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice_with_stride(&self.l, self.size, self.size, self.ld)
    }

    fn view_mut(&mut self) -> MatMut<'_, f64> {
        MatMut::from_column_major_slice_with_stride_mut(&mut self.l, self.size, self.size, self.ld)
    }

    /// The entries column by column without the padding (the snapshot's form).
    fn to_vec(&self) -> Vec<f64> {
        (0..self.size).flat_map(|j| self.l[j * self.ld..j * self.ld + self.size].iter().copied()).collect()
    }

    fn from_vec(v: &[f64], size: usize, shift: f64) -> Option<Self> {
        if v.len() != size * size || !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        let mut factor = Self::zeros(size, shift);
        for j in 0..size {
            factor.l[j * factor.ld..j * factor.ld + size].copy_from_slice(&v[j * size..(j + 1) * size]);
        }
        Some(factor)
    }
}

/// A low-rank change of the factors not yet applied: per block, `W diag(α) Wᵀ` with
/// `W = s ⊗ V_a`, where `Γ_a = V_a diag(λ_a) V_aᵀ` (positive eigenpairs only).
#[derive(Debug, Clone)]
struct Pending {
    s: Vec<f64>,
    /// Per block of the structure at the time: eigenvectors (`n × r`) and signed eigenvalues.
    blocks: Vec<(Mat<f64>, Vec<f64>)>,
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

        let refactor = match &block.factor {
            None => true,
            Some(f) => {
                // PCG on the stale factor has condition number at most κ.
                let kappa = (shift / f.shift).max(f.shift / shift);
                let changed = rank > 0 || kappa > 1.0;
                kappa > MAX_SHIFT_RATIO
                    || match strategy {
                        UpdateStrategy::AlwaysRefactor => changed,
                        UpdateStrategy::AlwaysUpdate => false,
                        UpdateStrategy::CostModel => {
                            let update = UPDATE_TO_FACTOR_COST * rank as f64
                                + PCG_ITERATION_COST * expected_pcg_iterations(kappa);
                            let refactor = size as f64 / 3.0 + PCG_ITERATION_COST;
                            // A drifted factor would cost a PCG step on every later solve;
                            // rebuilding it once costs less over the revisits it then serves.
                            changed && (refactor < update || f.drifted)
                        }
                    }
            }
        };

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

/// The pending terms of a solve, ready to be added to each block's stored `A` and `b`.
struct Flush<'a> {
    terms: &'a [(Contribution, f64)],
    /// Per term, the indices `j` with `s_j ≠ 0`.
    live: Vec<Vec<usize>>,
    k: usize,
    n: usize,
    /// One past the last row any term touches.
    last: usize,
}

impl<'a> Flush<'a> {
    fn new(terms: &'a [(Contribution, f64)], k: usize, n: usize) -> Self {
        let live: Vec<Vec<usize>> =
            terms.iter().map(|(c, _)| (0..k).filter(|&j| c.s[j] != 0.0).collect()).collect();
        let last = live.iter().filter_map(|l| l.last()).max().map_or(0, |&j| (j + 1) * n);
        Self { terms, live, k, n, last }
    }

    /// `b_a += Σ sign · s ⊗ (Γ α)_a`, compensated.
    fn b(&self, block: &mut Block, index: usize) {
        let (n, off) = (self.n, index * self.n);
        for (t, (c, sign)) in self.terms.iter().enumerate() {
            for &j in &self.live[t] {
                for i in 0..n {
                    let at = (j * n + i, 0);
                    two_sum_add(
                        &mut block.b[at],
                        &mut block.b_lo[at],
                        sign * c.s[j] * c.gamma_alpha[off + i],
                    );
                    block.b_eff[at] = block.b[at] + block.b_lo[at];
                }
            }
        }
    }

    /// `A_a += Σ sign · (s sᵀ) ⊗ Γ_a`, compensated, one pass over each column for all terms.
    /// With `residual = (x, y)`, the same pass adds `A_a,new x` to `y` and returns `‖hi‖_F²`.
    fn a(&self, block: &mut Block, index: usize, residual: Option<(&[f64], &mut [f64])>) -> f64 {
        pulp::Arch::new().dispatch(FlushPass { flush: self, block, index, residual })
    }
}

/// [`Flush::a`] as a [`pulp::WithSimd`] operation: its body is inlined into the dispatcher's
/// function compiled for the detected instruction set (AVX2 and FMA on x86-64), where the
/// compiler vectorizes the loops. The sums run in a fixed order, so the bits do not depend on
/// the instruction set.
struct FlushPass<'a, 'b, 'c> {
    flush: &'a Flush<'b>,
    block: &'a mut Block,
    index: usize,
    residual: Option<(&'c [f64], &'c mut [f64])>,
}

impl pulp::WithSimd for FlushPass<'_, '_, '_> {
    type Output = f64;

    // Inlined into the dispatcher, so that it is compiled for the dispatched instruction set.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f64 {
        let Self { flush, block, index, mut residual } = self;
        let (k, n, last) = (flush.k, flush.n, flush.last);
        let size = n * k;
        let off = index * n;
        let mut columns = vec![0.0; size * flush.terms.len()];
        let mut norm_sq = 0.0;
        for i2 in 0..n {
            // Column (j2, i2) of (s sᵀ) ⊗ Γ_a is s_j2 · (s ⊗ Γ_a[:, i2]).
            for (t, (c, _)) in flush.terms.iter().enumerate() {
                let column = &mut columns[t * size..(t + 1) * size];
                for &j1 in &flush.live[t] {
                    for i1 in 0..n {
                        column[j1 * n + i1] = c.s[j1] * c.gamma[(off + i1, off + i2)];
                    }
                }
            }
            let mut weighted: Vec<(f64, &[f64])> = Vec::with_capacity(flush.terms.len());
            for j2 in 0..k {
                let col = j2 * n + i2;
                let hi = &mut block.a.col_as_slice_mut(col)[col..];
                let lo = &mut block.a_lo.col_as_slice_mut(col)[col..];
                // The lower triangle, rows from `col` to the end of the last live block of any
                // term (rows of zero coefficients hold zeros and add exactly nothing).
                if last > col {
                    weighted.clear();
                    weighted.extend(flush.terms.iter().enumerate().filter_map(|(t, (c, sign))| {
                        let w = sign * c.s[j2];
                        (w != 0.0).then(|| (w, &columns[t * size + col..t * size + last]))
                    }));
                    add_columns(&mut hi[..last - col], &mut lo[..last - col], &weighted);
                }
                if let Some((x, y)) = residual.as_mut() {
                    norm_sq += symv_column(y, hi, x, col);
                }
            }
        }
        norm_sq
    }
}

/// `hi + lo ← hi + lo + Σ_t w_t x_t` entrywise, with compensated (two-sum) additions, two terms
/// per pass (a revisit's removal and addition in one); then each pair is normalized, so that
/// `hi` is the sum rounded to nearest and `|lo| ≤ ulp(hi)/2`.
#[allow(clippy::inline_always)]
#[inline(always)]
fn add_columns(hi: &mut [f64], lo: &mut [f64], terms: &[(f64, &[f64])]) {
    for pair in terms.chunks(2) {
        if let [(w0, x0), (w1, x1)] = pair {
            for (((h, l), &a), &b) in hi.iter_mut().zip(lo.iter_mut()).zip(*x0).zip(*x1) {
                two_sum_add(h, l, w0 * a);
                two_sum_add(h, l, w1 * b);
            }
        } else {
            let (w0, x0) = pair[0];
            for ((h, l), &a) in hi.iter_mut().zip(lo.iter_mut()).zip(x0) {
                two_sum_add(h, l, w0 * a);
            }
        }
    }
    for (h, l) in hi.iter_mut().zip(lo.iter_mut()) {
        (*h, *l) = two_sum(*h, *l);
    }
}

/// `(s, e)` with `s = fl(a + b)` and `s + e = a + b` exactly (Knuth's two-sum).
#[allow(clippy::inline_always)]
#[inline(always)]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let sum = a + b;
    let virtual_b = sum - a;
    (sum, (a - (sum - virtual_b)) + (b - virtual_b))
}

/// `hi + lo ← hi + lo + x` without losing the rounding error of the addition (Knuth's two-sum).
// Always inlined, so that it is compiled with the instruction set of the dispatching caller.
#[allow(clippy::inline_always)]
#[inline(always)]
fn two_sum_add(hi: &mut f64, lo: &mut f64, x: f64) {
    let sum = *hi + x;
    let virtual_x = sum - *hi;
    let error = (*hi - (sum - virtual_x)) + (x - virtual_x);
    *hi = sum;
    *lo += error;
}

/// Factors `A_a + shift·I` into the block's factor.
fn factor_block(block: &mut Block, index: usize, shift: f64, stats: &mut SolveStats) -> Result<()> {
    let size = block.a.nrows();
    let mut factor = block.factor.take().unwrap_or_else(|| Factor::zeros(size, shift));
    factor.shift = shift;
    factor.drifted = false;
    let mut l = factor.view_mut();
    for j in 0..size {
        for i in 0..size {
            l[(i, j)] = if i < j { 0.0 } else { block.a[(i, j)] + block.a_lo[(i, j)] };
        }
        l[(j, j)] += shift;
    }
    let mut mem =
        MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(size, Par::Seq, Spec::default()));
    let result = llt::factor::cholesky_in_place(
        l.as_mut(),
        llt::factor::LltRegularization::default(),
        Par::Seq,
        MemStack::new(&mut mem),
        Spec::default(),
    );
    stats.refactors += 1;
    match result {
        Ok(_) => {
            block.factor = Some(factor);
            Ok(())
        }
        Err(llt::factor::LltError::NonPositivePivot { index: pivot }) => {
            Err(Error::NotPositiveDefinite { block: index, pivot })
        }
    }
}

/// `y ← (A + shift·I) x` with `A = hi + lo` given by lower triangles. Returns `‖hi‖_F²`,
/// which costs nothing extra while the entries stream by.
fn apply_operator(y: &mut Mat<f64>, block: &Block, x: &Mat<f64>, shift: f64) -> f64 {
    let (x, y) = (x.col_as_slice(0), y.col_as_slice_mut(0));
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = shift * xi;
    }
    let norm_sq = symv_lower_add(y, block.a.as_ref(), x);
    apply_deferred(y, block, x);
    norm_sq
}

/// `y += Σ sign · ((s sᵀ) ⊗ Γ_a) x` over the block's deferred terms, through the Kronecker
/// structure: with `X` the `n × k` matrix of `x`, the term is `vec(Γ_a X s sᵀ)`, so
/// `u = X s`, `v = Γ_a u`, and column `j` of `Y` gains `sign · s_j · v`.
fn apply_deferred(y: &mut [f64], block: &Block, x: &[f64]) {
    let (n, off) = (block.n, block.index * block.n);
    let (mut u, mut v) = (vec![0.0; n], vec![0.0; n]);
    for (c, sign) in &block.deferred {
        u.fill(0.0);
        for (j, &sj) in c.s.iter().enumerate() {
            if sj != 0.0 {
                for (ui, xi) in u.iter_mut().zip(&x[j * n..(j + 1) * n]) {
                    *ui += sj * xi;
                }
            }
        }
        for (i, vi) in v.iter_mut().enumerate() {
            *vi = (0..n).map(|l| c.gamma[(off + i, off + l)] * u[l]).sum();
        }
        for (j, &sj) in c.s.iter().enumerate() {
            if sj != 0.0 {
                let w = sign * sj;
                for (yi, vi) in y[j * n..(j + 1) * n].iter_mut().zip(&v) {
                    *yi += w * vi;
                }
            }
        }
    }
}

/// An upper bound on `‖D‖_F` for `D = Σ_t sign_t (s_t s_tᵀ) ⊗ Γ_t` over the block's deferred
/// terms, from their Gram matrix, `⟨(s sᵀ) ⊗ Γ, (u uᵀ) ⊗ Δ⟩ = (s·u)² ⟨Γ, Δ⟩`, in
/// `O(terms² (k + n²))`. A revisit's removal and addition largely cancel, so `‖D‖_F` is far below
/// the triangle bound `Σ_t ‖s_t‖² ‖Γ_t‖_F = S`, which would make the tolerance collapse as terms
/// accumulate. Each Gram entry is at most `‖s‖²‖u‖²‖Γ‖_F‖Δ‖_F` in size, so the rounding of the
/// whole sum is at most `γ_m S²` with `m` its number of operations (the classical bound for a
/// sum of products); the bound adds that.
fn deferred_norm(block: &Block) -> f64 {
    let (n, off) = (block.n, block.index * block.n);
    let terms = &block.deferred;
    let (mut gram, mut scale) = (0.0, 0.0);
    for (a, (c, sc)) in terms.iter().enumerate() {
        let gc = c.gamma.as_ref().submatrix(off, off, n, n);
        scale += c.s.iter().map(|v| v * v).sum::<f64>() * gc.norm_l2();
        for (b, (e, se)) in terms.iter().enumerate().skip(a) {
            let ge = e.gamma.as_ref().submatrix(off, off, n, n);
            let su: f64 = c.s.iter().zip(&e.s).map(|(x, y)| x * y).sum();
            let mut inner = 0.0;
            for j in 0..n {
                for i in 0..n {
                    inner += gc[(i, j)] * ge[(i, j)];
                }
            }
            let weight = if a == b { 1.0 } else { 2.0 };
            gram += weight * sc * se * su * su * inner;
        }
    }
    let k = terms.first().map_or(0, |(c, _)| c.s.len());
    let operations = (terms.len() * terms.len() * (k + n * n + 8)) as f64;
    let gamma = operations * f64::EPSILON / (1.0 - operations * f64::EPSILON).max(0.5);
    (gram.max(0.0) + gamma * scale * scale).sqrt()
}

/// Adds a block's deferred terms into its stored `A` (their `b` part is already there).
fn flush_deferred(block: &mut Block, index: usize, k: usize, n: usize) {
    if block.deferred.is_empty() {
        return;
    }
    let deferred = std::mem::take(&mut block.deferred);
    Flush::new(&deferred, k, n).a(block, index, None);
}

/// Lanes of the vectorized loops: two AVX2 registers of four `f64`, so that each lane's
/// running sum waits on its own add.
const LANES: usize = 8;

/// `y += A x` for the symmetric stored `A`, given by the lower triangle of `hi` (column-major, as
/// BLAS `symv`); returns `‖hi‖_F²`. The pairs `(hi, lo)` are kept normalized (`hi` is `hi + lo`
/// rounded to nearest), so `hi` is the stored `A` rounded once, as a dense solver would hold
/// it, and the product reads half the data. The sums run in a fixed order (eight interleaved
/// partial sums per column), so the result has the same bits whichever instruction set the
/// dispatch picks.
fn symv_lower_add(y: &mut [f64], hi: MatRef<'_, f64>, x: &[f64]) -> f64 {
    pulp::Arch::new().dispatch(Symv { y, hi, x })
}

/// The arguments of [`symv_lower_add`], as a [`pulp::WithSimd`] operation: its body is inlined
/// into the dispatcher's function compiled for the detected instruction set (AVX2 and FMA on
/// x86-64), where the compiler vectorizes the lane loops.
struct Symv<'a> {
    y: &'a mut [f64],
    hi: MatRef<'a, f64>,
    x: &'a [f64],
}

impl pulp::WithSimd for Symv<'_> {
    type Output = f64;

    // Inlined into the dispatcher, so that it is compiled for the dispatched instruction set.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f64 {
        let Self { y, hi, x } = self;
        let mut norm_sq = 0.0;
        for j in 0..x.len() {
            norm_sq += symv_column(y, lower_column(hi, j), x, j);
        }
        norm_sq
    }
}

/// Rows `j..` of column `j` of a column-major matrix.
#[allow(clippy::inline_always)]
#[inline(always)]
fn lower_column(a: MatRef<'_, f64>, j: usize) -> &[f64] {
    &a.col(j).try_as_col_major().expect("owned matrices are column-major").as_slice()[j..]
}

/// Column `j` of `y += A x` for a symmetric matrix stored by its lower triangle: `h = A[j.., j]`.
/// Returns column `j`'s share of `‖A‖_F²` (`h₀² + 2 Σ h_i²`), with eight interleaved partial
/// sums in a fixed order.
#[allow(clippy::inline_always)]
#[inline(always)]
fn symv_column(y: &mut [f64], h: &[f64], x: &[f64], j: usize) -> f64 {
    let xj = x[j];
    y[j] += h[0] * xj;
    let (ys, xs, hs) = (&mut y[j + 1..], &x[j + 1..], &h[1..]);
    let (mut acc, mut sq) = ([0.0; LANES], [0.0; LANES]);
    let whole = ys.len() / LANES * LANES;
    let chunks = ys[..whole]
        .chunks_exact_mut(LANES)
        .zip(xs[..whole].chunks_exact(LANES))
        .zip(hs[..whole].chunks_exact(LANES));
    for ((yc, xc), hc) in chunks {
        for lane in 0..LANES {
            yc[lane] += hc[lane] * xj;
            acc[lane] += hc[lane] * xc[lane];
            sq[lane] += hc[lane] * hc[lane];
        }
    }
    let (mut acc_tail, mut sq_tail) = (0.0, 0.0);
    for i in whole..ys.len() {
        ys[i] += hs[i] * xj;
        acc_tail += hs[i] * xs[i];
        sq_tail += hs[i] * hs[i];
    }
    y[j] += acc.iter().sum::<f64>() + acc_tail;
    h[0] * h[0] + 2.0 * (sq.iter().sum::<f64>() + sq_tail)
}

fn precondition(l: MatRef<'_, f64>, mut r: MatMut<'_, f64>) {
    solve_lower_triangular_in_place(l, r.rb_mut(), Par::Seq);
    solve_upper_triangular_in_place(l.transpose(), r.rb_mut(), Par::Seq);
}

fn dot(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    (0..a.nrows()).map(|i| a[(i, 0)] * b[(i, 0)]).sum()
}

/// PCG's starting point computed elsewhere: `x₀ = F⁻¹ b`, `(A + shift·I) x₀` and `‖A‖_F²`.
struct Start {
    x: Mat<f64>,
    ax: Vec<f64>,
    a_norm_sq: f64,
}

/// PCG on `(A + shift·I) x = b` preconditioned by the block's factor, started from the
/// preconditioned right-hand side (the direct solve when the factor is current). Returns
/// `(x, iterations, converged)`.
fn pcg(block: &Block, shift: f64, start: Option<Start>) -> (Mat<f64>, usize, bool) {
    let l = block.factor.as_ref().expect("a factor exists before PCG").view();
    let b = block.b_eff.as_ref();
    let size = b.nrows();
    let b_norm = b.norm_l2();

    let (mut x, mut r, a_norm_sq) = match start {
        Some(Start { x, ax, a_norm_sq }) => (x, Mat::from_fn(size, 1, |i, _| ax[i]), a_norm_sq),
        None => {
            let mut x = b.to_owned();
            precondition(l, x.as_mut());
            let mut r = Mat::zeros(size, 1);
            let a_norm_sq = apply_operator(&mut r, block, &x, shift);
            (x, r, a_norm_sq)
        }
    };
    for i in 0..size {
        r[(i, 0)] = b[(i, 0)] - r[(i, 0)];
    }
    // ‖A + shift·I‖_F, with `hi` standing for the stored `A` (`lo` is below its last bit),
    // less a bound on the deferred terms: a lower bound on the exact norm, so the tolerance is
    // never looser than with the exact `A`.
    let trace: f64 = (0..size).map(|i| block.a[(i, i)]).sum();
    let stored = (a_norm_sq + 2.0 * shift * trace + shift * shift * size as f64).max(0.0).sqrt();
    let op_norm = (stored - deferred_norm(block)).max(0.0);
    let tolerance = |x: &Mat<f64>| SOLVE_TOL * (op_norm * x.norm_l2() + b_norm);

    // Steps taken since `r` was last computed as `b − (A + shift·I)x`.
    let mut steps_since_true = 0;
    let mut z = Mat::zeros(size, 1);
    let mut p = Mat::zeros(size, 1);
    let mut q = Mat::zeros(size, 1);
    let mut rz = 0.0;
    let mut restart = true;
    for iteration in 0..=MAX_PCG_ITERATIONS {
        if r.norm_l2() <= tolerance(&x) {
            // One step after a true residual, the recursive residual `r₀ − step·q` differs from
            // the true one by the rounding of `x₀ + step·p`, of `q = (A + shift·I)p` (scaled by
            // the step, which is small next to `x`) and of `r₀` itself: the same order as the
            // error of evaluating the true residual afresh. Over more steps it drifts.
            if steps_since_true <= 1 {
                return (x, iteration, true);
            }
            // Confirm on the true residual.
            apply_operator(&mut q, block, &x, shift);
            for i in 0..size {
                r[(i, 0)] = b[(i, 0)] - q[(i, 0)];
            }
            if r.norm_l2() <= tolerance(&x) {
                return (x, iteration, true);
            }
            steps_since_true = 0;
            restart = true;
        }
        if iteration == MAX_PCG_ITERATIONS {
            break;
        }
        z.copy_from(&r);
        precondition(l, z.as_mut());
        let rz_next = dot(r.as_ref(), z.as_ref());
        if restart {
            p.copy_from(&z);
            restart = false;
        } else {
            let beta = rz_next / rz;
            for i in 0..size {
                p[(i, 0)] = z[(i, 0)] + beta * p[(i, 0)];
            }
        }
        rz = rz_next;
        apply_operator(&mut q, block, &p, shift);
        let pq = dot(p.as_ref(), q.as_ref());
        if pq <= 0.0 || !pq.is_finite() {
            return (x, iteration, false);
        }
        let step = rz / pq;
        for i in 0..size {
            x[(i, 0)] += step * p[(i, 0)];
            r[(i, 0)] -= step * q[(i, 0)];
        }
        steps_since_true += 1;
    }
    (x, MAX_PCG_ITERATIONS, false)
}

/// The complete state of a [`BasisSystem`] with no pending work, as plain data: serialize it
/// (it derives serde's traits) and [`BasisSystem::restore`] it to continue bit-identically.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Snapshot {
    d: usize,
    k: usize,
    lambda: f64,
    tasks: usize,
    structure: Structure,
    strategy: UpdateStrategy,
    m: usize,
    blocks: Vec<BlockSnapshot>,
    stats: SolveStats,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct BlockSnapshot {
    a: Vec<f64>,
    a_lo: Vec<f64>,
    b: Vec<f64>,
    b_lo: Vec<f64>,
    b_eff: Vec<f64>,
    factor: Option<(Vec<f64>, f64)>,
    /// Whether the factor has drifted (absent in older snapshots: not known to have).
    #[serde(default)]
    drifted: bool,
}

fn mat_to_vec(m: &Mat<f64>) -> Vec<f64> {
    (0..m.ncols()).flat_map(|j| (0..m.nrows()).map(move |i| m[(i, j)])).collect()
}

fn vec_to_mat(v: &[f64], rows: usize, cols: usize) -> Option<Mat<f64>> {
    (v.len() == rows * cols && v.iter().all(|x| x.is_finite()))
        .then(|| Mat::from_fn(rows, cols, |i, j| v[i + j * rows]))
}

impl BasisSystem {
    /// The system's state as plain data, after applying any pending contributions' terms to
    /// `A` and `b`.
    ///
    /// # Panics
    /// If factor updates are pending: take snapshots after [`BasisSystem::solve`].
    pub fn snapshot(&mut self) -> Snapshot {
        self.flush_terms();
        assert!(
            self.pending_add.is_empty() && self.pending_remove.is_empty(),
            "snapshot() needs a solved system: call solve() first"
        );
        Snapshot {
            d: self.d,
            k: self.k,
            lambda: self.lambda,
            tasks: self.tasks,
            structure: self.structure,
            strategy: self.strategy,
            m: self.m,
            blocks: self
                .blocks
                .iter()
                .map(|b| BlockSnapshot {
                    a: mat_to_vec(&b.a),
                    a_lo: mat_to_vec(&b.a_lo),
                    b: mat_to_vec(&b.b),
                    b_lo: mat_to_vec(&b.b_lo),
                    b_eff: mat_to_vec(&b.b_eff),
                    factor: b.factor.as_ref().map(|f| (f.to_vec(), f.shift)),
                    drifted: b.factor.as_ref().is_some_and(|f| f.drifted),
                })
                .collect(),
            stats: self.stats,
        }
    }

    /// The system a [`Snapshot`] describes, or `None` if the snapshot is inconsistent
    /// (wrong sizes, non-finite entries, a block count that does not divide `d`).
    pub fn restore(snapshot: &Snapshot) -> Option<Self> {
        let Snapshot { d, k, lambda, tasks, structure, strategy, m, ref blocks, stats } = *snapshot;
        if d == 0
            || k == 0
            || m == 0
            || !d.is_multiple_of(m)
            || blocks.len() != m
            || !(lambda.is_finite() && lambda > 0.0)
        {
            return None;
        }
        let size = d / m * k;
        let blocks = blocks
            .iter()
            .enumerate()
            .map(|(index, b)| {
                let factor = match &b.factor {
                    None => None,
                    Some((l, shift)) => {
                        let mut factor = Factor::from_vec(l, size, *shift)?;
                        factor.drifted = b.drifted;
                        Some(factor)
                    }
                };
                let mut block = Block {
                    a: vec_to_mat(&b.a, size, size)?,
                    a_lo: vec_to_mat(&b.a_lo, size, size)?,
                    b: vec_to_mat(&b.b, size, 1)?,
                    b_lo: vec_to_mat(&b.b_lo, size, 1)?,
                    b_eff: vec_to_mat(&b.b_eff, size, 1)?,
                    factor,
                    deferred: Vec::new(),
                    index,
                    n: d / m,
                };
                // Snapshots written before the pairs were kept normalized.
                for j in 0..size {
                    for i in j..size {
                        let (hi, lo) = (block.a[(i, j)], block.a_lo[(i, j)]);
                        (block.a[(i, j)], block.a_lo[(i, j)]) = two_sum(hi, lo);
                    }
                }
                Some(block)
            })
            .collect::<Option<Vec<_>>>()?;
        // The bound restarts from what is stored (an upper bound on every entry).
        let magnitude = blocks
            .iter()
            .map(|b| b.a.norm_max() + b.a_lo.norm_max() + b.b.norm_max() + b.b_lo.norm_max())
            .sum();
        Some(Self {
            d,
            k,
            lambda,
            tasks,
            structure,
            strategy,
            m,
            blocks,
            terms: Vec::new(),
            pending_add: Vec::new(),
            pending_remove: Vec::new(),
            stats,
            magnitude,
            scratch: Vec::new(),
        })
    }
}
