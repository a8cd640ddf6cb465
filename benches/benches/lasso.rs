//! Placeholder until the lasso benchmark lands.
fn main() {}
