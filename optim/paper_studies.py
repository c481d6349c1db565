"""The source paper's six parametric studies as swimopt runs them: each study preset (ref3, eq5, var3) with each
objective (efficiency F_eta, speed score F_U), its search plan, and the optimum swimopt ships for it.

A study's search is one job of a workspace (the job id is the study's name, e.g. `ref3-efficiency`); `swimopt studies
run NAME` starts it or resumes it where it stopped, so a study that takes many sittings continues in each. Its
optimum, once found in the fluid and verified, ships as `assets/studies/<name>.json` (a gait file with the search's
provenance); `swimopt studies` lists the six with what is shipped and what the workspace holds.

`STRATEGY_COMPARISONS` are searches of a study with another strategy, run only to measure the chain against it
(`strategy_comparison`); they run and resume like the six, and nothing of them ships.
"""
from __future__ import annotations

import shutil
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Sequence

from swimopt.assets import ASSETS_DIR
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs.directory import best_by, evaluation_counts, gait_file, read_history, read_job_spec
from swimopt.optim.jobs.spec import JobSpec
from swimopt.optim import store as store_module
from swimopt.optim.store import Store, job_status
from swimopt.optim.study import load_preset
from swimopt.optim.verify import best_stored, read_verification
from swimopt.solver.errors import ConfigError, check_number
from swimopt.solver.metrics import STATUS_OK

STUDIES_DIR = ASSETS_DIR / "studies"


@dataclass(frozen=True)
class PaperStudy:
    """One study and its search plan: controlled transfer over three fidelities (`chain`: the surrogate until
    alpha < alpha_c, then `middle_grid` until alpha < alpha_c again, then `target_grid`), PPO with the preset's
    population, and the grid at which the optimum is verified."""
    preset: str
    objective: str  # "efficiency" or "speed" (the speed score with the preset's W_target)
    strategy: str = "chain"
    middle_grid: str = "coarse"
    target_grid: str = "default"
    verify_grid: str = "paper"
    seed: int = 0
    updates: int = 200  # source (surrogate) budget; the phase ends once alpha < alpha_c
    middle_updates: int = 20  # budget on middle_grid
    target_updates: int = 10  # budget on target_grid
    target_patience: int | None = 3  # the target phase ends once its best has not risen by more than
    target_min_gain: float = 1e-3  # this fraction over this many updates (None: it runs its budget)
    alpha_c: float = 0.3

    @property
    def name(self) -> str:
        """`<preset>-<objective>`; a search with another strategy than the chain (`STRATEGY_COMPARISONS`) has it
        appended."""
        base = f"{self.preset}-{self.objective}"
        return base if self.strategy == "chain" else f"{base}-{self.strategy}"

    @property
    def shipped_path(self) -> Path:
        return STUDIES_DIR / f"{self.name}.json"

    @property
    def update_budget(self) -> dict[str, int]:
        """The most updates of each fidelity of the plan, in the order the search takes them."""
        if self.strategy != "chain":
            return {"surrogate": self.updates, self.target_grid: self.target_updates}
        return {"surrogate": self.updates, self.middle_grid: self.middle_updates, self.target_grid: self.target_updates}

    @property
    def recording_path(self) -> Path:
        """Where the shipped optimum's Rerun recording (one period at `verify_grid`) ships, beside its gait file."""
        return STUDIES_DIR / f"{self.name}.rrd"

    def recording_command(self, path: str | Path) -> str:
        """The command that makes that recording at `path`: the shipped optimum replayed at the verification grid
        (30 periods from rest), the last period recorded."""
        return (f"swimopt evaluate --study {self.name} --fidelity {self.verify_grid} --record {path} "
                f"--record-last 1")

    def job_spec(self, workers: int | None = None) -> JobSpec:
        """The search job: the preset with this study's objective; no flow frames are kept (metrics only)."""
        study = load_preset(self.preset).with_objective(self.objective)
        return JobSpec(study=study, strategy=self.strategy, middle_grid=self.middle_grid,
                       target_grid=self.target_grid, alpha_c=self.alpha_c, seed=self.seed, updates=self.updates,
                       middle_updates=self.middle_updates, target_updates=self.target_updates,
                       target_patience=self.target_patience, target_min_gain=self.target_min_gain, workers=workers,
                       record_frames=False, name=self.name)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **asdict(self)}


# in the order the compute plan takes them (docs/studies.md): ref3 first, then eq5, then var3. ref3-efficiency was
# searched before the target phase's plateau rule: its `default` phase ran its 10 updates.
STUDIES = tuple(PaperStudy(preset, objective,
                           target_patience=None if (preset, objective) == ("ref3", "efficiency") else 3)
                for preset in ("ref3", "eq5", "var3") for objective in ("efficiency", "speed"))


# searches that only compare strategies (docs/studies.md, "The chain against CTL"): ref3-efficiency by the two-level
# CTL (surrogate, then `default`) with the chain's seed, so that its surrogate phase is the chain's (served by the
# store), and a budget of 16 `default` updates (128 evaluations), about what the chain's fluid phases cost in all
# (docs/studies.md). Nothing of these searches ships.
STRATEGY_COMPARISONS = (PaperStudy("ref3", "efficiency", strategy="ctl", target_updates=16, target_patience=None),)


def study_names() -> list[str]:
    """The six studies (the ones whose optima ship)."""
    return [s.name for s in STUDIES]


def search_names() -> list[str]:
    """Every search `swimopt studies run` knows: the six studies, then the strategy comparisons."""
    return [s.name for s in STUDIES + STRATEGY_COMPARISONS]


def get_study(name: Any) -> PaperStudy:
    """One of the six studies or of the strategy comparisons, by name."""
    for study in STUDIES + STRATEGY_COMPARISONS:
        if study.name == name:
            return study
    raise ConfigError("study", name, f"must be one of {', '.join(search_names())}")


# what a strategy comparison weighs: the target-grid evaluations a search needed, and its fluid compute
VERDICT_MEASURES = ("target_evaluations", "compute_s")


def strategy_comparison(store: Store, studies: Sequence[PaperStudy], level: float = 0.99) -> dict[str, Any] | None:
    """How searches of one study with different strategies spent the fluid solver, from their events in `store`:
    per search, after its surrogate phase, the best objective on the target grid as it grew, against the number of
    target-grid evaluations and against the fluid compute so far (the wall times of every evaluation after the
    surrogate phase, summed: an evaluation served from the store counts with the time it took), and the first point
    at which it reached `level` x the best target-grid objective any of the searches found (None: never); and the
    `verdict` by each of `VERDICT_MEASURES` (`strategy_verdict`). None unless every search has started in the
    workspace."""
    check_number("level", level, lo=0.0, hi=1.0, lo_open=True)
    grids = {s.target_grid for s in studies}
    if len(grids) != 1:
        raise ConfigError("target_grid", sorted(grids), "must be the same for the searches compared")
    if any(store.job(s.name) is None for s in studies):
        return None
    searches = {}
    for study in studies:
        curve, compute, n_target, best = [], 0.0, 0, None
        for e in store.events(study.name):
            if e["type"] != "evaluation" or e["phase"] == "source":
                continue
            compute += float(e["metrics"].get("wall_s") or 0.0)
            if e["phase"] == "target":
                n_target += 1
                if e["objective"] is not None and (best is None or e["objective"] > best):
                    best = e["objective"]
                curve.append({"target_evaluations": n_target, "compute_s": compute, "best": best})
        searches[study.name] = {"strategy": study.strategy, "curve": curve, "best": best,
                                "target_evaluations": n_target, "compute_s": compute}
    bests = [s["best"] for s in searches.values() if s["best"] is not None]
    reference = max(bests) if bests else None
    for search in searches.values():
        reached = [] if reference is None else [p for p in search["curve"]
                                                if p["best"] is not None and p["best"] >= level * reference]
        search["reached"] = reached[0] if reached else None
    return {"target_grid": grids.pop(), "level": level, "reference": reference, "searches": searches,
            "verdict": {m: strategy_verdict(searches, m) for m in VERDICT_MEASURES}}


def strategy_verdict(searches: dict[str, dict], measure: str = "compute_s") -> dict[str, Any] | None:
    """Which search reached the level with the least of `measure` (`faster`, None while none has): the fluid
    compute after the surrogate (`compute_s`) or the number of target-grid evaluations (`target_evaluations`, the
    measure the studies' plan was asked for); and whether that is `decided`: every other search either reached it
    with more or has already spent more without reaching it (so it cannot do better however long it runs); a search
    still below that and not there yet is `pending`, and the comparison goes on."""
    reached = {name: s["reached"][measure] for name, s in searches.items() if s["reached"] is not None}
    if not reached:
        return None
    faster = min(reached, key=reached.get)
    pending = [name for name, s in searches.items()
               if s["reached"] is None and s[measure] <= reached[faster]]
    return {"faster": faster, measure: reached[faster], "decided": not pending, "pending": pending}


def search_progress(store: Store, study: PaperStudy) -> dict[str, Any] | None:
    """Where the study's search stands in the workspace of `store` (None: not started there): the job's status and
    phase, its updates and evaluations per fidelity (`update_budget`: each fidelity's most updates in the plan), and
    the best design so far on each fidelity (objectives of different fidelities are not comparable, so each has its
    own), and what the search cost on each fidelity (`compute_s`: the sum of its evaluations' wall times, each
    evaluation once, an evaluation served from the store with the time it took when it was computed; the runs of
    an update that did not complete count once the update does)."""
    row = store.job(study.name)
    if row is None:
        return None
    events = store.events(study.name)
    best = {f: {"objective": e["objective"], "params": e["params"], "evaluation": e["id"]}
            for f, e in best_by(events, "fidelity").items()}
    per_fidelity: dict[str, int] = {}
    compute: dict[str, float] = {}
    for e in events:
        if e["type"] == "update":
            per_fidelity[e["fidelity"]] = per_fidelity.get(e["fidelity"], 0) + 1
        elif e["type"] == "evaluation":
            compute[e["fidelity"]] = compute.get(e["fidelity"], 0.0) + float(e["metrics"].get("wall_s") or 0.0)
    return {"status": job_status(row), "phase": row["phase"], "updates": sum(per_fidelity.values()),
            "updates_per_fidelity": per_fidelity, "update_budget": study.update_budget,
            "evaluations": row["evaluations"], "compute_s": compute, "best": best, "error": row["error"]}


# the metrics of a study's results table, in the record's names (U_t in U_ref, work in 1/2 rho U_ref^2 (2a)^2)
RESULT_METRICS = ("speed", "work", "positive_work", "negative_work", "efficiency", "speed_score")


def result_row(stage: str, source: str, fidelity: str, params: dict[str, float],
               metrics: dict[str, Any]) -> dict[str, Any]:
    """One row of a results table: the stage (`search`: the best of the search on a grid, as the search evaluated
    it; `best stored`: the design the verification took on the target grid, as the verification's solver evaluated
    it, when that is not the search's best as the search recorded it; `verified`: the verified design re-evaluated
    on the verification grid), where the design comes from, the grid of its metrics, the free parameters, U_t, W_tot,
    the positive and negative work of P_tot, F_eta, F_U, and `returned`: the share of the positive work that the
    fluid gives back, |W-| / W+ (0 when P_tot is never negative; 1 for the surrogate's perfect fluid)."""
    row = {"stage": stage, "source": source, "fidelity": fidelity, "params": dict(params),
           **{k: float(metrics[k]) for k in RESULT_METRICS}}
    row["returned"] = abs(row["negative_work"]) / row["positive_work"] if row["positive_work"] > 0 else None
    return row


def verified_design_kind(check: dict[str, Any], searched: dict[str, Any] | None) -> str | None:
    """How the design a verification (`check`) took on the search grid stands to the search's own best there as
    the search recorded it (`searched`: that evaluation event, or None): `again` (the same design with other
    metrics: evaluated again by the verification's solver), `stored` (another design: another job's evaluation or
    a verification's neighbour) or None (the search's own record of it)."""
    if searched is None or [float(v) for v in searched["design"]] != check["design"]:
        return "stored"
    metrics = check["search"]["metrics"]
    return "again" if any(float(searched["metrics"][k]) != float(metrics[k]) for k in RESULT_METRICS) else None


def results_table(store: Store, study: PaperStudy, workspace: str | Path) -> list[dict[str, Any]]:
    """The study's optimum as far as its search got: the best design on each fidelity of the search (the surrogate's
    beside the fluid's), then, once `swimopt studies verify` ran, the design it verified on the target grid with
    the metrics it had there, when it is not the search's own best as the search recorded it (another job or an
    earlier verification found it, or the search's solver is not the verification's), and that design
    re-evaluated on the verification grid. Empty when the study has no search in the workspace."""
    if store.job(study.name) is None:
        return []
    own = best_by(store.events(study.name), "fidelity")
    rows = [result_row("search", f"best of the search on {fidelity} (evaluation {event['id']})", fidelity,
                       event["params"], event["metrics"]) for fidelity, event in own.items()]
    check = read_verification(Path(workspace) / study.name)
    if check is not None and check["search"]["status"] == STATUS_OK:
        grid, source = check["search"]["grid"], check.get("found_by", {"job": study.name})
        searched, metrics = own.get(grid), check["search"]["metrics"]
        kind = verified_design_kind(check, searched)
        if kind == "again":
            rows.append(result_row("best stored", f"the search's best on {grid} (evaluation {searched['id']}) "
                                   "evaluated again by the verification's solver", grid, check["params"], metrics))
        elif kind == "stored":
            where = "evaluated by no search: a verification's neighbour" if source is None else \
                f"evaluation {source['evaluation']} of {source['job']}"
            rows.append(result_row("best stored", f"the best {grid} design the store holds ({where})", grid,
                                   check["params"], metrics))
    if check is not None and check["verify"] is not None and check["verify"]["status"] == STATUS_OK:
        rows.append(result_row("verified", f"the {check['search']['grid']} optimum re-evaluated",
                               check["verify"]["grid"], check["params"], check["verify"]["metrics"]))
    return rows


# which row of a results table stands for the study's optimum on its grid, when several are on one grid: the design
# the verification took (the store's best there) over the search's own best
STAGE_PRECEDENCE = ("verified", "best stored", "search")


def optimum_by_grid(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per grid, the row of a results table that stands for the study's optimum there (`STAGE_PRECEDENCE`)."""
    best: dict[str, dict[str, Any]] = {}
    for row in rows:
        held = best.get(row["fidelity"])
        if held is None or STAGE_PRECEDENCE.index(row["stage"]) < STAGE_PRECEDENCE.index(held["stage"]):
            best[row["fidelity"]] = row
    return best


# the parametric comparisons of the paper: (study's preset, reference preset), for each objective
COMPARISONS = (("var3", "ref3"), ("eq5", "ref3"))


def comparisons(tables: dict[str, Sequence[dict[str, Any]]]) -> list[dict[str, Any]]:
    """var3 and eq5 against ref3 for each objective (`COMPARISONS`), on every grid both studies' tables reach, each
    study represented there by its optimum (`optimum_by_grid`): percentage changes of F_eta, U_t and W_tot."""
    out = []
    for objective in ("efficiency", "speed"):
        for preset, reference in COMPARISONS:
            name, ref_name = f"{preset}-{objective}", f"{reference}-{objective}"
            ours, theirs = optimum_by_grid(tables.get(name, [])), optimum_by_grid(tables.get(ref_name, []))
            for fidelity, row in ours.items():
                if fidelity in theirs:
                    out.append({"study": name, "reference": ref_name, "fidelity": fidelity,
                                "stages": [row["stage"], theirs[fidelity]["stage"]],
                                "change_percent": compare(row, theirs[fidelity])})
    return out


def compare(row: dict[str, Any], reference: dict[str, Any]) -> dict[str, float]:
    """Percentage changes of F_eta, U_t and W_tot from `reference` to `row` (e.g. var3's optimum against ref3's,
    on the same grid)."""
    if row["fidelity"] != reference["fidelity"]:
        raise ConfigError("fidelity", row["fidelity"], f"must be the reference's ({reference['fidelity']}): "
                          "metrics of two grids do not compare")
    return {k: 100.0 * (row[k] / reference[k] - 1.0) for k in ("efficiency", "speed", "work")}


def design_text(best: dict) -> str:
    """A stored design and its score, as the verification names it: "A1 = 0.945, A2 = 0.863, ... scores 0.01695"."""
    return ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items()) + f" scores {best['objective']:.6g}"


def verification_status(store: Store, study: PaperStudy, workspace: str | Path) -> dict[str, Any] | None:
    """The study's verification in the workspace as it stands (None: not verified): the design, where it was found,
    whether it is a local optimum, its objective on the verification grid (None until it is one), and `stale`: why
    the verification no longer holds (None while it does): made by an older swimopt or by another version of the
    solver, or the store holds a better design on the search grid since."""
    check = read_verification(Path(workspace) / study.name)
    if check is None:
        return None
    stale = None
    if "found_by" not in check:
        stale = "verified before the verification took the best design the store holds: verify it again"
    elif check.get("solver") != store_module.solver_fingerprint():
        stale = ("verified by another version of the solver than this one (the store serves its results to that "
                 "version only): verify it again")
    else:
        now, _ = best_stored(store, read_job_spec(Path(workspace) / study.name), check["search"]["grid"])
        if now is not None and now["objective"] > check["local"]["centre"]:
            stale = (f"the store holds a better design on {check['search']['grid']} than the one verified "
                     f"({design_text(now)} against {check['local']['centre']:.6g}): verify it again")
    fine = check["verify"] or {"grid": None, "objective": None}
    return {"params": check["params"], "found_by": check.get("found_by"), "grid": fine["grid"],
            "objective": fine["objective"], "local_optimum": check["local"]["local_optimum"],
            "stale": stale}


def ship(study: PaperStudy, workspace: str | Path, to_dir: str | Path | None = None) -> Path:
    """Write the study's verified optimum as `<to_dir or assets/studies>/<name>.json`: the gait file of the design
    the verification checked (the best the store holds on the search's target grid: `optim.verify`), with the
    search, where the design was found and the verification in its provenance. Refused (ConfigError naming what is
    missing) unless the search finished and its verification at `study.verify_grid` found the optimum periodic at
    both grids and a local optimum, and the store has no better design on that grid since. The verification's
    recording of the optimum (one period at `verify_grid`), when it made one, ships beside it as `<name>.rrd`;
    without one, the recording of another design shipped before is removed (`recording_command` makes one)."""
    if study in STRATEGY_COMPARISONS:
        raise ConfigError("study", study.name, "is a comparison of search strategies, not one of the six studies: "
                          "nothing of it ships")
    job_dir = Path(workspace) / study.name
    store_path = Path(workspace) / "swimopt.db"
    row = status = None
    if store_path.exists():
        store = Store(workspace, readonly=True)
        try:
            row = store.job(study.name)
            status = None if row is None else verification_status(store, study, workspace)
        finally:
            store.close()
    if row is None:
        raise ConfigError("study", study.name, f"has no search in {workspace} (swimopt studies run {study.name})")
    if row["status"] != "finished":
        status = job_status(row)
        then = ("wait for it to end" if status == "running"
                else f"resume it with swimopt studies run {study.name}")
        raise ConfigError("study", study.name, f"search is {status}, not finished: {then}")
    check = read_verification(job_dir)
    if check is None or check["verify"] is not None and check["verify"]["grid"] != study.verify_grid:
        raise ConfigError("study", study.name, f"is not verified at {study.verify_grid} yet (swimopt studies verify "
                          f"{study.name})")
    parts = [part for part in (check["search"], check["verify"]) if part is not None]
    problems = [f"not periodic at {part['grid']} (last-period change {part['last_change']})"
                for part in parts if part["periodic"] is False]
    problems += [f"{part['grid']} evaluation {part['status']}" for part in parts if part["status"] != STATUS_OK]
    if not check["local"]["local_optimum"]:
        problems.append("not a local optimum (a step of " + ", ".join(check["local"]["improving"] or ["a parameter"])
                        + " improves it or failed: verify it again, which checks that neighbour)")
    if status["stale"]:  # a verification exists here (`check`), so it has a status
        problems.append(status["stale"])
    if problems:
        raise ConfigError("study", study.name, "verification failed: " + "; ".join(problems))
    spec = read_job_spec(job_dir)
    events = [e for e in read_history(job_dir) if e["type"] == "evaluation"]
    verified = {"design": check["design"], "metrics": check["search"]["metrics"], "fidelity": check["search"]["grid"]}
    gf = gait_file(spec.study, verified, spec.seed, evaluation_counts(events))
    provenance = {**gf.provenance, "strategy": spec.strategy, "study": study.name,
                  "search": {"grids": [p.fidelity for p in spec.phases()], "alpha_c": spec.alpha_c,
                             "population": spec.population_size,
                             "updates": {p.task: p.budget for p in spec.phases()},
                             "target_patience": spec.target_patience, "target_min_gain": spec.target_min_gain},
                  "found_by": check["found_by"],
                  "verification": {"grid": check["verify"]["grid"], "metrics": check["verify"]["metrics"],
                                   "objective": check["verify"]["objective"],
                                   "last_change": {check["search"]["grid"]: check["search"]["last_change"],
                                                   check["verify"]["grid"]: check["verify"]["last_change"]},
                                   "local_optimum": {"grid": check["local"]["grid"], "step": check["local"]["step"],
                                                     "neighbours": len(check["local"]["neighbours"])},
                                   "best_of_store": {"grid": check["store"]["grid"],
                                                     "evaluations": check["store"]["evaluations"]},
                                   "solver": check["solver"]}}
    target = Path(to_dir) if to_dir is not None else STUDIES_DIR
    target.mkdir(parents=True, exist_ok=True)
    path, recording = target / f"{study.name}.json", target / f"{study.name}.rrd"
    before = GaitFile.read(path) if path.exists() else None
    same = before is not None and spec.study.design_of(before.body, before.gait).tolist() == check["design"]
    replace(gf, provenance=provenance).write(path)
    made = check.get("recording") and job_dir / check["recording"]
    if made and made.exists():
        shutil.copyfile(made, recording)
    elif recording.exists() and not same:
        recording.unlink()  # the recording of the optimum shipped before, another design
    return path
