"""What `--until-periodic` would have done to evaluations already run: their records hold the objective of every period
from rest, so the early stop (`swimopt.solver.periodic.PeriodicStop`, the rule the solver applies) can be replayed on
them without running anything.

    python docs/optimisation/periodic_stop.py TRANSFER.json [RECORD.json ...] [--json]
    python docs/optimisation/periodic_stop.py --store WORKSPACE/swimopt.db --fidelity coarse --objective efficiency

TRANSFER.json: the output of `swimopt bench transfer ... --json` (per-cycle objectives of every fluid evaluation);
RECORD.json: `swimopt evaluate ... --json` records (per_cycle), compared as one more set; `--store`: every
full-length evaluation of one fluid fidelity in a workspace's store (e.g. a study's search, read only). For every
setting (TOL, K = periods, MIN = min_cycles) and every set of distinct designs it reports the periods run (mean, and the
saving against the full runs), Spearman's rank correlation of the stopped objective with the full-length one, the
design best after the early stop (its full-length objective against the best one, and its rank there) and the
full-length rank of the five best designs after the early stop.
"""
import argparse
import json
import pathlib
import sqlite3
import sys

import numpy as np
from scipy.stats import spearmanr

from swimopt.solver.metrics import ObjectiveConfig
from swimopt.solver.periodic import PeriodicStop

SETTINGS = [PeriodicStop(tol, periods, 5) for tol in (0.003, 0.01, 0.02, 0.05) for periods in (1, 2, 3)]
TOP = 5


def transfer_sets(path):
    """Per seed: {design: per-period objectives} of every distinct fluid evaluation with per-period objectives."""
    result = json.loads(pathlib.Path(path).read_text())
    sets = {}
    for seed, data in result["seeds"].items():
        distinct = {}
        for run in data["runs"].values():
            for x, c in zip(run["designs"], run.get("cycle_objectives", [])):
                if c is not None and c[-1] is not None:
                    distinct[tuple(round(v, 12) for v in x)] = c
        sets[f"{result['preset']} {result['target_grid']}, seed {seed}"] = distinct
    return sets


def record_set(paths):
    """{design: per-period objectives} of `swimopt evaluate --json` records (the design: their A1.. parameters)."""
    distinct = {}
    for path in paths:
        record = json.loads(pathlib.Path(path).read_text())
        cycles = ObjectiveConfig(record["objective"]["kind"]).per_cycle(record)
        if cycles is not None and cycles[-1] is not None:
            distinct[tuple(record.get("design") or record["gait"]["amplitudes"])] = cycles
    return distinct


def store_set(db_path, fidelity, objective):
    """{design: per-period objectives} of the store's full-length (not early-stopped) `ok` evaluations on `fidelity`;
    the design is the gait's amplitudes and phases. The store is opened read only."""
    con = sqlite3.connect(f"file:{pathlib.Path(db_path).resolve()}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT gait, metrics FROM results WHERE fidelity = ? AND status = 'ok'", (fidelity,))
        distinct = {}
        for gait_json, metrics_json in rows:
            metrics, gait = json.loads(metrics_json), json.loads(gait_json)
            if metrics.get("until_periodic") is not None:
                continue
            cycles = ObjectiveConfig(objective).per_cycle(metrics)
            if cycles is not None and cycles[-1] is not None:
                distinct[tuple(gait["amplitudes"]) + tuple(gait["phases"])] = cycles
    finally:
        con.close()
    return distinct


def replay(distinct, rule):
    designs = list(distinct)
    full = np.array([distinct[d][-1] for d in designs], float)
    n = np.array([rule.stop_period(distinct[d]) for d in designs])
    stopped = np.array([np.nan if distinct[d][k - 1] is None else distinct[d][k - 1] for d, k in zip(designs, n)])
    ok = np.isfinite(stopped)
    full_rank = np.empty(len(full), int)
    full_rank[np.argsort(-full)] = np.arange(1, len(full) + 1)
    order = np.argsort(-np.where(ok, stopped, -np.inf))
    best = order[0]
    return {"rule": rule.to_dict(), "designs": len(designs), "mean_periods": float(n.mean()),
            "saving": float(1.0 - n.sum() / sum(len(distinct[d]) for d in designs)),
            "spearman": float(spearmanr(stopped[ok], full[ok])[0]),
            "best_design": list(designs[best]), "best_full_over_best": float(full[best] / full.max()),
            "best_full_rank": int(full_rank[best]), "top_full_ranks": [int(full_rank[i]) for i in order[:TOP]]}


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="*", help="TRANSFER.json, then RECORD.json files")
    parser.add_argument("--store", help="a workspace's swimopt.db: its evaluations on --fidelity as one set")
    parser.add_argument("--fidelity", default="default", help="the fluid fidelity taken from --store")
    parser.add_argument("--objective", default="efficiency", choices=("efficiency", "speed"))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    sets = transfer_sets(args.paths[0]) if args.paths else {}
    if len(args.paths) > 1:
        sets["fresh records"] = record_set(args.paths[1:])
    if args.store:
        sets[f"store, {args.fidelity}"] = store_set(args.store, args.fidelity, args.objective)
    if not sets:
        parser.error("give TRANSFER.json or --store")
    out = {name: [replay(distinct, rule) for rule in SETTINGS] for name, distinct in sets.items()}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    names = list(out)
    print("sets: " + "; ".join(f"{name} ({out[name][0]['designs']} distinct designs)" for name in names)
          + "; each cell lists them in that order\n")
    print(f"| TOL | K | MIN | mean periods | saving | Spearman | best after the stop: full / best (full rank) "
          f"| full ranks of the top {TOP} |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for i, rule in enumerate(SETTINGS):
        rows = [out[name][i] for name in names]
        cells = [" / ".join(f"{r['mean_periods']:.1f}" for r in rows),
                 " / ".join(f"{100 * r['saving']:.0f} %" for r in rows),
                 " / ".join(f"{r['spearman']:.3f}" for r in rows),
                 " / ".join(f"{r['best_full_over_best']:.4f} ({r['best_full_rank']})" for r in rows),
                 " / ".join(",".join(map(str, r["top_full_ranks"])) for r in rows)]
        print(f"| {rule.tol:g} | {rule.periods} | {rule.min_cycles} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
