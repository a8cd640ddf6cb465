//! A stateful, gymnasium-style episode over any [`Environment`], for users who step by hand:
//! `reset(seed) → observation`, `step(action) → (observation, reward, terminated, truncated)`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{Error, Result};
use crate::task::{Environment, Termination};

/// What one [`Episode::step`] returns, as gymnasium's `step`: the new observation (the state,
/// held at the last in-bounds state if the step left the domain), the step's reward
/// `R(x_h, a_h)`, whether the episode ended by leaving the domain (`terminated`, with the
/// reason) and whether it reached its horizon (`truncated`).
#[derive(Debug, Clone, PartialEq)]
pub struct Transition<'a> {
    /// The state after the step.
    pub observation: &'a [f64],
    /// The step's reward.
    pub reward: f64,
    /// `Some` if the step left the domain: the episode is over.
    pub terminated: Option<Termination>,
    /// The horizon was reached: the episode is over.
    pub truncated: bool,
}

/// An episode of at most `horizon` steps of an environment, owning its state and scratch.
pub struct Episode<E: Environment> {
    env: E,
    scratch: E::Scratch,
    x: Vec<f64>,
    horizon: usize,
    steps: usize,
    over: bool,
    started: bool,
    /// The stream `reset` seeded: after the initial state's draws, the process noise's
    /// (for an environment that has any, [`Environment::disturbance_dim`]).
    rng: ChaCha8Rng,
    xi: Vec<f64>,
}

impl<E: Environment> Episode<E> {
    /// An episode of `env` that truncates after `horizon` steps (the paper's is 150). Call
    /// [`Episode::reset`] before the first step.
    pub fn new(env: E, horizon: usize) -> Self {
        let scratch = env.scratch();
        let x = vec![0.0; env.state_dim()];
        let xi = vec![0.0; env.disturbance_dim()];
        Self {
            env,
            scratch,
            x,
            horizon,
            steps: 0,
            over: true,
            started: false,
            rng: ChaCha8Rng::seed_from_u64(0),
            xi,
        }
    }

    /// Starts an episode: `x₀ = μ₀ + S₀^{1/2} ξ` with `ξ` standard normal from a ChaCha8
    /// stream seeded by `seed` (the same seed, the same start; the same stream then gives the
    /// process noise of an environment that has any). Returns the observation.
    pub fn reset(&mut self, seed: u64) -> &[f64] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let xi: Vec<f64> = (0..self.x.len()).map(|_| StandardNormal.sample(&mut rng)).collect();
        self.env.reset(&xi, &mut self.x);
        self.rng = rng;
        self.steps = 0;
        self.over = false;
        self.started = true;
        &self.x
    }

    /// Applies `action` for one time step.
    ///
    /// # Errors
    /// [`Error::NoEpisode`] before the first [`Episode::reset`] or after the episode ended;
    /// [`Error::InvalidParameter`] if `action` does not have the environment's action
    /// dimension, or if it is not finite.
    pub fn step(&mut self, action: &[f64]) -> Result<Transition<'_>> {
        let refuse =
            |why: &'static str, value: f64| Err(Error::InvalidParameter { key: "action".into(), value, why });
        if !self.started {
            return Err(Error::NoEpisode("the episode has not started"));
        }
        if self.over {
            return Err(Error::NoEpisode("the episode is over (terminated or truncated)"));
        }
        if action.len() != self.env.action_dim() {
            return refuse("has the wrong number of components for this environment", action.len() as f64);
        }
        if let Some(v) = action.iter().find(|v| !v.is_finite()) {
            return refuse("has a component that is not finite", *v);
        }
        let outcome = if self.xi.is_empty() {
            self.env.step(&mut self.x, action, &mut self.scratch)
        } else {
            for v in &mut self.xi {
                *v = StandardNormal.sample(&mut self.rng);
            }
            self.env.step_disturbed(&mut self.x, action, &self.xi, &mut self.scratch)
        };
        self.steps += 1;
        let truncated = outcome.terminated.is_none() && self.steps >= self.horizon;
        self.over = outcome.terminated.is_some() || truncated;
        Ok(Transition {
            observation: &self.x,
            reward: outcome.reward,
            terminated: outcome.terminated,
            truncated,
        })
    }

    /// The current state.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The steps taken since the last reset.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The environment.
    pub fn env(&self) -> &E {
        &self.env
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Domain;

    #[test]
    fn an_episode_resets_by_seed_steps_and_truncates_or_terminates() {
        let mut episode = Episode::new(Domain::CartPole.sample(3), 5);
        let never = episode.step(&[0.0]).unwrap_err().to_string();
        assert_eq!(never, "the episode has not started: call reset first");
        let first = episode.reset(7).to_vec();
        assert_eq!(episode.reset(7), first.as_slice(), "the same seed, the same start");
        assert_ne!(episode.reset(8), first.as_slice());
        episode.reset(7);
        let mut direct = first.clone();
        let task = Domain::CartPole.sample(3);
        let mut scratch = task.scratch();
        for h in 0..5 {
            let expected = task.step(&mut direct, &[0.1], &mut scratch);
            let t = episode.step(&[0.1]).unwrap();
            assert_eq!((t.observation, t.reward, t.terminated), (direct.as_slice(), expected.reward, None));
            assert_eq!(t.truncated, h == 4);
        }
        let over = episode.step(&[0.1]).unwrap_err().to_string();
        assert_eq!(over, "the episode is over (terminated or truncated): call reset first");
        episode.reset(1);
        assert!(episode.step(&[0.1, 0.2]).unwrap_err().to_string().contains("wrong number"));
        assert!(episode.step(&[f64::NAN]).unwrap_err().to_string().contains("not finite"));
        // A force that throws the pole over ends the episode by termination, not truncation.
        let mut episode = Episode::new(Domain::CartPole.sample(3), 150);
        episode.reset(2);
        let ended = (0..150).map(|_| episode.step(&[60.0]).unwrap().terminated).find(Option::is_some);
        assert!(matches!(ended, Some(Some(Termination::OutOfBounds { .. }))), "{ended:?}");
        assert!(episode.step(&[0.0]).is_err());
    }
}
