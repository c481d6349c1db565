"""`swimopt studies`: the paper's six studies, their shipped optima and their searches in a workspace.

    swimopt studies [--workspace studies] [--json]     the six, with what is shipped and how far each search is
    swimopt studies run ref3-efficiency [--workers 2]  start the study's search, or resume it where it stopped
    swimopt studies verify ref3-efficiency             its optimum at the verification grid, periodic, local optimum
    swimopt studies ship ref3-efficiency               write the verified optimum as assets/studies/<name>.json
    swimopt studies results [NAME] [--json]            the optima so far on each grid, and var3 / eq5 against ref3
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from swimopt.app.progress import ProgressReporter, duration
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.jobs import JobManager, run_job
from swimopt.optim.jobs.directory import read_job_spec
from swimopt.optim.jobs.spec import JobSpec, plan_changes
from swimopt.optim.paper_studies import (STRATEGY_COMPARISONS, STUDIES, PaperStudy, comparisons, design_text,
                                         get_study, results_table, search_progress, ship, strategy_comparison,
                                         study_names, verification_status)
from swimopt.optim.verify import step_label, verify_climbing
from swimopt.optim.store import DB_NAME, Store
from swimopt.solver.errors import ConfigError, check_int
from swimopt.solver.metrics import STATUS_OK

DEFAULT_WORKSPACE = "studies"
VERIFICATION_RECORDING = "verification.rrd"  # in the study's job directory, until it ships beside the gait file


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("studies", help="the paper's six studies: shipped optima, and their searches (list, run)")
    p.add_argument("action", nargs="?", default="list", choices=["list", "run", "verify", "ship", "results"],
                   help="list (default): the six studies; run NAME: start or resume one study's search; verify NAME: "
                        "check its optimum, the best design of it the store holds (finer grid, periodic, local "
                        "optimum); ship NAME: write the verified optimum; results [NAME]: the optima found so far on "
                        "each grid and the comparisons of the parametric study (var3 and eq5 against ref3)")
    p.add_argument("name", nargs="?", help=f"run, verify, ship, results: the study ({', '.join(study_names())}), or "
                   f"a comparison of strategies ({', '.join(s.name for s in STRATEGY_COMPARISONS)}: run, results)")
    p.add_argument("--workspace", default=DEFAULT_WORKSPACE,
                   help=f"workspace of the studies' searches (default {DEFAULT_WORKSPACE})")
    p.add_argument("--workers", type=int, help="run, verify: parallel fluid evaluations (default: the number of cores; "
                   "a resumed search takes the new number)")
    p.add_argument("--step", type=float, default=0.05,
                   help="verify: the step of each free parameter, as a fraction of its range (default 0.05)")
    p.add_argument("--climb", type=int, default=10,
                   help="verify: while a neighbour improves on the design, climb: verify again from the better of "
                        "the best neighbour and all improving steps at once, at most this many times before the "
                        "finer grid (default 10; 0: check once)")
    p.add_argument("--to", help="ship: the folder to write <name>.json to (default: the installed assets/studies)")
    p.add_argument("--background", action="store_true", help="run: run the search in a background process")
    p.add_argument("--restart", action="store_true",
                   help="run: start the search again with the current plan (after the plan changed); every "
                        "evaluation the workspace holds is served from it, not computed again")
    p.add_argument("--json", action="store_true", help="list, results: print JSON")
    p.set_defaults(handler=cmd_studies)


def cmd_studies(args: argparse.Namespace) -> int:
    if args.action == "run":
        return _run(args)
    if args.action == "verify":
        return _verify(args)
    if args.action == "ship":
        study = _named(args)
        path = ship(study, args.workspace, args.to)
        recording = path.with_suffix(".rrd")
        print(f"shipped {path}" + (f" and its recording {recording}" if recording.exists() else
                                   f"; no recording of it yet: {study.recording_command(recording)}"))
        return 0
    if args.action == "results":
        return _results(args)
    if args.name is not None:
        raise ConfigError("name", args.name, "is only for `swimopt studies run NAME`")
    rows = study_rows(Path(args.workspace))
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        print(_describe(row))
    return 0


def study_rows(workspace: Path) -> list[dict[str, Any]]:
    """Each study's plan, its shipped optimum (or None) and its search in `workspace` (or None); then the same for
    the strategy comparisons (never shipped)."""
    store = Store(workspace, readonly=True) if (workspace / DB_NAME).exists() else None
    try:
        return [{**s.to_dict(), "shipped": shipped(s), "search": search_progress(store, s) if store else None,
                 "verification": verification_status(store, s, workspace) if store and s in STUDIES else None}
                for s in STUDIES + STRATEGY_COMPARISONS]
    finally:
        if store is not None:
            store.close()


def shipped(study: PaperStudy) -> dict[str, Any] | None:
    """The shipped optimum's metrics and provenance, or None when none is shipped yet."""
    if not study.shipped_path.exists():
        return None
    gf = GaitFile.read(study.shipped_path)
    verification = gf.provenance.get("verification")
    verified = {"grid": verification["grid"], "objective": verification["objective"]} if verification else None
    return {"path": study.shipped_path.name, "objective": gf.objective.value(gf.metrics) if gf.objective else None,
            "grid": gf.provenance.get("grid"), "verified": verified,
            "recording": study.recording_path.name if study.recording_path.exists() else None,
            "metrics": dict(gf.metrics), "provenance": dict(gf.provenance)}


def _describe(row: dict[str, Any]) -> str:
    comparison = row["strategy"] != "chain"
    if comparison:
        plan = f"{row['strategy']}: surrogate -> {row['target_grid']}, a comparison with the chain (nothing ships)"
    else:
        plan = (f"{row['strategy']}: surrogate -> {row['middle_grid']} -> {row['target_grid']}, verified at "
                f"{row['verify_grid']}")
        if row["target_patience"] is not None:
            plan += (f"; {row['target_grid']} ends once its best gains at most {row['target_min_gain']:.1%} in "
                     f"{row['target_patience']} updates")
    lines = [f"{row['name']:19s} {plan}"]
    ship = row["shipped"]
    if ship is not None:
        where = f" on {ship['grid']}" if ship["grid"] else ""
        if ship["verified"] is not None:
            where += f", {ship['verified']['objective']:.6g} on {ship['verified']['grid']}"
        recording = f"; recording {ship['recording']}" if ship["recording"] else ""
        lines.append(f"{'':19s} shipped ({ship['path']}): objective {ship['objective']:.6g}{where}{recording}")
    elif not comparison:
        lines.append(f"{'':19s} no optimum shipped yet")
    search = row["search"]
    if search is None:
        lines.append(f"{'':19s} search: not started in this workspace (swimopt studies run {row['name']})")
    else:
        counts = ", ".join(f"{n} {f}" for f, n in search["evaluations"].items()) or "no"
        done = search["updates_per_fidelity"]
        updates = ", ".join(f"{done.get(f, 0)} of at most {n} on {f}" for f, n in search["update_budget"].items())
        lines.append(f"{'':19s} search: {search['status']}, phase {search['phase']}")
        lines.append(f"{'':19s}   updates: {updates}")
        lines.append(f"{'':19s}   evaluations: {counts}")
        spent = ", ".join(f"{duration(s)} on {f}" for f, s in search["compute_s"].items())
        if spent:
            lines.append(f"{'':19s}   compute: {spent} (the evaluations' wall times, summed)")
        for fidelity, best in search["best"].items():
            params = ", ".join(f"{k} = {v:.4f}" for k, v in best["params"].items())
            lines.append(f"{'':19s}   best on {fidelity}: {best['objective']:.6g} at {params}")
        if search["error"]:
            lines.append(f"{'':19s}   {search['error']}")
    check = row["verification"]
    if check is not None:
        params = ", ".join(f"{k} = {v:.4f}" for k, v in check["params"].items())
        source = check["found_by"]
        where = "" if source is None or source["job"] == row["name"] else f" (found by {source['job']})"
        fine = f"{check['objective']:.6g} on {check['grid']}" if check["grid"] else "not yet on the finer grid"
        lines.append(f"{'':19s} verification: {fine} at {params}{where}; "
                     f"local optimum: {'yes' if check['local_optimum'] else 'no'}"
                     + (f"; {check['stale']}" if check["stale"] else ""))
    return "\n".join(lines)


def _named(args: argparse.Namespace) -> PaperStudy:
    if args.name is None:
        raise ConfigError("name", None, f"is required: swimopt studies {args.action} NAME "
                          f"({', '.join(study_names())})")
    return get_study(args.name)


def _verify(args: argparse.Namespace) -> int:
    study = _named(args)
    workers = None if args.workers is None else check_int("--workers", args.workers, lo=1, hi=4096)
    if not _has_job(Path(args.workspace), study.name):
        raise ConfigError("study", study.name, f"has no search in {args.workspace} (swimopt studies run {study.name})")
    climb = check_int("--climb", args.climb, lo=0, hi=1000)
    job_dir = Path(args.workspace) / study.name

    def climbing(check: dict, taken: int) -> None:
        best = max((n for n in check["local"]["neighbours"] if n["parameter"] in check["local"]["improving"]
                    and n["objective"] is not None), key=lambda n: n["objective"])
        print(f"not a local optimum: {step_label(best)} scores {best['objective']:.6g} against "
              f"{check['local']['centre']:.6g}; climbing ({taken} of at most {climb})", flush=True)

    check = verify_climbing(job_dir, study.verify_grid, climb, climbing, step=args.step, workers=workers,
                            record=lambda frames: _record_verification(frames, job_dir, study),
                            progress=_print_progress)
    source, own = check["found_by"], check["job_best"]
    where = "evaluated by no search: a verification's neighbour" if source is None else \
        f"evaluation {source['evaluation']} of {source['job']}"
    print(f"design: {design_text({'params': check['params'], 'objective': check['local']['centre']})} on "
          f"{check['search']['grid']}, the best of {check['store']['evaluations']} stored evaluations of this study's "
          f"designs there ({where}" + ("" if own["design"] == check["design"] else
                                       f"; the search's own best scores {own['objective']:.6g}") + ")")
    failed = [step_label(n) for n in check["local"]["neighbours"] if n["status"] != STATUS_OK]
    if check["verify"] is None and check["local"]["improving"]:
        print(f"{study.verify_grid:9s} not evaluated: not a local optimum on {check['search']['grid']} after "
              f"{climb} climbing steps; swimopt studies verify {study.name} goes on from the best design "
              "stored")
    elif check["verify"] is None:
        print(f"{study.verify_grid:9s} not evaluated: the evaluation of {', '.join(failed) or 'the design'} on "
              f"{check['search']['grid']} failed, so it is not known to be a local optimum")
    for part in [p for p in (check["search"], check["verify"]) if p is not None]:
        if part["objective"] is None:  # a diverging run is a failed evaluation: nothing to ship
            print(f"{part['grid']:9s} failed ({part['status']}): {part['metrics'].get('reason') or 'no reason given'}")
            continue
        change = "-" if part["last_change"] is None else f"{part['last_change']:.2%}"
        print(f"{part['grid']:9s} objective {part['objective']:.6g}, last-period change {change}, "
              f"periodic: {part['periodic']}")
    if check["recording"] is not None:
        print(f"recording of its last period on {study.verify_grid}: {job_dir / check['recording']} (ships with it)")
    local = check["local"]
    print(f"local optimum on {local['grid']} (steps of {local['step']:g} x range): {local['local_optimum']}"
          + (f"; improved by {', '.join(local['improving'])}" if local["improving"] else "")
          + (f"; {len(local['skipped'])} steps outside the feasible set" if local["skipped"] else "")
          + (f"; {sum(n['mirrored'] for n in local['neighbours'])} evaluated as their mirror"
             if any(n["mirrored"] for n in local["neighbours"]) else ""))
    return 1 if check["verify"] is not None and check["verify"]["objective"] is None else 0


def _print_progress(event: dict) -> None:
    """One line per evaluation of a verification, as its result is known (a `paper` run takes an hour); the
    search's best once computed (it is served by the store in every round of a climb)."""
    if event["stage"] == "search" and event["cached"]:
        return
    if event["objective"] is None:
        value = f"failed ({event['status']})"
    else:
        value = f"{event['objective']:.6g}"
        if event["reference"]:
            value += f" ({event['objective'] / event['reference'] - 1:+.2%} against the design)"
    took = "served by the store" if event["cached"] else "" if event["wall_s"] is None else duration(event["wall_s"])
    print(f"{event['grid']:9s} {event['label']}: {value}" + (f", {took}" if took else ""), flush=True)


def _record_verification(frames: Path, job_dir: Path, study: PaperStudy) -> Path:
    """The recording of the verification's run on the finer grid (its last period), from the frames it kept."""
    from swimopt.app.recording import record_frames

    return record_frames(frames, job_dir / VERIFICATION_RECORDING, f"{study.name}-{study.verify_grid}",
                         read_job_spec(job_dir).study.case)


def _run(args: argparse.Namespace) -> int:
    study = _named(args)
    workers = None if args.workers is None else check_int("--workers", args.workers, lo=1, hi=4096)
    workspace = Path(args.workspace)
    out = workspace / study.name
    exists = _has_job(workspace, study.name) and not args.restart
    if exists:
        store = Store(workspace)
        try:
            spec = store.job(study.name)["spec"]
            changed = plan_changes(JobSpec.from_dict(spec), study.job_spec())
            if workers is not None:  # the pool's size changes no result: a resumed search may take other cores
                store.update_job(study.name, spec=json.dumps({**spec, "workers": workers}))
        finally:
            store.close()
        if changed:
            print(f"{study.name}'s search began with another plan ({', '.join(changed)} differ) and resumes with its "
                  f"own; swimopt studies run {study.name} --restart runs the current plan, served by the store "
                  "where the two agree", file=sys.stderr)
    if args.background:
        manager = JobManager(workspace)
        if exists:
            manager.resume(study.name)
        else:
            manager.start(study.job_spec(workers), study.name, overwrite=args.restart)
        print(f"study {study.name} running in the background; follow it with: swimopt studies --workspace {workspace}")
        return 0
    with ProgressReporter(label=study.name) as progress:
        result = run_job(None if exists else study.job_spec(workers), out, progress, resume=exists,
                         overwrite=args.restart)
    print(f"{result.status}: {', '.join(f'{n} {f}' for f, n in result.evaluations.items())} evaluations; "
          f"swimopt studies --workspace {workspace} shows the best on each fidelity")
    return 0 if result.status == "finished" else 1


RESULT_HEADER = ("| study | design | grid | free parameters | U_t | W_tot | W+ | W- | abs(W-) / W+ | F_eta | F_U |\n"
                 "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")


def study_results(workspace: Path, names: list[str]) -> dict[str, Any]:
    """Per study its results table (`optim.paper_studies.results_table`), and the comparisons var3 / eq5 against
    ref3 for each objective on every grid both studies reached (`optim.paper_studies.comparisons`)."""
    tables: dict[str, list[dict]] = {n: [] for n in names}
    strategies = []
    if (workspace / DB_NAME).exists():
        store = Store(workspace, readonly=True)
        try:
            tables = {n: results_table(store, get_study(n), workspace) for n in names}
            for other in STRATEGY_COMPARISONS:
                chain = get_study(f"{other.preset}-{other.objective}")
                found = strategy_comparison(store, [chain, other]) if {chain.name, other.name} & set(names) else None
                if found is not None:
                    strategies.append({"study": chain.name, **found})
        finally:
            store.close()
    return {"workspace": str(workspace), "tables": tables, "comparisons": comparisons(tables), "strategies": strategies}


def _results(args: argparse.Namespace) -> int:
    names = [_named(args).name] if args.name is not None else study_names()
    out = study_results(Path(args.workspace), names)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"Energies in 1/2 rho U_ref^2 (2a)^2 per unit depth, speeds in U_ref; workspace {args.workspace}\n")
    print(RESULT_HEADER)
    for name, rows in out["tables"].items():
        if not rows:
            print(f"| {name} | no search in this workspace yet | | | | | | | | | |")
        for r in rows:
            params = ", ".join(f"{k} = {v:.3f}" for k, v in r["params"].items())
            returned = "-" if r["returned"] is None else f"{r['returned']:.3f}"
            print(f"| {name} | {r['source']} | {r['fidelity']} | {params} | {r['speed']:.4f} | {r['work']:.4g} | "
                  f"{r['positive_work']:.4g} | {r['negative_work']:.4g} | {returned} | {r['efficiency']:.5g} | "
                  f"{r['speed_score']:.4f} |")
    print("\nThe parametric study: change of each optimum against ref3's on the same grid")
    if not out["comparisons"]:
        print("(none yet: a comparison needs both studies' searches to have reached the same grid)")
    for c in out["comparisons"]:
        ch = c["change_percent"]
        stages = c["stages"][0] if c["stages"][0] == c["stages"][1] else " against ".join(c["stages"])
        print(f"  {c['study']} against {c['reference']} on {c['fidelity']} ({stages}): "
              f"F_eta {ch['efficiency']:+.1f} %, U_t {ch['speed']:+.1f} %, W_tot {ch['work']:+.1f} %")
    for c in out["strategies"]:
        best_of_all = "none yet" if c["reference"] is None else f"{c['reference']:.6g}"
        print(f"\nSearch strategies for {c['study']}: the best on {c['target_grid']} and where each search first "
              f"reached {c['level']:.0%} of the best of all ({best_of_all}); fluid compute after the surrogate")
        for name, search in c["searches"].items():
            reached = search["reached"]
            when = ("not reached" if reached is None else f"reached after {reached['target_evaluations']} "
                    f"{c['target_grid']} evaluations and {duration(reached['compute_s'])} of fluid compute")
            best = "-" if search["best"] is None else f"{search['best']:.6g}"
            print(f"  {name} ({search['strategy']}): best {best} in {search['target_evaluations']} "
                  f"{c['target_grid']} evaluations, {duration(search['compute_s'])} of fluid compute; {when}")
        for measure, verdict in c["verdict"].items():
            print(f"  by {MEASURE_WORDS[measure]}: {_verdict_text(verdict, measure, c['target_grid'])}")
    return 0


MEASURE_WORDS = {"target_evaluations": "target-grid evaluations", "compute_s": "fluid compute"}


def _verdict_text(verdict: dict | None, measure: str, grid: str) -> str:
    """One strategy verdict (`paper_studies.strategy_verdict`) in words."""
    if verdict is None:
        return "undecided: no search has reached it yet"
    spent = (duration(verdict[measure]) + " of fluid compute" if measure == "compute_s"
             else f"{verdict[measure]} {grid} evaluations")
    if verdict["decided"]:
        return (f"decided: {verdict['faster']} got there with the least ({spent}); the other searches reached it "
                f"later or have spent more without reaching it")
    return (f"undecided: {', '.join(verdict['pending'])} has not reached it with less than the {spent} "
            f"{verdict['faster']} needed: run it on")


def _has_job(workspace: Path, job_id: str) -> bool:
    if not (workspace / DB_NAME).exists():
        return False
    store = Store(workspace, readonly=True)
    try:
        return store.job(job_id) is not None
    finally:
        store.close()
