//! Snapshot and restore: a solved system as plain data, and back, bit for bit.

use faer::Mat;

use crate::kron::column_major;

use super::block::{Block, Factor};
use super::{BasisSystem, SolveStats, Structure, UpdateStrategy};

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
    /// Whether the factor has drifted.
    drifted: bool,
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
                    a: column_major(b.a.as_ref()),
                    a_lo: column_major(b.a_lo.as_ref()),
                    b: column_major(b.b.as_ref()),
                    b_lo: column_major(b.b_lo.as_ref()),
                    b_eff: column_major(b.b_eff.as_ref()),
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
                let block = Block {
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
