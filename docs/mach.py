"""The lattice Mach number's effect on a study's best design: the same boxes and spacing, another Mach number.

    python docs/mach.py STUDY GRID MACH [MACH ...] [--workspace studies] [--threads 1]

Takes the best evaluation of STUDY's search on GRID from the workspace's store (its metrics at the grid's own Mach
number), evaluates the same design on GRID with each MACH instead (30 periods from rest, one evaluation each; fewer
time steps per period in proportion: dt = Ma dx / (sqrt(3) U_ref)) and prints one JSON line per run beside the
stored one: Mach number, the levels' tau, U_t, W_tot, W+, W-, F_eta, the last period's change, the wall time. A
developer's tool for docs/benchmarks.md; the runs are not stored.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

KEYS = ("speed", "work", "positive_work", "negative_work", "efficiency", "last_change", "wall_s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("grid")
    ap.add_argument("mach", type=float, nargs="+")
    ap.add_argument("--workspace", default="studies")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    from swimopt.optim.jobs.directory import best_by
    from swimopt.optim.paper_studies import get_study
    from swimopt.optim.store import Store
    from swimopt.optim.study import load_preset
    from swimopt.solver.fsi import LBMEnvironment
    from swimopt.solver.lbm.gridconfig import GridConfig, load_grid_config

    study = get_study(args.study)
    event = best_by(Store(args.workspace).events(study.name), "fidelity")[args.grid]
    config = load_preset(study.preset).with_objective(study.objective)
    body, gait = config.configs(event["design"])
    base = load_grid_config(args.grid)

    def line(grid: GridConfig, metrics: dict, source: str) -> str:
        taus = [round(grid.units(k).tau, 4) for k in range(grid.n_levels)]
        return json.dumps({"source": source, "mach": grid.mach, "tau": taus, "params": event["params"],
                           **{k: metrics.get(k) for k in KEYS}})

    print(line(base, event["metrics"], f"stored evaluation {event['id']}"), flush=True)
    for mach in args.mach:
        spec = {**base.to_dict(), "mach": mach, "name": f"{args.grid}-mach-{mach:g}"}
        grid = GridConfig.from_dict(spec)
        env = LBMEnvironment(config.case, config.objective, spec, threads=args.threads)
        print(line(grid, env.evaluate_one(body, gait), "this run"), flush=True)


if __name__ == "__main__":
    main()
