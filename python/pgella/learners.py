"""The base learners as objects: ``Enac`` and ``Reinforce``, each with its discount and step
rule. Every number comes from the Rust crate ``policy-gradient`` (its estimators, its step
rules and PG-ELLA's Hessian), so these are the learners ``cargo xtask`` runs."""

from . import _core
from ._check import discount, fail, positive, real
from .batch import _logged, as_batch


def _step_rule(step):
    if not (isinstance(step, tuple) and len(step) == 2 and step[0] in ("kl", "fixed")):
        raise fail(f"`step` must be ('kl', ε) or ('fixed', η), got {step!r}")
    return step[0], positive("step", step[1])


class _Estimator:
    method = ""

    def __init__(self, gamma, step, ridge):
        self.gamma = discount("gamma", gamma)
        self.step_rule = _step_rule(step)
        self.ridge = real("ridge", ridge)
        if self.ridge < 0:
            raise fail(f"`ridge` must be non-negative, got {ridge!r}")

    def estimate(self, batch, policy=None, worst_reward=None, termination="leave"):
        """``(direction, fisher)`` from a batch (a ``pgella.Batch``, ``rollout``'s dict, or
        padded arrays with ``steps``; see ``pgella.as_batch``)."""
        b = as_batch(batch, policy, worst_reward, termination)
        return _core.logged_estimate(_logged(b), self.method, self.gamma, self.ridge)

    def direction(self, batch, **kwargs):
        """The estimate's direction (eNAC's natural gradient, REINFORCE's vanilla one)."""
        return self.estimate(batch, **kwargs)[0]

    def step(self, batch, **kwargs):
        """``Δθ``: the step rule applied to the estimate (``θ + Δθ`` is the next policy)."""
        direction, fisher = self.estimate(batch, **kwargs)
        return _core.step_delta(self.step_rule[0], self.step_rule[1], direction, fisher)

    def hessian(self, batch, form="fisher", ridge=1e-6, **kwargs):
        """PG-ELLA's ``Γ`` of the batch's policy (``"fisher"``, or ``"return_weighted"`` while
        every average reward is non-positive), plus ``ridge · I``: what ``Learner.update``
        takes with ``α = θ + step(batch)``."""
        return _core.logged_hessian(_logged(as_batch(batch, **kwargs)), form, ridge)

    def __eq__(self, other):
        return type(self) is type(other) and self.__dict__ == other.__dict__

    __hash__ = None


class Enac(_Estimator):
    """Episodic natural actor-critic (Peters and Schaal 2008): the natural gradient by a
    regression of returns on score sums with ridge ``ridge``; the KL-bounded step by default."""

    method = "enac"

    def __init__(self, gamma=0.99, ridge=1e-6, step=("kl", 0.01)):
        super().__init__(gamma, step, ridge)

    def __repr__(self):
        return f"Enac(gamma={self.gamma}, ridge={self.ridge}, step={self.step_rule})"


class Reinforce(_Estimator):
    """REINFORCE (Williams 1992) with the per-component optimal baseline."""

    method = "reinforce"

    def __init__(self, gamma=0.99, step=("kl", 0.01)):
        super().__init__(gamma, step, 0.0)

    def __repr__(self):
        return f"Reinforce(gamma={self.gamma}, step={self.step_rule})"
