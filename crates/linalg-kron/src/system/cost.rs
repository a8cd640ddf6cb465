//! The cost model: whether a block's factor is rebuilt or updated before a solve.
//!
//! Costs are in one unit in which a refactorization of a block of size `N` costs `N³/3`; the
//! constants are measured (the linalg-kron README gives the benchmarks behind them).

use super::UpdateStrategy;
use super::pcg::SOLVE_TOL;

/// `c_u`: cost of one column of a rank update, per `N²`, in units where a refactorization
/// costs `N³/3`. Measured on whole revisit sessions (benchmark `basis_update/crossover_*`, as
/// the linalg-kron README records): it puts a revisit's crossover at `k = 6·c_u = 21`.
pub(super) const UPDATE_TO_FACTOR_COST: f64 = 3.5;

/// `c_p`: cost of one PCG iteration (the product with `A` and two triangular solves, two
/// passes over `N²` entries) in the same units. Measured (benchmarks `basis_update/new_task_*`
/// against `basis_update/dense_refactor_*`, in the README) at the sizes where it streams from
/// memory; in cache it is lower, so this errs towards refactoring.
pub(super) const PCG_ITERATION_COST: f64 = 40.0;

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
pub(super) const MAX_SHIFT_RATIO: f64 = 2.0;

/// What the decision needs to know about a block's existing factor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FactorState {
    /// `max(c/c₀, c₀/c)` for the factor's shift `c₀` and the solve's shift `c`: PCG on the
    /// stale factor has condition number at most this.
    pub(super) kappa: f64,
    /// The factor has drifted by the rounding of its updates (see `Factor::drifted`).
    pub(super) drifted: bool,
}

/// Whether to rebuild the factor of a block of size `size` before its solve, rather than apply
/// the pending change of rank `rank` to it and let PCG absorb a moved shift. `None`: the block
/// has no factor yet.
///
/// A factor whose shift has moved by more than [`MAX_SHIFT_RATIO`] is always rebuilt, and an
/// unchanged one (`rank = 0`, `κ = 1`) never is. Between the two, [`UpdateStrategy`] decides;
/// the cost model compares `c_u·r + c_p·iterations(κ)` with `N/3 + c_p` (per `N²`), and
/// rebuilds a drifted factor at the first change.
pub(super) fn refactor(
    strategy: UpdateStrategy,
    factor: Option<FactorState>,
    rank: usize,
    size: usize,
) -> bool {
    let Some(FactorState { kappa, drifted }) = factor else {
        return true;
    };
    let changed = rank > 0 || kappa > 1.0;
    kappa > MAX_SHIFT_RATIO
        || match strategy {
            UpdateStrategy::AlwaysRefactor => changed,
            UpdateStrategy::AlwaysUpdate => false,
            UpdateStrategy::CostModel => {
                let update =
                    UPDATE_TO_FACTOR_COST * rank as f64 + PCG_ITERATION_COST * expected_pcg_iterations(kappa);
                let rebuild = size as f64 / 3.0 + PCG_ITERATION_COST;
                // A drifted factor would cost a PCG step on every later solve; rebuilding it
                // once costs less over the revisits it then serves.
                changed && (rebuild < update || drifted)
            }
        }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRESH: Option<FactorState> = Some(FactorState { kappa: 1.0, drifted: false });

    #[test]
    fn a_missing_or_far_moved_factor_is_always_rebuilt_and_an_unchanged_one_never() {
        for strategy in
            [UpdateStrategy::CostModel, UpdateStrategy::AlwaysUpdate, UpdateStrategy::AlwaysRefactor]
        {
            assert!(refactor(strategy, None, 0, 8), "{strategy:?}");
            let moved = Some(FactorState { kappa: MAX_SHIFT_RATIO * 1.01, drifted: false });
            assert!(refactor(strategy, moved, 0, 10_000), "{strategy:?}");
            assert!(!refactor(strategy, FRESH, 0, 8), "{strategy:?}");
            let drifted = Some(FactorState { kappa: 1.0, drifted: true });
            assert!(!refactor(strategy, drifted, 0, 8), "{strategy:?}: nothing changed");
        }
    }

    #[test]
    fn the_fixed_strategies_do_what_they_say() {
        let near = Some(FactorState { kappa: 1.5, drifted: false });
        assert!(refactor(UpdateStrategy::AlwaysRefactor, FRESH, 4, 10_000));
        assert!(refactor(UpdateStrategy::AlwaysRefactor, near, 0, 10_000));
        assert!(!refactor(UpdateStrategy::AlwaysUpdate, FRESH, 4, 8));
        assert!(!refactor(UpdateStrategy::AlwaysUpdate, near, 0, 8));
    }

    /// A revisit changes a block of `n` features by rank `2n` on an unchanged shift: the cost
    /// model updates when `N/3 > 2n·c_u`, i.e. `k > 6·c_u = 21`, whatever `n` is.
    #[test]
    fn a_revisit_is_an_update_beyond_k_21_whatever_n() {
        assert_eq!(6.0 * UPDATE_TO_FACTOR_COST, 21.0);
        for n in [1, 2, 5, 16, 64] {
            for k in [1, 3, 20] {
                assert!(refactor(UpdateStrategy::CostModel, FRESH, 2 * n, n * k), "n = {n}, k = {k}");
            }
            for k in [22, 32, 100] {
                assert!(!refactor(UpdateStrategy::CostModel, FRESH, 2 * n, n * k), "n = {n}, k = {k}");
            }
            // Drift tips it to a rebuild.
            let drifted = Some(FactorState { kappa: 1.0, drifted: true });
            assert!(refactor(UpdateStrategy::CostModel, drifted, 2 * n, n * 100));
        }
    }

    /// A new task moves the shift a little: a large block keeps its factor and lets PCG work,
    /// a small one is rebuilt (at the paper's sizes, `k ≤ 3`, always).
    #[test]
    fn a_small_shift_keeps_a_large_factor_and_rebuilds_a_small_one() {
        let moved = Some(FactorState { kappa: 1.05, drifted: false });
        assert_eq!(expected_pcg_iterations(1.05), 8.0);
        assert_eq!(expected_pcg_iterations(1.0), 1.0);
        assert!(refactor(UpdateStrategy::CostModel, moved, 0, 3 * 9));
        assert!(!refactor(UpdateStrategy::CostModel, moved, 0, 4096));
    }
}
