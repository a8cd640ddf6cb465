#![doc = include_str!("../README.md")]

mod checkpoint;
mod config;
mod error;
mod learner;

pub use checkpoint::FORMAT_VERSION;
pub use config::{Config, FirstVisit, ValidConfig};
pub use error::{Error, Result};
pub use learner::{Learner, SessionReport, TaskState};

/// SplitMix64 of three words: derives independent seeds from the run seed.
pub(crate) fn mix(seed: u64, domain: u64, index: u64) -> u64 {
    let f = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    f(f(f(seed) ^ domain) ^ index)
}
