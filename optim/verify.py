"""Verifying a job's optimum before it is shipped: the same design on a finer grid, its periodicity, and whether it
is a local optimum of the grid it was found on.

- **finer grid**: the best target-task design re-evaluated on `grid` (the studies: `paper`) with the job's case
  (30 periods from rest);
- **periodic**: the relative change of the objective over the last period (`solver.metrics.last_period_change`) at
  both grids, against `periodic_tol` (None where a record has no periods: the surrogate);
- **local optimum**: each free parameter stepped by +-`step` of its extent in the feasible set (steps that leave the
  feasible set are skipped: the optimum lies on that bound) and evaluated on the job's target grid; the design is a
  local optimum when no step improves the objective of the design itself evaluated there by the same solver (the
  `centre`: the search's own result when the solver is unchanged, served by the store; re-evaluated when the solver
  changed since the search, so that neighbours and centre are compared on one footing).

Every evaluation goes through the job's workspace store, so an interrupted verification resumes where it stopped
and a repeated one computes nothing.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from swimopt.optim.backends import EnvSpec, make_backend
from swimopt.optim.jobs.directory import best_evaluation, read_history, read_job_spec, workspace_of
from swimopt.optim.jobs.runner import evaluate_designs
from swimopt.optim.jobs.spec import JobSpec
from swimopt.optim.store import Store
from swimopt.solver.errors import ConfigError, check_number
from swimopt.solver.metrics import STATUS_OK, last_period_change

VERIFICATION_FILE = "verification.json"


def neighbours(spec: JobSpec, design: np.ndarray, step: float) -> tuple[list[dict], list[dict]]:
    """(feasible steps, skipped steps) of each free parameter by +-step x its extent in the feasible set."""
    feasible = spec.study.feasible_set()
    kept, skipped = [], []
    for j, name in enumerate(spec.study.names):
        for sign in (1.0, -1.0):
            x = np.array(design, dtype=float)
            x[j] += sign * step * feasible.extent[j]
            entry = {"parameter": name, "step": float(sign * step * feasible.extent[j]), "design": [float(v) for v in x]}
            (kept if bool(feasible.contains(x)) else skipped).append(entry)
    return kept, skipped


def verify_job(job_dir: str | Path, grid: str = "paper", step: float = 0.05, periodic_tol: float = 0.01,
               workers: int | None = None) -> dict[str, Any]:
    """Verify the best target-task evaluation of the job in `job_dir`; the verification is also written to
    `job_dir/verification.json`."""
    check_number("step", step, lo=0.0, hi=0.5, lo_open=True)
    check_number("periodic_tol", periodic_tol, lo=0.0, lo_open=True)
    spec = read_job_spec(job_dir)
    events = [e for e in read_history(job_dir) if e["type"] == "evaluation"]
    best = best_evaluation(events, job_dir)
    search_grid = best["fidelity"]
    if grid == search_grid:
        raise ConfigError("grid", grid, f"must differ from the grid the optimum was found on ({search_grid})")
    objective = spec.study.objective
    workspace, _ = workspace_of(job_dir)
    store = Store(workspace)
    try:
        fine = _evaluate(store, spec, grid, [best["design"]], workers)[0]
        kept, skipped = neighbours(spec, np.array(best["design"]), step)
        centre, *around = _evaluate(store, spec, search_grid, [best["design"]] + [n["design"] for n in kept], workers)
    finally:
        store.close()
    for entry, record in zip(kept, around):
        entry.update(objective=objective.value(record), status=record["status"])
    reference = objective.value(centre)
    better = [n for n in kept if n["objective"] is not None and (reference is None or n["objective"] > reference)]
    result = {
        "design": best["design"], "params": best["params"], "objective_kind": objective.kind,
        "search": _grid_summary(search_grid, best["metrics"], best["objective"], objective, periodic_tol),
        "verify": _grid_summary(grid, fine, objective.value(fine), objective, periodic_tol),
        "local": {"grid": search_grid, "step": step, "centre": reference, "neighbours": kept, "skipped": skipped,
                  "local_optimum": reference is not None and not better and all(n["status"] == STATUS_OK for n in kept),
                  "improving": [n["parameter"] for n in better]},
    }
    (Path(job_dir) / VERIFICATION_FILE).write_text(json.dumps(result, indent=2) + "\n")
    return result


def read_verification(job_dir: str | Path) -> dict[str, Any] | None:
    path = Path(job_dir) / VERIFICATION_FILE
    return json.loads(path.read_text()) if path.exists() else None


def _grid_summary(grid: str, record: dict, value: float | None, objective, periodic_tol: float) -> dict[str, Any]:
    change = last_period_change(objective.per_cycle(record))
    return {"grid": grid, "objective": value, "status": record["status"],
            "metrics": {k: v for k, v in record.items() if k not in ("frames_file", "cached")},
            "last_change": change, "periodic": None if change is None else change < periodic_tol}


def _evaluate(store: Store, spec: JobSpec, fidelity: str, designs: list, workers: int | None) -> list[dict]:
    study = spec.study
    options = spec.evaluation_options(fidelity)
    env = EnvSpec(fidelity, study.case.to_dict(), study.objective.to_dict(), options)
    backend = make_backend(spec.backend, env, workers or spec.workers, spec.eval_timeout_s, spec.address)
    aborted = True
    try:
        records = evaluate_designs(store, backend, study, fidelity, options, designs)
        aborted = False
    finally:
        backend.close(abort=aborted)
    return records
