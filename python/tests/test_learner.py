"""The PG-ELLA learner from Python: updates, sessions from logs, checkpoints."""

import numpy as np
import pytest

import pgella


def planted(d=4, k=2, tasks=6, seed=0):
    rng = np.random.default_rng(seed)
    basis = rng.normal(size=(d, k))
    for t in range(tasks):
        s = np.zeros(k)
        s[t % k] = 1.0 + t / 10
        g = rng.normal(size=(d, d + 2))
        yield f"t{t}", basis @ s, g @ g.T / (d + 2) + np.eye(d)


def test_update_policy_basis_and_tasks():
    learner = pgella.Learner(4, 2, 1e-4, 1e-6)
    for key, alpha, gamma in planted():
        new, change = learner.update(key, alpha, gamma)
        assert new and change >= 0.0
    assert learner.tasks == [f"t{t}" for t in range(6)]
    assert learner.basis.shape == (4, 2)
    theta = learner.policy("t0")
    np.testing.assert_allclose(learner.basis @ learner.coefficients("t0"), theta, rtol=1e-12, atol=1e-12)
    with pytest.raises(KeyError):
        learner.policy("never")


def test_bad_input_is_refused_with_the_rust_message():
    learner = pgella.Learner(4, 2, 1e-4, 1e-6)
    with pytest.raises(pgella.PgellaError):
        learner.update("a", np.ones(3), np.eye(4))
    with pytest.raises(pgella.PgellaError):
        learner.update("a", np.ones(4), np.eye(3))
    with pytest.raises(pgella.PgellaError, match="lambda"):
        pgella.Learner(4, 2, 1e-4, -1.0)


def test_save_and_load_continue_bit_for_bit(tmp_path):
    items = list(planted(tasks=8))
    straight = pgella.Learner(4, 2, 1e-4, 1e-6)
    first = pgella.Learner(4, 2, 1e-4, 1e-6)
    for key, alpha, gamma in items[:4]:
        straight.update(key, alpha, gamma)
        first.update(key, alpha, gamma)
    first.save(tmp_path / "learner.json")
    resumed = pgella.Learner.load(tmp_path / "learner.json")
    for key, alpha, gamma in items[4:]:
        straight.update(key, alpha, gamma)
        resumed.update(key, alpha, gamma)
    np.testing.assert_array_equal(straight.basis, resumed.basis)
    (tmp_path / "broken.json").write_text("{}")
    with pytest.raises(pgella.PgellaError, match="not a PG-ELLA checkpoint"):
        pgella.Learner.load(tmp_path / "broken.json")


def test_sessions_from_logged_trajectories():
    env = pgella.envs.make("sm", task_seed=0)
    learner = pgella.Learner(3, 2, 1e-3, 1e-5)
    theta, sigma = np.zeros(3), np.ones(1)
    for t in range(3):
        out = pgella.rollout("sm", t, theta, sigma, 20, 150, seed=7)
        steps = out["steps"]
        reward = learner.session_from_trajectories(
            f"sm{t}",
            [out["states"][i, : steps[i]] for i in range(20)],
            [out["actions"][i, : steps[i]] for i in range(20)],
            [out["rewards"][i, : steps[i]] for i in range(20)],
            list(out["terminated"]),
            theta,
            sigma,
            pgella.envs.make("sm", task_seed=t).goal,
            horizon=150,
            worst_reward=env.worst_reward,
        )
        assert reward == pytest.approx(out["average_reward"].mean(), rel=1e-12)
    assert learner.tasks == ["sm0", "sm1", "sm2"]
    assert np.isfinite(learner.policy("sm2")).all()
