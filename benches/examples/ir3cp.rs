use dynamics::{Domain, Environment};
use policy_gradient::{Batch, Features, LinearGaussianPolicy, Stream, rollout};
fn main() {
    let reps: u64 = std::env::args().nth(1).map_or(2, |s| s.parse().unwrap());
    let mut task = Domain::ThreeLink.sample(1);
    task.bounds_mut().fill(f64::INFINITY);
    let policy =
        LinearGaussianPolicy::zeros(Features::GoalRelativeWithBias, task.state_dim(), vec![0.5]).unwrap();
    let mut batch = Batch::new(48, 150, 0.99);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut s = 0.0;
    let t = std::time::Instant::now();
    for iteration in 0..reps {
        pool.install(|| {
            rollout(&task, &policy, Stream { seed: 1, task: 0, iteration }, 48, &mut batch).unwrap()
        });
        s += batch.mean_average_reward();
    }
    println!("{s:.17e} {:.3} M steps/s", (reps * 48 * 150) as f64 / t.elapsed().as_secs_f64() / 1e6);
}
