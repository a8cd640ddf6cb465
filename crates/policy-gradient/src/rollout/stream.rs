//! Where a batch's randomness comes from: one ChaCha8 stream per trajectory, seeded by SplitMix64.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use records::splitmix;

/// Where a batch's randomness comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream {
    /// The base seed of the run.
    pub seed: u64,
    /// The task's index or key.
    pub task: u64,
    /// The iteration (or session) number.
    pub iteration: u64,
}

impl Stream {
    /// The seed of trajectory `index`'s generator: [`Stream::trajectory_rng`] is
    /// `ChaCha8Rng::seed_from_u64` of it. A caller that steps an environment elsewhere (the
    /// Python package's `collect`) seeds its start and its noise with it to draw the same
    /// trajectory.
    pub fn trajectory_seed(&self, index: u64) -> u64 {
        let mut h = splitmix(self.seed);
        for v in [self.task, self.iteration, index] {
            h = splitmix(h ^ v);
        }
        h
    }

    /// The generator of trajectory `index`.
    pub fn trajectory_rng(&self, index: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.trajectory_seed(index))
    }
}
