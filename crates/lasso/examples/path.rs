//! A lasso path on a design matrix: a sparse signal in 40 features from 100 noisy samples,
//! the path from the critical penalty down, and where along it the true support is found.
//!
//! `cargo run -p lasso --example path`

use lasso::{ElasticNet, Options, geometric_penalties};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() -> Result<(), lasso::Error> {
    let (n, p) = (100, 40);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // X is n × p, column-major; the signal has 4 nonzero weights.
    let x: Vec<f64> = (0..n * p).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut truth = vec![0.0; p];
    for (j, w) in [(0, 3.0), (10, -2.0), (20, 1.5), (30, 1.0)] {
        truth[j] = w;
    }
    let y: Vec<f64> = (0..n)
        .map(|i| (0..p).map(|j| x[i + j * n] * truth[j]).sum::<f64>() + 0.05 * rng.random_range(-1.0..1.0))
        .collect();

    let problem = ElasticNet::lasso(&x, n, p, &y, 1.0)?;
    let alphas = geometric_penalties(problem.critical_penalty(), 1e-3, 12);
    let path = problem.path(&alphas, &Options::default())?;
    println!("{:>10}  {:>8}  {:>12}  support", "alpha", "nonzeros", "duality gap");
    for (alpha, solution) in alphas.iter().zip(&path) {
        assert!(solution.converged(), "alpha {alpha}: {:?}", solution.status);
        let support: Vec<usize> = (0..p).filter(|&j| solution.coefficients[j] != 0.0).collect();
        println!(
            "{alpha:>10.4}  {:>8}  {:>12.2e}  {:?}",
            support.len(),
            solution.duality_gap.unwrap_or(f64::NAN),
            &support[..support.len().min(8)]
        );
    }
    // At the critical penalty nothing is selected; somewhere down the path exactly the truth is.
    assert!(path[0].coefficients.iter().all(|&v| v == 0.0));
    let exact = path.iter().position(|s| (0..p).all(|j| (s.coefficients[j] != 0.0) == (truth[j] != 0.0)));
    let exact = exact.expect("the path passes through the true support");
    println!("the true support {{0, 10, 20, 30}} is selected exactly at alpha = {:.4}", alphas[exact]);
    Ok(())
}
