"""``pgella.PGELLA``: lifelong learning over the user's own family of gymnasium tasks, in the
manner of scikit-learn (settings in the constructor, state after ``observe``)."""

import pickle
import sys
import zlib

import numpy as np

from . import _core
from ._check import array, count, fail, positive
from .batch import collect
from .learners import Enac, _Estimator
from .policy import LinearGaussianPolicy

# The streams of a task's sessions, fine-tuning and evaluation are kept apart by these tags
# (ASCII "observe", "finetune", "evaluate").
_OBSERVE, _FINE_TUNE, _EVALUATE = 0x6F62_7365_7276_65, 0x6669_6E65_7475_6E65, 0x6576_616C_7561_7465


def _task_index(key: str) -> int:
    return zlib.crc32(key.encode())


def _bar(iterable, total, description, progress):
    """``iterable`` under a tqdm bar where tqdm is installed and ``progress`` asks for one
    (``None``: when standard error is a terminal)."""
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return iterable
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return iterable
    return tqdm(iterable, total=total, desc=description, leave=False)


class PGELLA:
    """PG-ELLA (Bou Ammar et al., ICML 2014) over tasks the caller names and environments the
    caller makes.

    ``k``, ``mu``, ``lam``: the basis's columns, the coefficients' sparsity and the basis's
    ridge. ``sigma``: the exploration (one per action, or one for all). Each session collects
    ``trajectories`` episodes of ``horizon`` steps. ``base``: the base learner (``pgella.Enac()``
    by default), whose step from the session's batch gives ``α(t)`` and whose batch gives
    ``Γ(t)`` (``hessian`` form, ``hessian_ridge``). ``features``: as
    ``pgella.LinearGaussianPolicy``'s (``[x − g, 1]`` with ``goal``, zeros by default).
    ``termination`` and ``worst_reward``: as ``pgella.collect``'s. Other keywords are the
    Rust learner's options (``pgella.Learner``), e.g. ``first_visit={"random": {"scale": 0.1}}``.
    """

    def __init__(
        self,
        k,
        mu,
        lam,
        sigma,
        trajectories,
        horizon,
        base=None,
        features=None,
        goal=None,
        seed=0,
        termination="leave",
        worst_reward=None,
        hessian="fisher",
        hessian_ridge=1e-6,
        progress=None,
        **options,
    ):
        self.k, self.mu, self.lam = count("k", k, least=1), positive("mu", mu), positive("lam", lam)
        self.sigma = array("sigma", np.atleast_1d(sigma), ndim=1)
        self.trajectories = count("trajectories", trajectories, least=1)
        self.horizon = count("horizon", horizon, least=1)
        self.base = Enac() if base is None else base
        if not isinstance(self.base, _Estimator):
            raise fail(f"`base` must be a pgella.Enac or pgella.Reinforce, got {base!r}")
        self.features, self.goal = features, goal
        self.seed = count("seed", seed)
        self.termination, self.worst_reward = termination, worst_reward
        if hessian not in ("fisher", "return_weighted"):
            raise fail(f"`hessian` = {hessian!r}: expected 'fisher' or 'return_weighted'")
        self.hessian, self.hessian_ridge = hessian, hessian_ridge
        self.progress, self.options = progress, options
        self.learner = None  # made at the first session, when `d` is known
        self._template = None

    # The policy every task shares the form of.
    def _policy_for(self, env, theta=None) -> LinearGaussianPolicy:
        if self._template is None:
            obs, _ = env.reset(seed=self.seed)
            p = np.asarray(obs).size
            space = getattr(env, "action_space", None)
            m = int(np.prod(space.shape)) if getattr(space, "shape", None) else self.sigma.size
            sigma = np.broadcast_to(self.sigma, (m,)).copy() if self.sigma.size == 1 else self.sigma
            if sigma.size != m:
                raise fail(f"`sigma` has {self.sigma.size} entries; the environment has {m} actions")
            features = "goal_bias" if self.features is None else self.features
            n = {"goal_bias": p + 1, "goal": p, "identity": p}.get(features) if isinstance(features, str) else None
            if n is None:  # a callable: its size on the first observation
                n = np.asarray(features(np.asarray(obs, dtype=np.float64).reshape(-1))).size
            self._template = LinearGaussianPolicy(np.zeros(n * m), sigma, features, goal=self.goal)
            self.learner = _core.Learner(
                self._template.d, self.k, self.mu, self.lam, seed=self.seed, hessian_ridge=self.hessian_ridge,
                hessian=self.hessian, **self.options,
            )
        return self._template if theta is None else self._template.with_theta(theta)

    def _collect(self, env, policy, trajectories, tag, task, iteration, reset_options):
        return collect(
            env, policy, trajectories, self.horizon, seed=self.seed, reset_options=reset_options,
            termination=self.termination, worst_reward=self.worst_reward,
            task=(tag ^ _task_index(task)) & 0xFFFF_FFFF_FFFF_FFFF, iteration=iteration,
        )

    def _known(self, task):
        if self.learner is None or task not in self.learner.tasks:
            raise KeyError(f"task `{task}` was never observed")

    # Learning.
    def observe(self, task, env, reset_options=None) -> float:
        """One learning session of ``task`` (any key; ``str(task)`` names it) on ``env``:
        collect a batch with the task's sampling parameters (``α(t)`` on a revisit, random on a
        first visit), take ``α(t) = θ + base.step(batch)`` and ``Γ(t)`` from the same batch,
        and update the basis (paper Algorithm 1). Returns the batch's mean average reward."""
        task = str(task)
        template = self._policy_for(env)
        theta = self.learner.sampling_parameters(task)
        sessions = self.learner.sessions(task)
        batch = self._collect(env, template.with_theta(theta), self.trajectories, _OBSERVE, task, sessions, reset_options)
        return self.learner.session(task, batch, self.base)

    def policy(self, task) -> LinearGaussianPolicy:
        """The task's policy ``θ(t) = L s(t)``; ``KeyError`` for a task never observed."""
        task = str(task)
        self._known(task)
        return self._template.with_theta(self.learner.policy(task))

    def alpha(self, task) -> LinearGaussianPolicy:
        """The task's own single-task policy ``α(t)`` (the control PG-ELLA's is compared with)."""
        task = str(task)
        self._known(task)
        return self._template.with_theta(self.learner.alpha(task))

    def fine_tune(self, task, env, iterations, control="basis", reset_options=None):
        """``iterations`` steps of the base learner from the task's ``L s(t)`` (``control=
        "basis"``), its own ``α(t)`` (``"own_alpha"``) or θ = 0 (``"zero"``: the base learner
        alone), each on a fresh batch; every start sees the same batches' seeds. Returns
        ``(policy, rewards)``: the last policy and each batch's mean average reward."""
        task = str(task)
        starts = {"basis": self.policy, "own_alpha": self.alpha, "zero": lambda t: self.policy(t).with_theta(np.zeros(self._template.d))}
        if control not in starts:
            raise fail(f"`control` = {control!r}: expected one of {tuple(starts)}")
        policy = starts[control](task)
        iterations = count("iterations", iterations)
        rewards = []
        for i in _bar(range(iterations), iterations, f"fine-tune {task}", self.progress):
            batch = self._collect(env, policy, self.trajectories, _FINE_TUNE, task, i, reset_options)
            rewards.append(float(batch.average_reward.mean()))
            policy = policy.with_theta(policy.theta + self.base.step(batch))
        return policy, rewards

    def evaluate(self, task, env, episodes=100, policy=None, reset_options=None) -> float:
        """The mean average reward (the paper's measure) of ``episodes`` episodes of the task's
        policy ``L s(t)``, or of ``policy`` (a ``LinearGaussianPolicy``, or its ``theta``:
        ``numpy.zeros(d)`` for the θ = 0 baseline). Every policy of a task is measured on the
        same episodes' seeds, so two evaluations are paired."""
        task = str(task)
        if policy is None:
            policy = self.policy(task)
        elif not isinstance(policy, LinearGaussianPolicy):
            policy = self._policy_for(env, array("policy", policy, ndim=1))
        episodes = count("episodes", episodes, least=1)
        batch = self._collect(env, policy, episodes, _EVALUATE, task, 0, reset_options)
        return float(batch.average_reward.mean())

    # State.
    @property
    def basis(self) -> np.ndarray:
        """``L`` (``d × k``)."""
        if self.learner is None:
            raise fail("the basis exists after the first `observe`")
        return self.learner.basis

    @property
    def tasks(self) -> list:
        """The observed tasks' keys."""
        return [] if self.learner is None else self.learner.tasks

    def save(self, path) -> None:
        """Writes the whole model with ``pickle`` (the learner inside as its checksummed
        checkpoint). Load only files you trust, as with any pickle."""
        import os
        import tempfile

        path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(path))
        with tempfile.NamedTemporaryFile(dir=folder, delete=False) as f:
            pickle.dump(self, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(f.name, path)

    @staticmethod
    def load(path) -> "PGELLA":
        """The model ``save`` wrote."""
        with open(path, "rb") as f:
            model = pickle.load(f)
        if not isinstance(model, PGELLA):
            raise fail(f"{path} does not hold a pgella.PGELLA")
        return model

    def __repr__(self) -> str:
        return (
            f"PGELLA(k={self.k}, mu={self.mu}, lam={self.lam}, sigma={self.sigma.tolist()}, "
            f"trajectories={self.trajectories}, horizon={self.horizon}, base={self.base!r}, tasks={len(self.tasks)})"
        )
