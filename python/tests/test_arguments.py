"""Every argument is converted in one place: a bad value raises ``PgellaError`` naming that
argument (checked in the order of the signature), and what NumPy reads as float64 (lists,
integer and float32 arrays) is accepted with the same result as float64 arrays."""

import inspect
import pathlib

import numpy as np
import pytest

import pgella

BAD_COUNTS = [-3, 3.0, True, None, "3", 2**64, [3]]


def raises_naming(name, call):
    with pytest.raises(pgella.PgellaError) as info:
        call()
    assert f"`{name}" in str(info.value), str(info.value)
    return str(info.value)


def rollout(**changes):
    args = dict(domain="cp", task_seed=0, theta=np.zeros(5), sigma=np.ones(1), trajectories=3, horizon=20)
    args.update(changes)
    return pgella.rollout(**args)


@pytest.mark.parametrize("value", BAD_COUNTS)
@pytest.mark.parametrize("name", ["trajectories", "horizon", "task_seed", "seed", "iteration"])
def test_rollout_names_a_bad_integer(name, value):
    if name in ("horizon", "seed", "iteration") and value is None:
        return  # None is "not given": the default
    raises_naming(name, lambda: rollout(**{name: value}))


@pytest.mark.parametrize("value", [None, "x", [[0.0] * 5], np.array([0, np.nan, 0, 0, 0]), object()])
def test_rollout_names_a_bad_theta(value):
    raises_naming("theta", lambda: rollout(theta=value))


def test_a_wrong_sigma_is_named_as_sigma_and_a_bad_domain_as_domain():
    message = raises_naming("sigma", lambda: rollout(sigma=np.ones(2)))
    assert "1 action" in message
    raises_naming("domain", lambda: rollout(domain=None))
    raises_naming("domain", lambda: pgella.envs.make(None))
    for gamma in (float("nan"), float("inf"), 1.5, 0.0, "0.9", True):
        raises_naming("gamma", lambda: rollout(gamma=gamma))


def test_lists_integer_and_float32_arrays_read_as_float64():
    base = rollout()
    for theta, sigma in [
        ([0, 0, 0, 0, 0], [1]),
        (np.zeros(5, dtype=np.int64), np.ones(1, dtype=np.int32)),
        (np.zeros(5, dtype=np.float32), np.ones(1, dtype=np.float32)),
        ((0.0,) * 5, (1.0,)),
    ]:
        out = rollout(theta=theta, sigma=sigma, trajectories=np.int64(3), horizon=np.uint16(20))
        np.testing.assert_array_equal(out["average_reward"], base["average_reward"])


def logged(count=2, horizon=20):
    out = rollout(trajectories=count, horizon=horizon)
    steps = out["steps"]
    return (
        [out["states"][i][: steps[i]] for i in range(count)],
        [out["actions"][i][: steps[i]] for i in range(count)],
        [out["rewards"][i][: steps[i]] for i in range(count)],
        [bool(t) for t in out["terminated"]],
    )


def estimate(**changes):
    states, actions, rewards, terminated = logged()
    args = dict(
        method="enac", theta=np.zeros(5), sigma=np.ones(1), goal=np.zeros(4), states=states, actions=actions,
        rewards=rewards, terminated=terminated, horizon=20, worst_reward=-100.0,
    )
    args.update(changes)
    return pgella.estimate(**args)


def test_estimate_names_each_bad_argument_in_signature_order():
    raises_naming("sigma", lambda: estimate(sigma=np.array([])))
    raises_naming("goal", lambda: estimate(goal=np.zeros(3)))
    raises_naming("goal", lambda: estimate(goal=None))
    # With both wrong, the first in the signature is named.
    raises_naming("sigma", lambda: estimate(sigma="x", goal=np.zeros(3)))
    raises_naming("method", lambda: estimate(method=None))
    raises_naming("states", lambda: estimate(states=None))
    raises_naming("states[0]", lambda: estimate(states=[np.zeros(4)] * 2))
    raises_naming("rewards[1]", lambda: estimate(rewards=[np.zeros(3), "r"]))
    raises_naming("terminated[1]", lambda: estimate(terminated=[0, 2]))
    raises_naming("horizon", lambda: estimate(horizon=-1))
    raises_naming("worst_reward", lambda: estimate(worst_reward=float("nan")))
    raises_naming("ridge", lambda: estimate(ridge="r"))


def test_terminated_as_zero_and_one_is_read_as_bools():
    states, actions, rewards, terminated = logged()
    as_ints = [int(t) for t in terminated]
    a = estimate(terminated=terminated)
    b = estimate(terminated=as_ints, states=[s.tolist() for s in states])
    np.testing.assert_array_equal(a[0], b[0])


def test_the_learner_and_lasso_name_their_arguments(tmp_path):
    raises_naming("k", lambda: pgella.Learner(3, -1, 0.1, 0.1))
    raises_naming("d", lambda: pgella.Learner(2.5, 1, 0.1, 0.1))
    raises_naming("mu", lambda: pgella.Learner(3, 1, None, 0.1))
    raises_naming("seed", lambda: pgella.Learner(3, 1, 0.1, 0.1, seed=-1))
    learner = pgella.Learner(3, 1, 0.1, 0.1)
    raises_naming("key", lambda: learner.update(None, np.ones(3), np.eye(3)))
    raises_naming("alpha", lambda: learner.update("t", "a", np.eye(3)))
    raises_naming("gamma", lambda: learner.update("t", np.ones(3), np.ones(3)))
    assert learner.update("t", [1, 2, 3], np.eye(3, dtype=np.float32).tolist())[0]
    raises_naming("path", lambda: learner.save(None))
    learner.save(pathlib.Path(tmp_path) / "l.json")
    assert pgella.Learner.load(str(pathlib.Path(tmp_path) / "l.json")).tasks == ["t"]
    raises_naming("max_iterations", lambda: pgella.lasso_design(np.eye(2), np.ones(2), 0.1, max_iterations=-5))
    raises_naming("x", lambda: pgella.lasso_design(np.ones(2), np.ones(2), 0.1))
    raises_naming("y_sq", lambda: pgella.lasso_gram(np.eye(2), np.ones(2), 0.1, None))


def test_env_names_its_arguments():
    raises_naming("task_seed", lambda: pgella.envs.make("sm", task_seed=-1))
    raises_naming("horizon", lambda: pgella.envs.make("sm", horizon=1.5))
    core = pgella._core.Env("sm")
    raises_naming("seed", lambda: core.reset(-2))
    core.reset(0)
    raises_naming("action", lambda: core.step("a"))
    observation, *_ = core.step([0])
    assert observation.shape == (2,)


def test_the_signatures_show_the_defaults():
    assert str(inspect.signature(pgella.rollout)).endswith("horizon=150, seed=0, iteration=0, gamma=0.99)")
    assert "gamma=0.99, ridge=1e-06" in str(inspect.signature(pgella.estimate))
    assert "seed=0, hessian_ridge=1e-6" in pgella.Learner.__text_signature__
