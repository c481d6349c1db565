"""Verifying a study's optimum before it is shipped: which design it is, the same design on a finer grid, its
periodicity, and whether it is a local optimum of the grid it was found on.

- **which design**: the best design of the job's study that the store holds on the job's target grid, scored by
  the study's objective (`best_stored`): the job's own best (evaluated by the current solver: served by the store,
  or evaluated again after a solver change) unless another job sampled a better one there (the same preset
  searched for the other objective samples the same designs) or an earlier verification's neighbour improved on
  it (verifying again then checks that neighbour's neighbours); after a solver change the best design of each
  earlier solver is evaluated again and competes too (`earlier_bests`); `found_by` names the job and evaluation
  it came from;
- **finer grid**: that design re-evaluated on `grid` (the studies: `paper`) with the job's case (30 periods from
  rest), once it is a local optimum (`verify` is None otherwise: verifying again checks the neighbour that
  improved, so repeated verifications climb to a local optimum before the finer grid is paid for;
  `verify_climbing` repeats it so, with a pattern move between repetitions);
- **periodic**: the relative change of the objective over the last period (`solver.metrics.last_period_change`) at
  both grids, against `periodic_tol` (None where a record has no periods: the surrogate);
- **local optimum**: each free parameter stepped by +-`step` of its extent in the feasible set (a step that leaves the
  feasible set is evaluated as its mirror, the same gait read from the swimmer's other end, when that is feasible, and
  skipped otherwise: the optimum lies on that bound) and evaluated on the job's target grid by the same solver; the
  design is a local optimum when no step improves on it.

Every evaluation goes through the job's workspace store, so an interrupted verification resumes where it stopped
and a repeated one computes nothing. With `record`, the finer grid's evaluation also keeps the frames of its last
period, from which `record` makes the optimum's recording (`recording`, in the job directory): the recording ships
beside the gait file without a second run of the finest grid.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, Callable

import numpy as np

from swimopt.optim.backends import EnvSpec, make_backend
from swimopt.optim.jobs.directory import best_evaluation, read_history, read_job_spec, workspace_of
from swimopt.optim.jobs.runner import evaluate_designs, rescored
from swimopt.optim.jobs.spec import JobSpec
from swimopt.optim import store as store_module
from swimopt.optim.store import Store
from swimopt.solver.body import BodyConfig
from swimopt.solver.errors import ConfigError, check_int, check_number
from swimopt.solver.gait import GaitConfig
from swimopt.solver.metrics import STATUS_OK, last_period_change

VERIFICATION_FILE = "verification.json"
FRAMES_DIR = "verification-frames"   # the finer grid's frames, until `record` has made the recording of them
RECORDING_FRAMES_PER_CYCLE = 10


def neighbours(spec: JobSpec, design: np.ndarray, step: float) -> tuple[list[dict], list[dict]]:
    """(steps to evaluate, skipped steps) of each free parameter by +-step x its extent in the feasible set. A step
    that leaves the feasible set is evaluated as its mirror (`StudyConfig.mirror`: the same swimmer read from its
    other end) when that is in the set, since a bound such as ref3's A2 <= A1 only keeps one of each mirrored pair:
    beyond it lies the same gait swimming the other way. It is skipped otherwise (the optimum lies on a bound)."""
    study = spec.study
    feasible = study.feasible_set()
    kept, skipped = [], []
    for j, name in enumerate(study.names):
        for sign in (1.0, -1.0):
            x = np.array(design, dtype=float)
            x[j] += sign * step * feasible.extent[j]
            stepped = [float(v) for v in x]
            entry = {"parameter": name, "step": float(sign * step * feasible.extent[j]), "stepped": stepped}
            inside = bool(feasible.contains(x))
            mirrored = None if inside else study.mirror(x)
            if inside or mirrored is not None:
                kept.append({**entry, "design": stepped if mirrored is None else [float(v) for v in mirrored],
                             "mirrored": mirrored is not None})
            else:
                skipped.append({**entry, "design": stepped})
    return kept, skipped


def best_stored(store: Store, spec: JobSpec, fidelity: str, solver: str | None = None) -> tuple[dict | None, int]:
    """(the best evaluation, how many were looked at) of every design of the job's study that the store holds on
    `fidelity` with the job's options and case, whichever job computed it, by `solver` (default the current one),
    scored by the study's own objective; the best as {design, params, objective, record}."""
    study = spec.study
    options = json.dumps(spec.evaluation_options(fidelity), sort_keys=True)
    feasible = study.feasible_set()
    best, seen = None, 0
    for body, gait, record in store.results_on(fidelity, options, study.case.cycles, solver):
        try:
            pair = BodyConfig.from_dict(body), GaitConfig.from_dict(gait)
            x = study.design_of(*pair)
            if not bool(feasible.contains(x)) or study.configs(x) != pair:
                continue  # another swimmer, or outside this study
        except ConfigError:
            continue
        seen += 1
        record = rescored(record, study.objective)
        value = study.objective.value(record)
        if value is not None and (best is None or value > best["objective"]):
            best = {"design": [float(v) for v in x], "params": study.values(x), "objective": value, "record": record}
    return best, seen


def earlier_bests(store: Store, spec: JobSpec, fidelity: str) -> list[list[float]]:
    """The best design of the study on `fidelity` by each earlier solver the store holds results of (once each): a
    solver change can move designs in the ranking (such as the start's heading, `solver.fsi.wake_heading`), so the
    verification evaluates these again with the current solver before it takes the best one (served by the store
    once done)."""
    options = json.dumps(spec.evaluation_options(fidelity), sort_keys=True)
    designs: list[list[float]] = []
    for solver in store.earlier_solvers(fidelity, options, spec.study.case.cycles):
        best, _ = best_stored(store, spec, fidelity, solver)
        if best is not None and best["design"] not in designs:
            designs.append(best["design"])
    return designs


def found_by(store: Store, design: list[float], fidelity: str) -> dict | None:
    """The first job of the store whose history evaluated `design` on `fidelity`: {job, evaluation, objective} (None:
    no job did; an earlier verification's neighbour)."""
    for job in store.jobs():
        for e in store.events(job["id"]):
            if e["type"] == "evaluation" and e["fidelity"] == fidelity and [float(v) for v in e["design"]] == design:
                return {"job": job["id"], "evaluation": e["id"], "objective": e["objective"]}
    return None


def verify_job(job_dir: str | Path, grid: str = "paper", step: float = 0.05, periodic_tol: float = 0.01,
               workers: int | None = None, record: Callable[[Path], Path] | None = None,
               progress: Callable[[dict], None] | None = None) -> dict[str, Any]:
    """Verify the optimum of the job in `job_dir`'s study: the best design of the study that the store holds on the
    grid of the job's target task (the job's own best, unless another search of the same preset, or an earlier
    verification's neighbour, found a better one there); the verification is also written to
    `job_dir/verification.json`. `record(frames)`, when given, makes a recording in `job_dir` of the frames of the
    finer grid's last period (a directory of `optim.backends.FrameWriter` files) and returns its path; it is called
    when that evaluation runs (not when the store serves it: an earlier verification's recording of the same design
    is kept). `progress(event)`, when given, is told of each evaluation as its result is known (`_progress`)."""
    check_number("step", step, lo=0.0, hi=0.5, lo_open=True)
    check_number("periodic_tol", periodic_tol, lo=0.0, lo_open=True)
    job_dir = Path(job_dir)
    spec = read_job_spec(job_dir)
    previous = read_verification(job_dir)
    events = [e for e in read_history(job_dir) if e["type"] == "evaluation"]
    best = best_evaluation(events, job_dir)
    search_grid = best["fidelity"]
    if grid == search_grid:
        raise ConfigError("grid", grid, f"must differ from the grid the optimum was found on ({search_grid})")
    objective = spec.study.objective
    workspace, _ = workspace_of(job_dir)
    store = Store(workspace)
    try:
        own = _evaluate(store, spec, search_grid, [best["design"]], workers,  # by this solver (served, usually)
                        on_record=_progress(progress, objective, "search", search_grid, ["the search's best"]))[0]
        earlier = earlier_bests(store, spec, search_grid)
        if earlier:  # no evaluation backend (a Ray cluster's actors) for nothing to evaluate
            _evaluate(store, spec, search_grid, earlier, workers, on_record=_progress(
                progress, objective, "earlier", search_grid, ["an earlier solver's best"] * len(earlier)))
        known, _ = best_stored(store, spec, search_grid)
        chosen = known or {"design": best["design"], "params": best["params"], "record": own}
        reference = objective.value(chosen["record"])
        kept, skipped = neighbours(spec, np.array(chosen["design"]), step)
        labels = [step_label(n) for n in kept]
        around = _evaluate(store, spec, search_grid, [n["design"] for n in kept], workers,
                           on_record=_progress(progress, objective, "neighbour", search_grid, labels, reference))
        for entry, stepped in zip(kept, around):
            entry.update(objective=objective.value(stepped), status=stepped["status"])
        better = [n for n in kept if n["objective"] is not None and (reference is None or n["objective"] > reference)]
        local = reference is not None and not better and all(n["status"] == STATUS_OK for n in kept)
        # the finer grid only for a local optimum: otherwise verifying again checks the neighbour that improved
        frames = job_dir / FRAMES_DIR if record is not None else None
        fine = _evaluate(store, spec, grid, [chosen["design"]], workers, frames, on_record=_progress(
            progress, objective, "finer", grid, ["the design"]))[0] if local else None
        source = found_by(store, chosen["design"], search_grid)
        _, looked_at = best_stored(store, spec, search_grid)  # the designs of the study stored there, neighbours too
    finally:
        store.close()
    result = {
        "design": chosen["design"], "params": chosen["params"], "objective_kind": objective.kind,
        "found_by": source, "job_best": {"design": best["design"], "objective": objective.value(own)},
        "search": _grid_summary(search_grid, chosen["record"], reference, objective, periodic_tol),
        "verify": None if fine is None else _grid_summary(grid, fine, objective.value(fine), objective, periodic_tol),
        "local": {"grid": search_grid, "step": step, "centre": reference, "neighbours": kept, "skipped": skipped,
                  "local_optimum": local, "improving": [n["parameter"] for n in better]},
        "store": {"grid": search_grid, "evaluations": looked_at},
        "solver": store_module.solver_fingerprint(),  # what computed it: another solver's verification is stale
        "recording": _recording(job_dir, fine, record, previous, chosen["design"], grid),
    }
    (job_dir / VERIFICATION_FILE).write_text(json.dumps(result, indent=2) + "\n")
    return result


def verify_climbing(job_dir: str | Path, grid: str = "paper", climb: int = 10,
                    on_climb: Callable[[dict, int], None] | None = None, **options) -> dict[str, Any]:
    """`verify_job` repeated while a neighbour improves on the design, at most `climb` times: a pattern search
    (Hooke and Jeeves). Before each repetition the pattern move (`pattern_move`: every improving step at once) is
    evaluated too, and the repetition checks the neighbours of the store's best design, the pattern move's or the
    best neighbour, so the verification climbs to a local optimum and then evaluates it on `grid`. Stops early
    where a repetition could find nothing new: once the design is a local optimum, or when it is not one only
    because a neighbour's evaluation failed. `on_climb(check, taken)` is called before each repetition with the
    check that calls for it; `options` go to `verify_job` (its `workers` and `progress` to the pattern move's
    evaluation too). Returns the last check."""
    climb, taken = check_int("climb", climb, lo=0, hi=1000), 0
    while True:
        check = verify_job(job_dir, grid, **options)
        if check["verify"] is not None or not check["local"]["improving"] or taken == climb:
            return check
        taken += 1
        if on_climb is not None:
            on_climb(check, taken)
        spec = read_job_spec(job_dir)
        move = pattern_move(spec, check)
        if move is not None:
            store = Store(workspace_of(Path(job_dir))[0])
            try:
                _evaluate(store, spec, check["local"]["grid"], [move["design"]], options.get("workers"),
                          on_record=_progress(options.get("progress"), spec.study.objective, "pattern",
                                              check["local"]["grid"], [move["label"]], check["local"]["centre"]))
            finally:
                store.close()


def pattern_move(spec: JobSpec, check: dict) -> dict | None:
    """The pattern move of a check that found improving neighbours: from its design, the better improving step of
    each parameter that has one, all taken at once ({design, label}; as its mirror where it leaves the feasible
    set, like a neighbour). None when fewer than two parameters improve (the move is the best neighbour, already
    evaluated) or neither the move nor its mirror is feasible."""
    best: dict[str, dict] = {}
    for n in check["local"]["neighbours"]:
        if n["parameter"] in check["local"]["improving"] and n["objective"] is not None \
                and n["objective"] > best.get(n["parameter"], {"objective": -np.inf})["objective"]:
            best[n["parameter"]] = n
    if len(best) < 2:
        return None
    study = spec.study
    x = np.array(check["design"], dtype=float)
    for n in best.values():
        x[study.names.index(n["parameter"])] += n["step"]
    design = x if bool(study.feasible_set().contains(x)) else study.mirror(x)
    if design is None:
        return None
    steps = ", ".join(step_label({**n, "mirrored": False}) for n in best.values())
    return {"design": [float(v) for v in design],
            "label": f"{steps} at once" + ("" if design is x else " (as its mirror)")}


def step_label(neighbour: dict) -> str:
    """A neighbour as the verification names it: "A1 - 0.05", "phi2 + 0.3142 (as its mirror)"."""
    sign = "+" if neighbour["step"] > 0 else "-"
    return (f"{neighbour['parameter']} {sign} {abs(neighbour['step']):.4g}"
            + (" (as its mirror)" if neighbour["mirrored"] else ""))


def _progress(progress: Callable[[dict], None] | None, objective, stage: str, grid: str, labels: list[str],
              reference: float | None = None) -> Callable[[int, dict], None] | None:
    """The `on_record` of `evaluate_designs` that tells `progress` of each result: {stage ("search": the search's
    best, "earlier": an earlier solver's, "neighbour", "pattern": a climb's pattern move, "finer": the design on the
    finer grid), grid, label, objective (None: failed), reference (a neighbour's and a pattern move's: the
    design's objective), status, cached (served by the store), wall_s}."""
    if progress is None:
        return None

    def on_record(i: int, record: dict) -> None:
        progress({"stage": stage, "grid": grid, "label": labels[i], "objective": objective.value(record),
                  "reference": reference, "status": record["status"], "cached": bool(record.get("cached")),
                  "wall_s": record.get("wall_s")})
    return on_record


def _recording(job_dir: Path, fine: dict | None, record: Callable[[Path], Path] | None, previous: dict | None,
               design: list[float], grid: str) -> str | None:
    """The name (in `job_dir`) of the recording of the verified design on `grid`: made now from the frames of the
    finer grid's evaluation when it ran, else the earlier verification's of the same design, if any."""
    try:
        made = fine is not None and not fine.get("cached") and fine.get("frames_file")
        if record is not None and made and Path(made).is_dir():
            return Path(record(Path(made))).relative_to(job_dir).as_posix()
    finally:
        shutil.rmtree(job_dir / FRAMES_DIR, ignore_errors=True)
    kept = None if previous is None else previous.get("recording")
    if fine is None or kept is None or previous["design"] != design or (previous["verify"] or {}).get("grid") != grid:
        return None
    return kept if (job_dir / kept).exists() else None


def read_verification(job_dir: str | Path) -> dict[str, Any] | None:
    path = Path(job_dir) / VERIFICATION_FILE
    return json.loads(path.read_text()) if path.exists() else None


def _grid_summary(grid: str, record: dict, value: float | None, objective, periodic_tol: float) -> dict[str, Any]:
    change = last_period_change(objective.per_cycle(record))
    return {"grid": grid, "objective": value, "status": record["status"],
            "metrics": {k: v for k, v in record.items() if k not in ("frames_file", "cached")},
            "last_change": change, "periodic": None if change is None else change < periodic_tol}


def _evaluate(store: Store, spec: JobSpec, fidelity: str, designs: list, workers: int | None,
              frames: Path | None = None, on_record: Callable[[int, dict], None] | None = None) -> list[dict]:
    """The records of `designs` on `fidelity` through the store; with `frames`, the evaluations that run keep the
    frames of their last period there, at full resolution (`frames_file` in their records); `on_record` as in
    `evaluate_designs`."""
    study = spec.study
    options = spec.evaluation_options(fidelity)
    env = EnvSpec(fidelity, study.case.to_dict(), study.objective.to_dict(), options,
                  frames_dir=None if frames is None else str(frames), frames_per_cycle=RECORDING_FRAMES_PER_CYCLE,
                  frames_last=1, frames_max_pixels=None)
    backend = make_backend(spec.backend, env, workers or spec.workers, spec.eval_timeout_s, spec.address)
    aborted = True
    try:
        records = evaluate_designs(store, backend, study, fidelity, options, designs, on_record)
        aborted = False
    finally:
        backend.close(abort=aborted)
    return records
