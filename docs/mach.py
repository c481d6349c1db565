"""The lattice Mach number's effect on a study's best designs: the same boxes and spacing, another Mach number.

    python docs/mach.py STUDY GRID MACH [MACH ...] [--best N] [--workers W] [--workspace studies] [--threads 1]
    python docs/mach.py STUDY GRID MACH [MACH ...] --design A1=1,A2=1,phi2=-0.8 [--design ...] [--cycles 3]

Takes the N best evaluations (default 1) of STUDY's search on GRID from the workspace's store (their metrics at the
grid's own Mach number), evaluates the same designs on GRID with each MACH instead (30 periods from rest, one
evaluation each, W at a time in separate processes; fewer time steps per period in proportion: dt = Ma dx /
(sqrt(3) U_ref)) and prints one JSON line per run beside the stored ones: evaluation, Mach number, the levels' tau,
U_t, W_tot, W+, W-, F_eta, the last period's change, the highest lattice Mach number of the fluid (`mach_max`), the
wall time; then, per Mach number, the designs in the order of their F_eta and whether that is the stored order.
With `--design` (the study's free parameters, repeatable) it runs those designs instead, for `--cycles` periods:
how fast the fluid gets at a corner of the feasible set. A developer's tool for docs/benchmarks.md; the runs are
not stored.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import pathlib
import sys
from concurrent.futures import ProcessPoolExecutor

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

KEYS = ("status", "speed", "work", "positive_work", "negative_work", "efficiency", "last_change", "mach_max", "wall_s")


def taus(spec: dict) -> list[float]:
    from swimopt.solver.lbm.gridconfig import GridConfig

    grid = GridConfig.from_dict(spec)
    return [round(grid.units(k).tau, 4) for k in range(grid.n_levels)]


def run(study_name: str, design: list[float], spec: dict, threads: int, cycles: int | None) -> dict:
    """One evaluation of `design` on the grid `spec` (`cycles` periods, default the case's 30), in this (fresh)
    process."""
    from swimopt.optim.paper_studies import get_study
    from swimopt.optim.study import load_preset
    from swimopt.solver.fsi import LBMEnvironment

    study = get_study(study_name)
    config = load_preset(study.preset).with_objective(study.objective)
    body, gait = config.configs(design)
    return LBMEnvironment(config.case, config.objective, spec, threads=threads, cycles=cycles).evaluate_one(body, gait)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("grid")
    ap.add_argument("mach", type=float, nargs="+")
    ap.add_argument("--best", type=int, default=1, help="how many of the grid's best evaluations")
    ap.add_argument("--design", action="append", default=[], help="NAME=VALUE,... of every free parameter")
    ap.add_argument("--cycles", type=int, default=None, help="periods from rest (default: the case's)")
    ap.add_argument("--workers", type=int, default=1, help="evaluations at a time, one process each")
    ap.add_argument("--workspace", default="studies")
    ap.add_argument("--threads", type=int, default=1, help="Taichi threads per evaluation")
    args = ap.parse_args()

    from swimopt.optim.paper_studies import get_study
    from swimopt.optim.store import Store
    from swimopt.optim.study import load_preset
    from swimopt.solver.lbm.gridconfig import load_grid_config

    if args.design:
        names = load_preset(get_study(args.study).preset).names
        best = []
        for k, text in enumerate(args.design):
            params = {n: float(v) for n, v in (item.split("=") for item in text.split(","))}
            best.append({"id": f"design {k + 1}", "params": params, "design": [params[n] for n in names]})
    else:
        events = [e for e in Store(args.workspace).events(args.study) if e.get("type") == "evaluation"
                  and e.get("fidelity") == args.grid and e.get("objective") is not None]
        best = sorted(events, key=lambda e: -e["objective"])[:args.best]
    base = load_grid_config(args.grid).to_dict()

    def line(event: dict, mach: float, spec: dict, metrics: dict, source: str) -> dict:
        return {"evaluation": event["id"], "source": source, "mach": mach, "tau": taus(spec),
                "params": event["params"], **{k: metrics.get(k) for k in KEYS}}

    rows = [] if args.design else [line(e, base["mach"], base, e["metrics"], "stored") for e in best]
    for row in rows:
        print(json.dumps(row), flush=True)
    specs = {m: {**base, "mach": m, "name": f"{args.grid}-mach-{m:g}"} for m in args.mach}
    tasks = [(e, m) for m in args.mach for e in best]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(args.workers, mp_context=context, max_tasks_per_child=1) as pool:
        futures = [pool.submit(run, args.study, e["design"], specs[m], args.threads, args.cycles) for e, m in tasks]
        for (e, m), future in zip(tasks, futures):
            row = line(e, m, specs[m], future.result(), "this run")
            rows.append(row)
            print(json.dumps(row), flush=True)

    if args.design:
        return
    stored_order = [e["id"] for e in best]
    for mach in [base["mach"], *args.mach]:
        these = [r for r in rows if r["mach"] == mach and r["efficiency"] is not None]
        order = [r["evaluation"] for r in sorted(these, key=lambda r: -r["efficiency"])]
        print(json.dumps({"mach": mach, "order": order, "stored_order": order == stored_order}), flush=True)


if __name__ == "__main__":
    main()
