"""What a job is: its spec (study, strategy, budgets, where evaluations run) and the phases the strategy runs.

Strategies (paper Sec. II.D.2, Fig. 3, appendix C):
- `source`: single-step PPO on the potential-flow surrogate only;
- `target`: single-step PPO on the fluid solver (a grid preset) from a random policy;
- `ctl`: controlled transfer learning: PPO on the surrogate until the variance ratio alpha (Eq. 19) falls below
  alpha_c, then the actor's weights are copied to a fresh PPO that is fine-tuned on the fluid solver;
- `cmaes`: CMA-ES on the fluid solver (same feasible-set mapping); `cmaes-warm`: CMA-ES on the surrogate first,
  then on the fluid solver starting from the surrogate optimum;
- `chain`: controlled transfer over three fidelities: the surrogate until alpha < alpha_c, then a cheaper fluid grid
  (`middle_grid`, e.g. `coarse`) until alpha < alpha_c again (alpha measured from the transferred policy's own
  spread), then the target grid, each time copying the actor. The middle phase spends fluid evaluations where they
  are cheap, so that fewer are needed on the target grid.

A target phase runs its budget of updates, or, with `target_patience`, ends once its best objective has not risen
by more than `target_min_gain` (relative) over that many updates (`plateaued`). With `start_design` the first phase
searches around that design instead of the feasible set's middle (`target`: refine a known design in the fluid).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping, Sequence

import numpy as np

from swimopt.optim.backends import BACKENDS
from swimopt.optim.environments import fidelities, fidelity_options
from swimopt.optim.study import StudyConfig
from swimopt.solver.errors import ConfigError, check_int, check_number, check_known_keys
from swimopt.solver.periodic import PeriodicStop

STRATEGIES = ("source", "target", "ctl", "chain", "cmaes", "cmaes-warm")
SOURCE_FIDELITY = "surrogate"
JOB_STATUSES = ("running", "finished", "failed", "cancelled", "interrupted")


@dataclass(frozen=True)
class JobSpec:
    study: StudyConfig
    strategy: str = "source"
    target_grid: str = "coarse"  # the target fidelity (an LBM grid preset)
    alpha_c: float = 0.3  # CTL: stop the source task once alpha < alpha_c (Eq. 19)
    population: int | None = None  # None: the study's parallel_envs
    seed: int = 0
    updates: int = 200  # budget of updates on the source task
    target_updates: int = 60  # budget of updates on the target task
    middle_grid: str = "coarse"  # chain: the fluid grid between the surrogate and the target grid
    middle_updates: int = 30  # chain: budget of updates on the middle grid
    target_patience: int | None = None  # the target phase ends once its best has not risen in this many updates
    target_min_gain: float = 1e-3  # ... by more than this fraction (None patience: the phase runs its budget)
    start_design: tuple[float, ...] | None = None  # the first phase searches around it (None: the set's middle)
    spread_tol: float = 1e-3  # a phase ends early once the policy's design-space spread is below this
    backend: str = "local"
    address: str | None = None
    workers: int | None = None
    eval_timeout_s: float | None = None
    name: str | None = None
    record_frames: bool = True  # fluid phases: keep the flow frames of each update's best evaluation
    until_periodic: dict | None = None  # fluid evaluations stop once periodic: {tol, periods, min_cycles} (None: never)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ConfigError("strategy", self.strategy, f"must be one of {', '.join(STRATEGIES)}")
        if self.strategy != "source" and self.target_grid not in fidelities():
            raise ConfigError("target_grid", self.target_grid, f"must be one of {', '.join(fidelities())}")
        if self.strategy == "chain":
            if self.middle_grid not in fidelities():
                raise ConfigError("middle_grid", self.middle_grid, f"must be one of {', '.join(fidelities())}")
            if self.middle_grid == self.target_grid != SOURCE_FIDELITY:
                raise ConfigError("middle_grid", self.middle_grid, "must differ from target_grid (the chain's last "
                                  "grid); choose a cheaper grid, e.g. coarse before default")
        check_number("alpha_c", self.alpha_c, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        if self.population is not None:
            check_int("population", self.population, lo=2, hi=1024)
        check_int("seed", self.seed, lo=0, hi=2**63 - 1)
        check_int("updates", self.updates, lo=1, hi=100000)
        check_int("target_updates", self.target_updates, lo=1, hi=100000)
        check_int("middle_updates", self.middle_updates, lo=1, hi=100000)
        if self.target_patience is not None:
            check_int("target_patience", self.target_patience, lo=1, hi=100000)
        check_number("target_min_gain", self.target_min_gain, lo=0.0, hi=1.0)
        check_number("spread_tol", self.spread_tol, lo=0.0)
        if self.backend not in BACKENDS:
            raise ConfigError("backend", self.backend, f"must be one of {', '.join(BACKENDS)}")
        if self.workers is not None:
            check_int("workers", self.workers, lo=1, hi=4096)
        if self.eval_timeout_s is not None:
            check_number("eval_timeout_s", self.eval_timeout_s, lo=0.0, lo_open=True)
        if self.start_design is not None:
            object.__setattr__(self, "start_design", self._checked_start(self.start_design))
        stop = PeriodicStop.parse(self.until_periodic)  # a tolerance or a partial object: stored in full
        object.__setattr__(self, "until_periodic", None if stop is None else stop.to_dict())

    def _checked_start(self, design: Any) -> tuple[float, ...]:
        names = self.study.names
        if isinstance(design, (str, bytes)) or not isinstance(design, Sequence) or len(design) != len(names):
            raise ConfigError("start_design", design, f"must list {len(names)} values ({', '.join(names)})")
        values = tuple(check_number(f"start_design.{n}", v) for n, v in zip(names, design))
        feasible = self.study.feasible_set()
        if not bool(feasible.contains(np.array(values))):
            rows = ", ".join(self.study.constraints) or "the parameters' bounds"
            raise ConfigError("start_design", dict(zip(names, values)), f"must lie in the study's feasible set ({rows}"
                              f"; bounds {', '.join(f'{p[0]} in [{p[1]}, {p[2]}]' for p in self.study.parameters)})")
        return values

    @property
    def population_size(self) -> int:
        return self.population if self.population is not None else self.study.parallel_envs

    def phases(self) -> list["Phase"]:
        """The sequence of (task, optimiser) phases this strategy runs."""
        src = Phase("source", SOURCE_FIDELITY, "ppo", self.updates)
        plateau = {"patience": self.target_patience, "min_gain": self.target_min_gain}

        def target(optimizer: str, start: str = "fresh") -> Phase:
            return Phase("target", self.target_grid, optimizer, self.target_updates, start=start, **plateau)

        return {
            "source": [src],
            "target": [target("ppo")],
            "ctl": [Phase("source", SOURCE_FIDELITY, "ppo", self.updates, stop_alpha=self.alpha_c),
                    target("ppo", "transfer")],
            "chain": [Phase("source", SOURCE_FIDELITY, "ppo", self.updates, stop_alpha=self.alpha_c),
                      Phase("middle", self.middle_grid, "ppo", self.middle_updates, stop_alpha=self.alpha_c,
                            start="transfer"),
                      target("ppo", "transfer")],
            "cmaes": [target("cmaes")],
            "cmaes-warm": [Phase("source", SOURCE_FIDELITY, "cmaes", self.updates), target("cmaes", "warm")],
        }[self.strategy]

    def evaluation_options(self, fidelity: str) -> dict[str, Any]:
        """The options of this job's evaluations on `fidelity`: the fidelity's (`fidelity_options`) and, for fluid
        evaluations, the early stop. With the case they define an evaluation's result and are part of its key in
        the store, so a run stopped when periodic is a different evaluation from a full-length one."""
        options = fidelity_options(fidelity)
        if fidelity != SOURCE_FIDELITY and self.until_periodic is not None:
            options["until_periodic"] = self.until_periodic
        return options

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["study"] = self.study.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "JobSpec":
        check_known_keys("", data, {f.name for f in fields(cls)}, "job")
        if "study" not in data:
            raise ConfigError("study", None, "is required")
        return cls(**{**data, "study": StudyConfig.from_dict(data["study"])})


# where and how fast a job's evaluations run: no result depends on them
EXECUTION_FIELDS = ("backend", "address", "workers", "eval_timeout_s")


def plan_changes(old: JobSpec, new: JobSpec) -> list[str]:
    """The fields in which two specs differ in what they compute (`EXECUTION_FIELDS` aside)."""
    a, b = old.to_dict(), new.to_dict()
    return [name for name in a if name not in EXECUTION_FIELDS and a[name] != b[name]]


@dataclass(frozen=True)
class Phase:
    task: str  # "source", "middle" (chain) or "target"
    fidelity: str
    optimizer: str  # "ppo" or "cmaes" (optim.optimizer.OPTIMIZERS)
    budget: int
    stop_alpha: float | None = None  # CTL switch
    start: str = "fresh"  # "fresh", "transfer" (copy the actor), "warm" (CMA-ES from the previous mean)
    patience: int | None = None  # the phase ends once its best has not risen by more than min_gain in this many updates
    min_gain: float = 0.0

    def plateaued(self, bests: Sequence[float | None]) -> bool:
        """Whether the phase's best objective after each of its updates so far, `bests`, has stopped rising: it
        gained at most `min_gain` of its value over the last `patience` updates. Never without a patience, nor
        while no update has a best (every evaluation failed: that is not convergence)."""
        if self.patience is None or len(bests) <= self.patience:
            return False
        now, then = bests[-1], bests[-1 - self.patience]
        if now is None or then is None:
            return False
        return now - then <= self.min_gain * abs(then)
