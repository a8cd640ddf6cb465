#![doc = include_str!("../README.md")]

mod atomic;
pub mod envelope;
pub mod seed;

pub use atomic::{write_atomic, write_atomic_with};
pub use seed::{derive_seed, fnv1a, splitmix};
