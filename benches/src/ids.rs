//! Every benchmark ID that `cargo xtask bench-report` reads, in one table: the benchmarks name
//! their groups and parameters through it, and the report finds their results through it, so
//! that renaming one cannot silently drop a figure from the report. A full ID is
//! `"{group}/{parameter}"` ([`id`]).

/// Trajectories per batch of the rollout benchmarks.
pub const ROLLOUT_TRAJECTORIES: usize = 50;
/// Steps per trajectory of the rollout benchmarks.
pub const ROLLOUT_HORIZON: usize = 150;
/// A batch of 50 trajectories of 150 steps on one thread, lanes in lockstep; parameter: the system.
pub const ROLLOUTS_SINGLE: &str = "rollouts/single";
/// The same batch on all cores.
pub const ROLLOUTS_PARALLEL: &str = "rollouts/parallel";
/// The same batch on one thread, one trajectory at a time.
pub const ROLLOUTS_PORTABLE: &str = "rollouts/portable";
/// A batch of [`ROLLOUTS_SINGLE`] and two of its parts alone, back to back; parameter
/// `{system}/{part}`, the part one of [`PART_ROLLOUT`], [`PART_SIMULATION`] and [`PART_DRAWS`].
pub const ROLLOUTS_PARTS: &str = "rollouts/parts";
/// The whole rollout of the batch.
pub const PART_ROLLOUT: &str = "rollout";
/// Its simulation alone: the same trajectories' steps (their initial states and actions
/// replayed, drawn beforehand), in lockstep as the rollout steps them, with no policy, draws,
/// records or sums.
pub const PART_SIMULATION: &str = "simulation";
/// Its standard normal draws alone: every trajectory's stream seeded and drawn from as often as
/// its rollout draws.
pub const PART_DRAWS: &str = "draws";
/// The scalar reference loop (RK4 of the cart-pole on stack arrays, fixed feedback, no noise).
pub const ROLLOUTS_REFERENCE: &str = "rollouts/reference";
/// The reference loop's system: its only parameter.
pub const REFERENCE_SYSTEM: &str = "cp";
/// Bare environment steps; parameter: the system.
pub const DYNAMICS_STEP: &str = "dynamics/step";
/// Environment steps per iteration of [`DYNAMICS_STEP`].
pub const DYNAMICS_STEPS_PER_ITERATION: usize = 1000;
/// One learning session of `reproduce`; parameter: the system.
pub const PGELLA_DOMAIN_SESSION: &str = "pgella/domain_session";
/// Its PG-ELLA update alone; parameter: the system.
pub const PGELLA_DOMAIN_UPDATE: &str = "pgella/domain_update";
/// One whole `pgella` update against the number of tasks; parameter `T{tasks}`.
pub const PGELLA_SESSION: &str = "pgella/session";
/// The basis update's cost against the number of tasks; parameter `T{tasks}`.
pub const BASIS_TASKS: &str = "basis_update/tasks";
/// The factor's rank update, this crate's kernel against faer's.
pub const RANK_UPDATE: &str = "basis_update/rank_update";
/// [`RANK_UPDATE`]'s own kernel at `N = 1024`, rank 32.
pub const RANK_UPDATE_OWN: &str = "panel_N1024_r32";
/// [`RANK_UPDATE`]'s faer kernel at `N = 1024`, rank 32.
pub const RANK_UPDATE_FAER: &str = "faer_N1024_r32";

/// A revisit's basis update with `m` action blocks; parameter [`basis_cell`].
pub fn basis_revisit(m: usize) -> String {
    format!("basis_update/revisit/m{m}")
}

/// The dense refactor it is compared with; parameter [`basis_cell`].
pub fn basis_dense(m: usize) -> String {
    format!("basis_update/dense_refactor/m{m}")
}

/// The basis benchmarks' parameter for `d` and `k`.
pub fn basis_cell(d: usize, k: usize) -> String {
    format!("d{d}_k{k}")
}

/// The full ID of `parameter` in `group`.
pub fn id(group: &str, parameter: &str) -> String {
    format!("{group}/{parameter}")
}

/// The criterion filter of `bench-report --quick`: the cells the report uses.
pub const QUICK_FILTER: &str = "basis_update/(revisit|dense_refactor)/m./d(4|8|16|32)_k(8|16|32|64)$|basis_update/tasks|basis_update/rank_update|dynamics|lasso|pgella|rollouts|estimator";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quick_filter_keeps_every_group_the_report_reads() {
        let groups = [
            ROLLOUTS_SINGLE,
            ROLLOUTS_PARALLEL,
            ROLLOUTS_PORTABLE,
            ROLLOUTS_REFERENCE,
            DYNAMICS_STEP,
            PGELLA_DOMAIN_SESSION,
            PGELLA_DOMAIN_UPDATE,
            PGELLA_SESSION,
            BASIS_TASKS,
            RANK_UPDATE,
        ];
        let alternatives: Vec<&str> = QUICK_FILTER.split('|').collect();
        for group in groups {
            let root = group.split('/').next().unwrap();
            assert!(
                alternatives.iter().any(|a| group.starts_with(a) || *a == root),
                "`{group}` is not kept by the quick filter"
            );
        }
        assert!(id(&basis_revisit(1), &basis_cell(16, 32)).starts_with("basis_update/revisit/m1/d16_k32"));
    }
}
