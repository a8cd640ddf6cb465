"""Batched rollouts and the estimators from logged trajectories."""

import numpy as np
import pytest

import pgella


def test_rollout_shapes_padding_and_determinism():
    out = pgella.rollout("cp", 2, np.zeros(5), np.ones(1), trajectories=9, horizon=150, seed=4)
    assert out["states"].shape == (9, 150, 4)
    assert out["actions"].shape == (9, 150, 1)
    assert out["rewards"].shape == (9, 150)
    for i, steps in enumerate(out["steps"]):
        assert np.isfinite(out["rewards"][i, :steps]).all()
        assert np.isnan(out["rewards"][i, steps:]).all()
    again = pgella.rollout("cp", 2, np.zeros(5), np.ones(1), trajectories=9, horizon=150, seed=4)
    for key in out:
        np.testing.assert_array_equal(out[key], again[key])
    other = pgella.rollout("cp", 2, np.zeros(5), np.ones(1), trajectories=9, horizon=150, seed=5)
    assert not np.array_equal(out["average_reward"], other["average_reward"])


def test_the_average_reward_is_the_mean_of_the_rewards_with_the_worst_after_leaving():
    env = pgella.envs.make("cp", task_seed=2)
    out = pgella.rollout("cp", 2, np.array([0.0, 0.0, 0.0, 0.0, 20.0]), np.ones(1), 16, 150, seed=1)
    assert out["terminated"].any()
    for i in range(16):
        steps = out["steps"][i]
        total = np.sum(out["rewards"][i, :steps]) + (150 - steps) * env.worst_reward
        assert out["average_reward"][i] == pytest.approx(total / 150, rel=1e-12)


def test_a_wrong_policy_is_refused():
    with pytest.raises(pgella.PgellaError, match="`theta` has 3 entries"):
        pgella.rollout("cp", 2, np.zeros(3), np.ones(1), 4)
    with pytest.raises(pgella.PgellaError):
        pgella.rollout("cp", 2, np.zeros(5), np.zeros(1), 4)
    # A wrong sigma is named as sigma, not blamed on theta.
    with pytest.raises(pgella.PgellaError, match="`sigma` has 2 entries; `cp` has 1 action"):
        pgella.rollout("cp", 0, np.zeros(5), np.ones(2), 5)
    with pytest.raises(pgella.PgellaError, match="`sigma` has 0 entries"):
        pgella.rollout("cp", 0, np.zeros(5), np.ones(0), 5)


@pytest.mark.parametrize("gamma", [float("nan"), float("inf"), 1e10, 1.5, 0.0, -0.5])
def test_a_discount_outside_zero_one_is_refused(gamma):
    with pytest.raises(pgella.PgellaError, match="`gamma`"):
        pgella.rollout("sm", 0, np.zeros(3), np.ones(1), 5, gamma=gamma)


def logged(out):
    steps = out["steps"]
    return (
        [out["states"][i, : steps[i]] for i in range(len(steps))],
        [out["actions"][i, : steps[i]] for i in range(len(steps))],
        [out["rewards"][i, : steps[i]] for i in range(len(steps))],
        list(out["terminated"]),
    )


@pytest.mark.parametrize("method", ["enac", "reinforce"])
def test_a_small_step_along_the_estimate_improves_the_policy(method):
    # The linear domain from θ = 0: a step along the estimated direction raises the mean
    # average reward on fresh, common random numbers (the same seed before and after).
    env = pgella.envs.make("linear", task_seed=1)
    theta, sigma = np.zeros(3), np.array([0.5])
    out = pgella.rollout("linear", 1, theta, sigma, 200, 150, seed=10)
    direction, fisher = pgella.estimate(
        method, theta, sigma, env.goal, *logged(out), horizon=150, worst_reward=env.worst_reward
    )
    assert direction.shape == (3,) and fisher.shape == (3, 3)
    np.testing.assert_allclose(fisher, fisher.T, rtol=0, atol=1e-12 * np.abs(fisher).max())
    assert np.linalg.eigvalsh(fisher).min() >= -1e-9 * np.abs(fisher).max()
    step = 0.05 * direction / np.linalg.norm(direction)
    before = pgella.rollout("linear", 1, theta, sigma, 400, 150, seed=99)["average_reward"].mean()
    after = pgella.rollout("linear", 1, theta + step, sigma, 400, 150, seed=99)["average_reward"].mean()
    assert after > before


def test_estimate_refuses_mismatched_logs():
    env = pgella.envs.make("sm")
    out = pgella.rollout("sm", 0, np.zeros(3), np.ones(1), 4, 20)
    states, actions, rewards, terminated = logged(out)
    with pytest.raises(pgella.PgellaError, match="one of each per trajectory"):
        pgella.estimate("enac", np.zeros(3), np.ones(1), env.goal, states, actions[:3], rewards, terminated, 20, -1.0)
    with pytest.raises(pgella.PgellaError, match="unknown method"):
        pgella.estimate("npg", np.zeros(3), np.ones(1), env.goal, states, actions, rewards, terminated, 20, -1.0)


@pytest.mark.parametrize("trajectories, horizon", [(10**12, 5), (5, 10**10), (2**33, 2**33)])
def test_sizes_past_the_limits_are_an_error_not_an_abort(trajectories, horizon):
    with pytest.raises(pgella.PgellaError, match="is too large"):
        pgella.rollout("sm", 0, np.zeros(3), np.ones(1), trajectories, horizon=horizon)


def test_a_huge_k_is_an_error_naming_k():
    with pytest.raises(pgella.PgellaError, match="`k`"):
        pgella.Learner(3, 10**6, 1e-3, 1e-5)


def test_an_estimate_over_a_huge_horizon_is_an_error_not_an_abort():
    env = pgella.envs.make("sm")
    out = pgella.rollout("sm", 0, np.zeros(3), np.ones(1), 4, 20)
    states, actions, rewards, terminated = logged(out)
    with pytest.raises(pgella.PgellaError, match="is too large"):
        pgella.estimate("enac", np.zeros(3), np.ones(1), env.goal, states, actions, rewards, terminated, 10**12, -1.0)
