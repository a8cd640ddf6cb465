//! Where a batch's randomness comes from: one ChaCha8 stream per trajectory, seeded by SplitMix64.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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

/// SplitMix64's finalizer, a bijective mix of 64 bits.
pub(crate) fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from `seed` for the purpose `domain` and item `index` (SplitMix64 chained):
/// how every crate of this workspace splits one run seed into independent streams.
pub fn derive_seed(seed: u64, domain: u64, index: u64) -> u64 {
    splitmix(splitmix(splitmix(seed) ^ domain) ^ index)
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
