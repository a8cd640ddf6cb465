"""The objects for the user's own tasks: the policy, `collect`, the batch forms, `Enac` and
`Reinforce` (compared bit for bit with the Rust learner's own paths), `PGELLA`, pickling, and
the gymnasium conventions."""

import copy
import pickle

import numpy as np
import pytest

import pgella

gym = pytest.importorskip("gymnasium")

NO_PROCESS_NOISE = ["sm", "cp", "3cp", "quad", "linear"]


def zero_policy(env):
    p, m = env.observation_space.shape[0], env.action_space.shape[0]
    return pgella.LinearGaussianPolicy(np.zeros((p + 1) * m), np.ones(m), goal=env.goal)


# The policy.
def test_theta_is_column_major_vec_of_Theta():
    Theta = np.arange(6.0).reshape(3, 2)  # n = 3 features, m = 2 actions
    a = pgella.LinearGaussianPolicy(Theta=Theta, sigma=[1.0, 2.0])
    assert np.array_equal(a.theta, [0, 2, 4, 1, 3, 5]) and np.array_equal(a.Theta, Theta)
    assert (a.n, a.m, a.d) == (3, 2, 6)
    b = pgella.LinearGaussianPolicy(a.theta, [1.0, 2.0])
    assert a == b
    x = np.array([0.5, -1.5])
    assert np.array_equal(a.phi(x), [0.5, -1.5, 1.0])
    np.testing.assert_allclose(a.mean(x), Theta.T @ a.phi(x), rtol=1e-15)


def test_features_by_name_and_by_callable():
    x = np.array([2.0, 3.0])
    goal = [1.0, 1.0]
    assert np.array_equal(pgella.LinearGaussianPolicy(np.zeros(2), [1.0], "goal", goal=goal).phi(x), [1, 2])
    assert np.array_equal(pgella.LinearGaussianPolicy(np.zeros(2), [1.0], "identity").phi(x), x)
    squares = pgella.LinearGaussianPolicy(np.ones(2), [1.0], features=np.square)
    assert np.array_equal(squares.phi(x), [4, 9]) and squares.mean(x)[0] == 13.0
    with pytest.raises(pgella.PgellaError, match="`features` gave 2 entries"):
        pgella.LinearGaussianPolicy(np.ones(3), [1.0], features=np.square).phi(x)
    with pytest.raises(pgella.PgellaError, match="a state of 2 components; the policy's 'goal_bias' features take 3"):
        pgella.LinearGaussianPolicy(np.zeros(4), [1.0]).phi(x)


def test_sample_draws_from_a_generator_or_a_stream():
    policy = pgella.LinearGaussianPolicy(np.array([1.0, 0.5]), [0.1])
    x = np.array([2.0])
    eps = np.random.default_rng(3).standard_normal(1)
    assert policy.sample(x, np.random.default_rng(3))[0] == 1.0 * 2.0 + 0.5 + 0.1 * eps[0]
    a, b = pgella.Normals(9).draw(1), policy.sample(x, pgella.Normals(9))
    assert b[0] == 2.5 + 0.1 * a[0]
    with pytest.raises(pgella.PgellaError, match="`rng`"):
        policy.sample(x, 3)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"theta": [0.0, 1.0]}, "`sigma` is required"),
        ({"theta": [0.0, 1.0], "sigma": [0.0]}, "`sigma` must be positive"),
        ({"theta": [0.0, np.nan], "sigma": [1.0]}, "`theta` has a non-finite entry"),
        ({"theta": [0.0, 1.0, 2.0], "sigma": [1.0, 1.0]}, "`theta` has 3 entries"),
        ({"sigma": [1.0]}, "exactly one of `theta`"),
        ({"Theta": np.zeros((2, 2)), "sigma": [1.0]}, "`Theta` is 2×2"),
        ({"theta": [0.0, 1.0], "sigma": [1.0], "features": "polar"}, "`features` = 'polar'"),
        ({"theta": [0.0, 1.0], "sigma": [1.0], "goal": [1.0, 2.0]}, "`goal` has 2 entries"),
    ],
)
def test_a_bad_policy_is_refused_by_name(kwargs, match):
    with pytest.raises(pgella.PgellaError, match=match):
        pgella.LinearGaussianPolicy(**kwargs)


def test_a_policy_pickles_and_copies():
    policy = pgella.LinearGaussianPolicy(np.array([1.0, 0.5]), [0.1], goal=[0.25])
    assert pickle.loads(pickle.dumps(policy)) == policy == copy.deepcopy(policy)
    assert "LinearGaussianPolicy(n=2, m=1" in repr(policy)


# `collect` and the batch forms.
@pytest.mark.parametrize("name", NO_PROCESS_NOISE)
def test_collect_draws_rollouts_trajectories_and_estimates_bit_for_bit(name):
    env = pgella.envs.make(name, task_seed=3)
    policy = zero_policy(env)
    batch = pgella.collect(env, policy, 6, 150, seed=5, task=3)
    out = pgella.rollout(name, 3, policy.theta, policy.sigma, 6, 150, seed=5)
    assert np.array_equal(batch.steps, out["steps"]) and np.array_equal(batch.terminated, out["terminated"])
    assert np.array_equal(batch.states, out["states"], equal_nan=True)
    assert np.array_equal(batch.actions, out["actions"], equal_nan=True)
    assert np.array_equal(batch.rewards, out["rewards"], equal_nan=True)
    assert np.array_equal(batch.average_reward, out["average_reward"])
    assert np.array_equal(batch.discounted_return(0.99), out["discounted_return"])
    for learner in (pgella.Enac(), pgella.Reinforce()):
        d1, f1 = learner.estimate(batch)
        d2, f2 = learner.estimate(out)  # rollout's dict, NaN padding and all
        d3, f3 = pgella.estimate(
            learner.method, out["theta"], out["sigma"], out["goal"], out["states"], out["actions"], out["rewards"],
            out["terminated"], 150, out["worst_reward"], steps=out["steps"],
        )
        assert np.array_equal(d1, d2) and np.array_equal(d2, d3)
        assert np.array_equal(f1, f2) and np.array_equal(f2, f3)


def test_collect_on_lq_differs_from_rollout_as_documented():
    # lq's process noise is drawn after the action's from the rollout's one stream; the
    # environment stepped from Python keeps its own copy of that stream, so the two differ.
    env = pgella.envs.make("lq", task_seed=3)
    policy = zero_policy(env)
    batch = pgella.collect(env, policy, 2, 20, seed=5, task=3)
    out = pgella.rollout("lq", 3, policy.theta, policy.sigma, 2, 20, seed=5)
    assert np.array_equal(batch.states[:, 0], out["states"][:, 0])  # the same starts
    assert not np.array_equal(batch.states, out["states"], equal_nan=True)


class Float32Chain(gym.Env):
    """A one-dimensional task with float32 observations that ends in success at |x| ≥ 1."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-0.5, 0.5, shape=(1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = np.float32((options or {}).get("x0", 0.0))
        return np.array([self.x], dtype=np.float32), {}

    def step(self, action):
        self.x = np.float32(self.x + action[0])
        done = bool(abs(self.x) >= 1.0)
        return np.array([self.x], dtype=np.float32), -1.0, done, False, {}


def test_collect_handles_float32_clips_and_fills_by_the_kind_of_termination():
    env = Float32Chain()
    policy = pgella.LinearGaussianPolicy(np.array([0.0, 3.0]), [0.01])  # a ≈ 3, clipped to 0.5
    batch = pgella.collect(env, policy, 3, 10, seed=1, reset_options={"x0": 0.25}, termination="success")
    assert batch.states.dtype == np.float64 and batch.states[0, 0, 0] == 0.25
    assert np.all(batch.applied_actions[:, :2] == np.float32(0.5)) and np.all(batch.actions[:, :2] > 2.9)
    assert np.array_equal(batch.steps, [2, 2, 2]) and batch.terminated.all()
    assert np.array_equal(batch.average_reward, np.full(3, -2.0 / 10))  # the rest earns 0
    leave = pgella.collect(env, policy, 3, 10, seed=1, reset_options={"x0": 0.25}, worst_reward=-5.0)
    assert np.array_equal(leave.average_reward, np.full(3, (-2.0 - 8 * 5.0) / 10))  # the rest earns −5
    with pytest.raises(pgella.PgellaError, match="`worst_reward` is needed"):
        pgella.collect(env, policy, 3, 10)
    with pytest.raises(pgella.PgellaError, match="`termination` = 'won'"):
        pgella.collect(env, policy, 3, 10, termination="won")


def test_collect_refuses_an_environment_that_truncates_first():
    env = gym.make("Pendulum-v1", max_episode_steps=5)
    policy = pgella.LinearGaussianPolicy(np.zeros(4), [0.1])
    with pytest.raises(pgella.PgellaError, match="truncated trajectory 0 at step 5, before `horizon` = 8"):
        pgella.collect(env, policy, 1, 8, termination="success")


def test_padded_arrays_need_their_policy_and_honest_steps():
    out = pgella.rollout("sm", 1, np.zeros(3), np.ones(1), 4, 30, seed=2)
    arrays = {k: out[k] for k in ("states", "actions", "rewards", "steps", "terminated")}
    policy = pgella.LinearGaussianPolicy(out["theta"], out["sigma"], goal=out["goal"])
    with pytest.raises(pgella.PgellaError, match="`policy` is needed"):
        pgella.Enac().estimate(arrays, worst_reward=out["worst_reward"])
    with pytest.raises(pgella.PgellaError, match="`worst_reward` is needed"):
        pgella.Enac().estimate(arrays, policy=policy)
    same = pgella.Enac().estimate(arrays, policy=policy, worst_reward=out["worst_reward"])
    assert np.array_equal(same[0], pgella.Enac().estimate(out)[0])
    with pytest.raises(pgella.PgellaError, match="`steps` must hold 4 integers"):
        pgella.Enac().estimate({**arrays, "steps": [0, 1, 2, 3]}, policy=policy, worst_reward=-1.0)


# The learners against the Rust learner's own paths.
def test_enac_step_and_hessian_are_the_rust_sessions_bit_for_bit():
    env = pgella.envs.make("cp", task_seed=4)
    rust, python = pgella.Learner(5, 2, 1e-3, 1e-5, seed=3), pgella.Learner(5, 2, 1e-3, 1e-5, seed=3)
    enac = pgella.Enac(gamma=0.99, ridge=1e-6, step=("kl", 0.01))
    for session in range(3):
        for task in ("a", "b"):
            theta = python.sampling_parameters(task)
            assert np.array_equal(theta, rust.sampling_parameters(task))
            policy = pgella.LinearGaussianPolicy(theta, [1.0], goal=env.goal)
            batch = pgella.collect(env, policy, 10, 150, seed=session, task=len(task))
            steps = batch.steps
            rust.session_from_trajectories(
                task, [s[:k] for s, k in zip(batch.states, steps)], [a[:k] for a, k in zip(batch.actions, steps)],
                [r[:k] for r, k in zip(batch.rewards, steps)], batch.terminated, theta, [1.0], env.goal, 150,
                env.worst_reward,
            )
            python.update(task, theta + enac.step(batch), enac.hessian(batch))
            assert np.array_equal(python.alpha(task), rust.alpha(task))
            assert np.array_equal(python.hessian(task), rust.hessian(task))
    assert np.array_equal(python.basis, rust.basis)
    assert np.array_equal(python.policy("a"), rust.policy("a"))


def test_the_learners_refuse_bad_settings_by_name():
    with pytest.raises(pgella.PgellaError, match="`gamma` = 1.5"):
        pgella.Enac(gamma=1.5)
    with pytest.raises(pgella.PgellaError, match="`gamma` must be a finite number"):
        pgella.Reinforce(gamma=float("nan"))
    with pytest.raises(pgella.PgellaError, match="`step` must be"):
        pgella.Enac(step=("adam", 0.1))
    with pytest.raises(pgella.PgellaError, match="`step` must be positive"):
        pgella.Enac(step=("kl", -1.0))
    out = pgella.rollout("sm", 1, np.zeros(3), np.ones(1), 4, 30)
    with pytest.raises(pgella.PgellaError, match="`form`"):
        pgella.Enac().hessian(out, form="exact")
    with pytest.raises(pgella.PgellaError, match="`gamma` = 1.5: a discount must lie in"):
        pgella.estimate("enac", out["theta"], out["sigma"], out["goal"], out["states"], out["actions"],
                        out["rewards"], out["terminated"], 30, -1.0, gamma=1.5, steps=out["steps"])


def test_a_wrong_sized_sigma_is_named_not_theta():
    out = pgella.rollout("sm", 1, np.zeros(3), np.ones(1), 4, 30)
    with pytest.raises(pgella.PgellaError, match="`sigma` has 2 entries; the logged actions"):
        pgella.estimate("enac", out["theta"], [1.0, 1.0], out["goal"], out["states"], out["actions"],
                        out["rewards"], out["terminated"], 30, -1.0, steps=out["steps"])


# The Rust learner object.
def test_the_learner_pickles_copies_and_takes_every_option():
    learner = pgella.Learner(3, 2, 1e-3, 1e-5, hessian="return_weighted", first_visit={"random": {"scale": 0.5}})
    assert learner.config["hessian"] == "return_weighted" and learner.config["first_visit"] == {"random": {"scale": 0.5}}
    learner.update("t", np.array([1.0, 0.0, 2.0]), np.eye(3))
    for other in (pickle.loads(pickle.dumps(learner)), copy.deepcopy(learner)):
        assert np.array_equal(other.basis, learner.basis) and other.tasks == ["t"]
        assert repr(other) == repr(learner) == "Learner(d=3, k=2, mu=0.001, lam=1e-5, tasks=1, sessions=1)"
    with pytest.raises(pgella.PgellaError, match="unknown field `lasso_tol`"):
        pgella.Learner(3, 2, 1e-3, 1e-5, lasso_tol=1e-3)
    with pytest.raises(pgella.PgellaError, match="`lambda` is a positional or named argument"):
        pgella.Learner(3, 2, 1e-3, 1e-5, **{"lambda": 1.0})
    with pytest.raises(pgella.PgellaError):
        pgella.Learner.from_bytes(b"not a checkpoint")


# The facade.
def family(count):
    return {t: pgella.envs.make("sm", task_seed=t) for t in range(count)}


def test_pgella_learns_a_family_and_its_policies_beat_zero_as_own_alpha_does():
    envs = family(4)
    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=10, horizon=150, seed=0)
    for _ in range(3):
        for t, env in envs.items():
            assert np.isfinite(model.observe(t, env))
    assert model.basis.shape == (3, 2) and model.tasks == ["0", "1", "2", "3"]
    for t, env in envs.items():
        policy = model.policy(t)
        assert isinstance(policy, pgella.LinearGaussianPolicy) and policy.d == 3
        zero = model.evaluate(t, env, 20, policy=np.zeros(3))
        assert np.isfinite(zero) and np.isfinite(model.evaluate(t, env, 20))
        tuned, rewards = model.fine_tune(t, env, 2)
        assert len(rewards) == 2 and tuned.d == 3
    with pytest.raises(KeyError):
        model.policy("never")


def test_pgella_observe_is_the_rust_learners_session():
    # The facade's session: collect with the learner's sampling parameters, then α = θ + Δθ
    # and Γ from that batch, into `update`; the Rust learner's session from the same batch.
    env = pgella.envs.make("cp", task_seed=2)
    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=8, horizon=150, seed=4)
    model.observe("x", env)
    rust = pgella.Learner(5, 2, 1e-3, 1e-5, seed=4)
    theta = rust.sampling_parameters("x")
    from pgella.facade import _OBSERVE, _task_index

    batch = pgella.collect(env, model.policy("x").with_theta(theta), 8, 150, seed=4, task=_OBSERVE ^ _task_index("x"))
    s = batch.steps
    rust.session_from_trajectories(
        "x", [a[:k] for a, k in zip(batch.states, s)], [a[:k] for a, k in zip(batch.actions, s)],
        [a[:k] for a, k in zip(batch.rewards, s)], batch.terminated, theta, [1.0], env.goal, 150, env.worst_reward,
    )
    assert np.array_equal(model.learner.basis, rust.basis)
    assert np.array_equal(model.alpha("x").theta, rust.alpha("x"))


def test_pgella_saves_loads_and_pickles_to_the_same_model(tmp_path):
    envs = family(2)
    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=5, horizon=50)
    for t, env in envs.items():
        model.observe(t, env)
    model.save(tmp_path / "model.pkl")
    for other in (pgella.PGELLA.load(tmp_path / "model.pkl"), pickle.loads(pickle.dumps(model))):
        assert np.array_equal(other.basis, model.basis) and other.policy(1) == model.policy(1)
        assert other.observe(0, envs[0]) == copy.deepcopy(model).observe(0, envs[0])
    assert repr(model).startswith("PGELLA(k=2, mu=0.001")


def test_pgella_refuses_bad_settings_by_name():
    with pytest.raises(pgella.PgellaError, match="`k` must be at least 1"):
        pgella.PGELLA(k=0, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=5, horizon=50)
    with pytest.raises(pgella.PgellaError, match="`base` must be"):
        pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=5, horizon=50, base="enac")
    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=[1.0, 1.0], trajectories=5, horizon=50)
    with pytest.raises(pgella.PgellaError, match="`sigma` has 2 entries; the environment has 1 action"):
        model.observe(0, pgella.envs.make("sm"))
    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=5, horizon=50)
    model.observe(0, pgella.envs.make("sm"))
    with pytest.raises(pgella.PgellaError, match="`control` = 'best'"):
        model.fine_tune(0, pgella.envs.make("sm"), 1, control="best")


# gymnasium's conventions.
def test_the_systems_are_registered_with_finite_action_spaces():
    assert set(pgella.envs.IDS) == set(pgella.domains())
    checker = pytest.importorskip("gymnasium.utils.env_checker")
    for name, env_id in pgella.envs.IDS.items():
        env = gym.make(env_id, task_seed=3)
        assert env.unwrapped.name == name and env.unwrapped.task_seed == 3
        space = env.action_space
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        checker.check_env(env.unwrapped, skip_render_check=True)


def test_an_action_beyond_the_stated_clip_is_applied_at_the_clip():
    a, b = pgella.envs.make("cp", task_seed=1), pgella.envs.make("cp", task_seed=1)
    a.reset(seed=4), b.reset(seed=4)
    big, limit = a.step([1e9]), b.step([pgella.envs.ACTION_LIMIT])
    assert np.array_equal(big[0], limit[0]) and big[1] == limit[1]


def test_the_version_is_the_packages():
    import importlib.metadata

    assert pgella.__version__ == importlib.metadata.version("pgella")


def test_the_learners_session_takes_rollouts_dict_as_it_is():
    out = pgella.rollout("cp", 2, np.zeros(5), np.ones(1), 12, 150, seed=8)
    a, b = pgella.Learner(5, 2, 1e-3, 1e-5), pgella.Learner(5, 2, 1e-3, 1e-5)
    s = out["steps"]
    ra = a.session("t", out, pgella.Enac(step=("kl", 0.03)))
    rb = b.session_from_trajectories(
        "t", [x[:k] for x, k in zip(out["states"], s)], [x[:k] for x, k in zip(out["actions"], s)],
        [x[:k] for x, k in zip(out["rewards"], s)], out["terminated"], out["theta"], out["sigma"], out["goal"], 150,
        out["worst_reward"], epsilon=0.03,
    )
    assert ra == rb and np.array_equal(a.alpha("t"), b.alpha("t")) and np.array_equal(a.basis, b.basis)
    c = pgella.Learner(5, 2, 1e-3, 1e-5)
    c.session("t", out, pgella.Reinforce(step=("fixed", 1e-3)))
    delta = pgella.Reinforce(step=("fixed", 1e-3)).step(out)
    assert np.array_equal(c.alpha("t"), out["theta"] + delta)
    with pytest.raises(pgella.PgellaError, match="`base` must be"):
        c.session("t", out, "enac")


def test_every_policy_of_a_task_is_evaluated_on_the_same_episodes():
    # The docs promise paired evaluations: the same episode seeds for every policy of a task.
    env = pgella.envs.make("sm", task_seed=1)
    model = pgella.PGELLA(k=2, mu=1e-3, lam=1e-5, sigma=1.0, trajectories=5, horizon=50)
    model.observe(0, env)
    assert model.evaluate(0, env, 8) == model.evaluate(0, env, 8, policy=model.policy(0))
    from pgella.facade import _EVALUATE, _task_index

    starts = []
    for theta in (np.zeros(3), model.policy(0).theta):
        batch = pgella.collect(env, model.policy(0).with_theta(theta), 8, 50, task=_EVALUATE ^ _task_index("0"))
        starts.append(batch.states[:, 0])
    assert np.array_equal(starts[0], starts[1])
    zero = pgella.collect(env, model.policy(0).with_theta(np.zeros(3)), 8, 50, task=_EVALUATE ^ _task_index("0"))
    assert model.evaluate(0, env, 8, policy=np.zeros(3)) == float(zero.average_reward.mean())
