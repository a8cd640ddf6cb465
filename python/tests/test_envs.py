"""The environments: gymnasium's checker, the documented behaviour, and bit-identical agreement
with the Rust command line on the same seeds."""

import csv
import os
import pathlib
import subprocess

import numpy as np
import pytest

import pgella

SIMULATE_STREAM = 0x5349_4D55_4C41_5445  # xtask simulate's initial-state stream tag


def test_every_domain_passes_gymnasiums_checker():
    checker = pytest.importorskip("gymnasium.utils.env_checker")
    for name in pgella.domains():
        env = pgella.envs.make(name, task_seed=2)
        checker.check_env(env, skip_render_check=True)


def test_a_step_without_an_episode_says_so():
    env = pgella.envs.make("cp", task_seed=3, horizon=1)
    with pytest.raises(pgella.PgellaError, match="the episode has not started: call reset first"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    env.step(np.zeros(1))
    with pytest.raises(pgella.PgellaError, match="the episode is over"):
        env.step(np.zeros(1))


def test_reset_step_and_attributes():
    env = pgella.envs.make("cp", task_seed=3, horizon=5)
    obs, info = env.reset(seed=1)
    assert obs.shape == (4,) and info == {}
    again, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs, again)
    assert env.state_names == ["x", "x_dot", "theta", "theta_dot"]
    assert env.action_names == ["F"]
    assert set(env.parameters) == {"mc", "mp", "l", "i", "d"}
    for h in range(5):
        obs, reward, terminated, truncated, _ = env.step([0.0])
        assert reward <= 0.0 and not terminated
        assert truncated == (h == 4)
    with pytest.raises(pgella.PgellaError, match="over"):
        env.step([0.0])


def test_bad_input_is_a_python_exception_with_the_rust_message():
    with pytest.raises(pgella.PgellaError, match="unknown domain `cartpole`"):
        pgella.envs.make("cartpole")
    env = pgella.envs.make("sm")
    env.reset(seed=0)
    with pytest.raises(pgella.PgellaError):
        env.step([1.0, 2.0])
    with pytest.raises(pgella.PgellaError):
        env.step([float("nan")])


def test_leaving_the_bounds_terminates():
    env = pgella.envs.make("cp", task_seed=1)
    env.reset(seed=0)
    for _ in range(150):
        obs, reward, terminated, truncated, _ = env.step([1e6])
        if terminated:
            break
    assert terminated and reward >= env.worst_reward
    assert np.all(np.abs(obs - env.goal) <= env.bounds)


def xtask_binary(root):
    """The `xtask` binary to compare with: `$PGELLA_XTASK`, else one the workspace already
    built (release, then debug). Nothing is built here: a test run should not compile the
    workspace for minutes."""
    given = os.environ.get("PGELLA_XTASK")
    if given:
        return pathlib.Path(given)
    for profile in ("release", "debug"):
        path = root / "target" / profile / "xtask"
        if path.is_file():
            return path
    return None


@pytest.mark.parametrize("name", ["sm", "cp", "3cp", "quad", "linear", "lq"])
def test_stepping_agrees_bit_for_bit_with_cargo_xtask_simulate(name, root, tmp_path):
    xtask = xtask_binary(root)
    if xtask is None:
        pytest.skip("no xtask binary: build one (`cargo build --release -p xtask`) or set PGELLA_XTASK")
    seed = 5
    out = tmp_path / f"{name}.csv"
    subprocess.run(
        [str(xtask), "simulate", name, "--task-seed", str(seed), "--steps", "40", "--actions", "zero",
         "--out", str(out)],
        cwd=root, check=True,
    )
    rows = list(csv.DictReader(out.open()))
    env = pgella.envs.make(name, task_seed=seed, horizon=40)
    obs, _ = env.reset(seed=seed ^ SIMULATE_STREAM)
    names = env.state_names
    for row in rows:
        expected = np.array([float(row[n]) for n in names])
        np.testing.assert_array_equal(obs, expected)
        obs, reward, terminated, _, _ = env.step(np.zeros(len(env.action_names)))
        assert reward == float(row["reward"])
        if terminated:
            break


def test_sample_task_and_domains():
    assert pgella.domains() == ["sm", "cp", "3cp", "quad", "linear", "lq"]
    params = pgella.sample_task("sm", 4)
    assert set(params) == {"k", "d", "m", "goal"}
    assert 1.0 <= params["k"] <= 10.0 and 0.5 <= params["m"] <= 5.0
    assert pgella.sample_task("sm", 4) == params != pgella.sample_task("sm", 5)
    assert pgella.envs.make("sm", task_seed=4).parameters == params
    with pytest.raises(pgella.PgellaError):
        pgella.sample_task("nope", 0)


def test_the_environments_work_without_gymnasium():
    # A fresh interpreter in which `import gymnasium` fails.
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import pgella\n"
        "env = pgella.envs.make('quad', task_seed=1)\n"
        "assert env.observation_space is None and env.action_space is None\n"
        "obs, info = env.reset(seed=2)\n"
        "out = env.step([0.0] * 4)\n"
        "assert len(out) == 5 and out[0].shape == (6,)\n"
        "print('ok')\n"
    )
    import sys

    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "ok"


def test_nothing_panics_on_degenerate_input():
    # Empty logs, zero horizons and zero trajectories are errors, never a crash.
    env = pgella.envs.make("sm")
    with pytest.raises(pgella.PgellaError):
        pgella.estimate("enac", np.zeros(3), np.ones(1), env.goal, [], [], [], [], 150, -1.0)
    with pytest.raises(pgella.PgellaError):
        pgella.rollout("sm", 0, np.zeros(3), np.ones(1), 0)
    with pytest.raises(pgella.PgellaError):
        pgella.envs.make("sm", horizon=0)
    with pytest.raises(pgella.PgellaError):
        pgella.Learner(0, 2, 1e-3, 1e-5)
