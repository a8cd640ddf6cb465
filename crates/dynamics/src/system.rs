//! Continuous-time systems and the classical Runge–Kutta step, for one state or for several
//! states in lockstep ([`Lanes`]).

use crate::lanes::{LANES, Lanes, Real};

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
    /// Writes `f(x, u)` into `dx` for `N` states at once: lane `l` of every component is one
    /// state. Lane `l` must equal [`System::derivative`] of lane `l` bit for bit.
    ///
    /// The default calls [`System::derivative`] once per lane (and allocates). The systems of
    /// this crate write their derivative once, generically over [`Real`], and evaluate all
    /// lanes with vector instructions; they say so through [`System::vectorized`].
    fn derivative_lanes<const N: usize>(&self, x: &[Lanes<N>], u: &[Lanes<N>], dx: &mut [Lanes<N>]) {
        let (mut xs, mut us, mut dxs) = (vec![0.0; x.len()], vec![0.0; u.len()], vec![0.0; dx.len()]);
        for l in 0..N {
            gather(x, l, &mut xs);
            gather(u, l, &mut us);
            self.derivative(&xs, &us, &mut dxs);
            for (d, v) in dx.iter_mut().zip(&dxs) {
                d.0[l] = *v;
            }
        }
    }
    /// Whether [`System::derivative_lanes`] is a vectorized evaluation, so that stepping
    /// trajectories in lockstep pays; `false` unless overridden.
    fn vectorized(&self) -> bool {
        false
    }
    /// How many trajectories a lockstep rollout steps together, 8 or 16 ([`LANES`] unless
    /// overridden; a rollout steps eight for any other value). Eight fill one AVX-512
    /// register. Sixteen pay where one vector's derivative is a long chain of dependent
    /// operations, so that a second, independent vector keeps the units busy while the first
    /// waits; they cost more lanes idling at a batch's end. The numbers do not depend on it.
    fn lanes(&self) -> usize {
        LANES
    }
    /// Names of the state components (SPEC.md §4); `x0, x1, …` unless overridden.
    fn state_names(&self) -> Vec<String> {
        (0..self.state_dim()).map(|i| format!("x{i}")).collect()
    }
    /// Names of the action components (SPEC.md §4); `u0, u1, …` unless overridden.
    fn action_names(&self) -> Vec<String> {
        (0..self.action_dim()).map(|i| format!("u{i}")).collect()
    }
}

/// Lane `l` of every component of `x`, into `out`.
#[inline]
pub fn gather<const N: usize>(x: &[Lanes<N>], l: usize, out: &mut [f64]) {
    for (o, v) in out.iter_mut().zip(x) {
        *o = v.0[l];
    }
}

/// The three [`System`] methods of a system whose derivative is written once, as
/// `fn eval<T: Real>(&self, x: &[T], u: &[T], dx: &mut [T])`: both derivatives call it, and it
/// is vectorized.
macro_rules! derivative_from_eval {
    () => {
        #[inline]
        fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
            self.eval(x, u, dx);
        }
        #[inline]
        fn derivative_lanes<const N: usize>(
            &self,
            x: &[crate::lanes::Lanes<N>],
            u: &[crate::lanes::Lanes<N>],
            dx: &mut [crate::lanes::Lanes<N>],
        ) {
            self.eval(x, u, dx);
        }
        fn vectorized(&self) -> bool {
            true
        }
    };
}
pub(crate) use derivative_from_eval;

pub(crate) fn names(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| (*s).to_string()).collect()
}

/// Scratch for [`Rk4::step`]: the four stages and the intermediate state, allocated once;
/// `Rk4<f64>` for one state, `Rk4<Lanes<N>>` for `N` in lockstep.
#[derive(Debug, Clone)]
pub struct Rk4<T = f64> {
    k: [Vec<T>; 4],
    tmp: Vec<T>,
}

impl<T: Real> Rk4<T> {
    /// Scratch for states of dimension `state_dim`.
    pub fn new(state_dim: usize) -> Self {
        let z = vec![T::splat(0.0); state_dim];
        Self { k: [z.clone(), z.clone(), z.clone(), z.clone()], tmp: z }
    }

    /// Advances `x` by one classical fourth-order Runge–Kutta step of length `dt`, holding `u`
    /// constant over the step (zero-order hold). Allocates nothing (unless the system's
    /// [`System::derivative_lanes`] is the default). The same operations in the same order
    /// for `f64` and for each lane of `Lanes<N>`.
    ///
    /// The four stages are one loop around one evaluation of the derivative, so that the
    /// compiler inlines the derivative once (it did not inline four calls in a row). Inlined,
    /// the coefficients that depend only on the system's parameters are computed outside the
    /// stages (the compiler hoists them out of the rollout's steps too), and the call's stack
    /// frame goes: the three-link cart-pole executes 11% fewer instructions. Four inlined
    /// copies ran slower than the calls (docs/performance.md). Where the dimension is known
    /// (below) the compiler may unroll the loop and call the derivative once per stage
    /// instead; which it does depends on the code around the step (docs/performance.md).
    ///
    /// # Panics
    /// If `x` does not have the dimension this scratch was made for.
    #[track_caller]
    #[inline]
    pub fn step<S: System + ?Sized>(&mut self, system: &S, x: &mut [T], u: &[T], dt: f64) {
        let n = x.len();
        assert!(n == self.tmp.len(), "Rk4 scratch is for dimension {}, state has {n}", self.tmp.len());
        // Where a system states its dimension as a constant (SM, CP, 3CP, the quadrotor), one
        // arm remains after inlining; elsewhere the match runs at each step. In the arms of a
        // known dimension the stages are arrays of that length: their loops unroll and their
        // indices need no bounds checks (AVX2: SM and the quadrotor 4%, CP 2% and the linear
        // oscillators 15% fewer instructions; docs/performance.md). The three-link cart-pole
        // (eight) takes the general arm: with an arm of its own it executed 13% more. Every arm
        // does the same operations in the same order.
        match system.state_dim() {
            2 if n == 2 => self.fixed::<S, 2>(system, x, u, dt),
            4 if n == 4 => self.fixed::<S, 4>(system, x, u, dt),
            6 if n == 6 => self.fixed::<S, 6>(system, x, u, dt),
            _ => stages(system, x, u, dt, &mut self.k, &mut self.tmp),
        }
    }

    /// [`Rk4::step`] for states of dimension `P` (`x.len() == P`), with the scratch as arrays.
    #[inline]
    fn fixed<S: System + ?Sized, const P: usize>(&mut self, system: &S, x: &mut [T], u: &[T], dt: f64) {
        fn array<T, const P: usize>(v: &mut [T]) -> &mut [T; P] {
            v.try_into().expect("the scratch has the state's dimension")
        }
        let Self { k: [k1, k2, k3, k4], tmp } = self;
        let mut k: [&mut [T; P]; 4] = [array(k1), array(k2), array(k3), array(k4)];
        stages(system, x, u, dt, &mut k, &mut array::<T, P>(tmp));
    }
}

/// The four stages of [`Rk4::step`] and its final sum, into `x`; `k` and `tmp` are the state's
/// length.
///
/// Inlined always: with two callers, marked only `#[inline]`, it cost the three-link cart-pole
/// 19% more instructions.
#[allow(clippy::inline_always)]
#[inline(always)]
fn stages<T: Real, S: System + ?Sized, K: AsRef<[T]> + AsMut<[T]>>(
    system: &S,
    x: &mut [T],
    u: &[T],
    dt: f64,
    k: &mut [K; 4],
    tmp: &mut K,
) {
    let n = x.len();
    let tmp = &mut tmp.as_mut()[..n];
    let (half, whole, sixth, two) = (T::splat(0.5 * dt), T::splat(dt), T::splat(dt / 6.0), T::splat(2.0));
    for s in 0..4 {
        // The first stage evaluates at `x`, the others at `tmp`.
        let at: &[T] = if s == 0 { x } else { tmp };
        T::derivative(system, at, u, k[s].as_mut());
        // The next stage's state: `x + h/2 k₁`, `x + h/2 k₂`, `x + h k₃`.
        if let Some(&step) = [half, half, whole].get(s) {
            let ks = k[s].as_ref();
            for i in 0..n {
                tmp[i] = x[i] + step * ks[i];
            }
        }
    }
    let [k1, k2, k3, k4] = &*k;
    // Sliced to `n` first, so that the loop's indices need no bounds checks.
    let (k1, k2, k3, k4) = (&k1.as_ref()[..n], &k2.as_ref()[..n], &k3.as_ref()[..n], &k4.as_ref()[..n]);
    for i in 0..n {
        x[i] = x[i] + sixth * (k1[i] + two * k2[i] + two * k3[i] + k4[i]);
    }
}

/// How [`Rk4`] evaluates a system's derivative for each kind of number.
pub trait Derivative: Sized {
    /// [`System::derivative`] for `f64`, [`System::derivative_lanes`] for `Lanes<N>`.
    fn derivative<S: System + ?Sized>(system: &S, x: &[Self], u: &[Self], dx: &mut [Self]);
}

impl Derivative for f64 {
    #[inline]
    fn derivative<S: System + ?Sized>(system: &S, x: &[f64], u: &[f64], dx: &mut [f64]) {
        system.derivative(x, u, dx);
    }
}

impl<const N: usize> Derivative for Lanes<N> {
    #[inline]
    fn derivative<S: System + ?Sized>(system: &S, x: &[Self], u: &[Self], dx: &mut [Self]) {
        system.derivative_lanes(x, u, dx);
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// One step of `system` from `x` by [`Rk4::step`] (the arm of the system's dimension) and by
    /// the general arm, as bits.
    fn both_arms<T: Real, S: System>(system: &S, x: &[T], u: &[T]) -> (Vec<T>, Vec<T>) {
        let mut rk4 = Rk4::new(x.len());
        let (mut by_step, mut general) = (x.to_vec(), x.to_vec());
        rk4.step(system, &mut by_step, u, 0.02);
        stages(system, &mut general, u, 0.02, &mut rk4.k, &mut rk4.tmp);
        (by_step, general)
    }

    /// The arms of a known dimension give the general arm's bits, for one state and for eight
    /// in lockstep, on every system that takes one (dimensions 2, 4 and 6).
    fn arms_agree<S: System>(system: &S) {
        let (p, m) = (system.state_dim(), system.action_dim());
        let mut rng = ChaCha8Rng::seed_from_u64(p as u64);
        let mut draw =
            |k: usize, scale: f64| -> Vec<f64> { (0..k).map(|_| rng.random_range(-scale..scale)).collect() };
        for _ in 0..200 {
            let (x, u) = (draw(p, 3.0), draw(m, 10.0));
            let (a, b) = both_arms(system, &x, &u);
            assert_eq!(
                a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            let lanes =
                |k: usize, scale: f64, draw: &mut dyn FnMut(usize, f64) -> Vec<f64>| -> Vec<Lanes<8>> {
                    let columns: Vec<Vec<f64>> = (0..8).map(|_| draw(k, scale)).collect();
                    (0..k).map(|i| Lanes::from_fn(|l| columns[l][i])).collect()
                };
            let (x, u) = (lanes(p, 3.0, &mut draw), lanes(m, 10.0, &mut draw));
            let (a, b) = both_arms(system, &x, &u);
            for (a, b) in a.iter().zip(&b) {
                assert_eq!(a.0.map(f64::to_bits), b.0.map(f64::to_bits));
            }
        }
    }

    #[test]
    fn the_arms_of_a_known_dimension_give_the_general_bits() {
        arms_agree(&crate::mass_spring::MassSpringRanges::default().sample(1).expect("valid").system);
        arms_agree(&crate::cart_pole::CartPoleRanges::default().sample(1).expect("valid").system);
        arms_agree(&crate::quadrotor::QuadrotorRanges::default().sample(1).expect("valid").system);
        arms_agree(&crate::linear::LinearSystem::sample_oscillator(1).system);
    }
}
