//! Continuous-time systems and the classical Runge–Kutta step.

/// A continuous-time system `ẋ = f(x, u)`.
///
/// Implementations must not allocate in [`System::derivative`]: it runs four times per
/// simulation step inside every rollout.
pub trait System: Send + Sync {
    /// `p`, the dimension of the state.
    fn state_dim(&self) -> usize;
    /// `m`, the dimension of the action.
    fn action_dim(&self) -> usize;
    /// Writes `f(x, u)` into `dx`.
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]);
    /// Names of the state components (SPEC.md §4); `x0, x1, …` unless overridden.
    fn state_names(&self) -> Vec<String> {
        (0..self.state_dim()).map(|i| format!("x{i}")).collect()
    }
    /// Names of the action components (SPEC.md §4); `u0, u1, …` unless overridden.
    fn action_names(&self) -> Vec<String> {
        (0..self.action_dim()).map(|i| format!("u{i}")).collect()
    }
}

pub(crate) fn names(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| (*s).to_string()).collect()
}

/// Scratch for [`Rk4::step`]: the four stages and the intermediate state, allocated once.
#[derive(Debug, Clone)]
pub struct Rk4 {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
    /// The state before the last step, kept by [`crate::Task`] to undo a step that left the
    /// domain.
    pub(crate) saved: Vec<f64>,
}

impl Rk4 {
    /// Scratch for states of dimension `state_dim`.
    pub fn new(state_dim: usize) -> Self {
        let z = vec![0.0; state_dim];
        Self { k1: z.clone(), k2: z.clone(), k3: z.clone(), k4: z.clone(), saved: z.clone(), tmp: z }
    }

    /// Advances `x` by one classical fourth-order Runge–Kutta step of length `dt`, holding `u`
    /// constant over the step (zero-order hold). Allocates nothing.
    ///
    /// # Panics
    /// If `x` does not have the dimension this scratch was made for.
    #[track_caller]
    #[inline]
    pub fn step<S: System + ?Sized>(&mut self, system: &S, x: &mut [f64], u: &[f64], dt: f64) {
        let n = x.len();
        assert!(n == self.tmp.len(), "Rk4 scratch is for dimension {}, state has {n}", self.tmp.len());
        system.derivative(x, u, &mut self.k1);
        for i in 0..n {
            self.tmp[i] = x[i] + 0.5 * dt * self.k1[i];
        }
        system.derivative(&self.tmp, u, &mut self.k2);
        for i in 0..n {
            self.tmp[i] = x[i] + 0.5 * dt * self.k2[i];
        }
        system.derivative(&self.tmp, u, &mut self.k3);
        for i in 0..n {
            self.tmp[i] = x[i] + dt * self.k3[i];
        }
        system.derivative(&self.tmp, u, &mut self.k4);
        for i in 0..n {
            x[i] += dt / 6.0 * (self.k1[i] + 2.0 * self.k2[i] + 2.0 * self.k3[i] + self.k4[i]);
        }
    }
}
