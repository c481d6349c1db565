"""The optimiser interface the job runner drives: ask/tell/state, as pycma's `CMAEvolutionStrategy`.

Both optimisers, the single-step PPO (`optim.ppo.PPO`) and CMA-ES (`optim.cmaes.CMAES`), propose feasible designs
through the same feasible-set mapping and implement `Optimizer`. A job's phase names its optimiser (`"ppo"` or
`"cmaes"`) and how it starts (`"fresh"`, `"transfer"`: the PPO actor's weights copied from the previous phase's PPO,
`"warm"`: CMA-ES started at the previous phase's latent mean); `start_optimizer` and `restore_optimizer` build it.
"""
from __future__ import annotations

from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

OPTIMIZERS = ("ppo", "cmaes")
STARTS = ("fresh", "transfer", "warm")


@runtime_checkable
class Optimizer(Protocol):
    iteration: int  # tell() calls so far

    def ask(self) -> np.ndarray:
        """The next batch of candidate designs, shape (population, m), all feasible."""

    def tell(self, candidates: Any, rewards: Sequence[Any]) -> dict[str, Any]:
        """Learn from the rewards of the last ask()'s candidates (None or non-finite: a failed evaluation); return
        the update's statistics (`reward/*`, `policy/spread`, `policy/alpha`, `policy/mean`, ...)."""

    def spread(self) -> float:
        """The current design-space spread of the search distribution."""

    def alpha(self) -> float:
        """The variance ratio of Eq. 19: current spread over the largest so far."""

    @property
    def spread_history(self) -> list[float]: ...

    def mean_design(self) -> np.ndarray: ...

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly, as JSON data."""

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def start_optimizer(kind: str, feasible: Any, population: int, seed: int, start: str = "fresh",
                    previous: Optimizer | None = None, centre: Sequence[float] | None = None) -> Optimizer:
    """A new optimiser of `kind` for a phase; `start` says how it takes over from the previous phase's optimiser; a
    fresh one searches around `centre` (a feasible design) when it is given, else around the set's middle."""
    if kind not in OPTIMIZERS:
        raise ValueError(f"optimiser {kind!r}: must be one of {', '.join(OPTIMIZERS)}")
    if start != "fresh" and previous is None:
        raise ValueError(f"start {start!r} needs the previous phase's optimiser")
    if kind == "ppo":  # each optimiser's library is imported only when it is used (pycma pulls in scipy.stats)
        from swimopt.optim.ppo import PPO, PPOConfig

        opt = PPO(feasible, PPOConfig(population=population), seed=seed)
        if centre is not None and start == "fresh":
            opt.centre_on(centre)
        if start == "transfer":
            if not isinstance(previous, PPO):
                raise ValueError("a transfer start copies a PPO actor: the previous phase must run PPO")
            opt.load_actor_state(previous.actor_state())
        return opt
    from swimopt.optim.cmaes import CMAES

    if start == "warm":
        if not isinstance(previous, CMAES):
            raise ValueError("a warm start continues from a CMA-ES mean: the previous phase must run CMA-ES")
        return CMAES(feasible, population, seed=seed, x0=previous.latent_mean(), sigma0=0.3)
    x0 = None if centre is None else feasible.latent_of(centre, field="start_design")
    return CMAES(feasible, population, seed=seed, x0=x0)


def restore_optimizer(kind: str, feasible: Any, population: int, state: dict[str, Any]) -> Optimizer:
    """The optimiser of `kind` in the state a checkpoint stored (`Optimizer.state_dict()`)."""
    if kind == "ppo":
        from swimopt.optim.ppo import PPO, PPOConfig

        opt: Optimizer = PPO(feasible, PPOConfig(population=population))
    else:
        from swimopt.optim.cmaes import CMAES

        opt = CMAES(feasible, population)
    opt.load_state_dict(state)
    return opt
