"""Figures of docs/optimisation.md from the JSON of `swimopt bench transfer ... --json` (SVG, no plotting library).

    python docs/optimisation/transfer_figures.py RESULT.json [PREFIX]

Writes, with P = PREFIX (default transfer_{cycles}cycles, the evaluations' length), per seed, docs/optimisation/P_s{seed}_convergence.svg
(best objective so far against the number of target (fluid) evaluations, one line per strategy, the 98 % level
dashed) and P_s{seed}_designs.svg (every fluid evaluation's design in the (A1, A2) plane over the feasible set
0 <= A2 <= A1 <= 1 of testA); with more than one seed also P_seeds_convergence.svg: per strategy, the mean over the
seeds of the best objective so far as a fraction of that seed's best (found by any strategy).

When the evaluations carry their per-period objectives (`cycle_objectives`), also P_periods.svg (the objective of
each strategy's best design over the periods from rest, as a fraction of its last period's) and P_short_vs_long.svg
(every distinct design's objective over period SHORT against over the last), and prints, as JSON, how a
SHORT-period task would have ranked the same evaluations (the rank correlation of the two objectives, the full
objective of the design best over period SHORT, the evaluations to 98 % per strategy with the period-SHORT objective
in place of the full one) and how periodic the last period is (relative change of the objective over it).
"""
import json
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "validation"))

from make_figures import svg_plot, svg_scatter  # noqa: E402

SHORT = 5  # the period of the reduced benchmark (5 cycles from rest)

LABELS = {"target": "PPO from a random policy", "ctl": "PPO with CTL", "cmaes": "CMA-ES (cold)",
          "cmaes-warm": "CMA-ES (warm start)"}


def best_so_far(objectives):
    vals = np.array([-np.inf if v is None else v for v in objectives], float)
    return np.maximum.accumulate(vals)


def main(path, prefix=None):
    result = json.loads(pathlib.Path(path).read_text())
    prefix = prefix or f"transfer_{result['cycles']}cycles"
    for seed, data in result["seeds"].items():
        series, groups = [], []
        for strategy, run in data["runs"].items():
            if not run["objectives"]:
                continue
            curve = best_so_far(run["objectives"])
            reached = run["evaluations_to_98"]
            label = f"{LABELS.get(strategy, strategy)}: 98 % after {reached if reached else '-'}"
            n = np.arange(1, len(curve) + 1)
            ok = np.isfinite(curve)  # before the first successful evaluation there is no best yet
            series.append((n[ok], curve[ok], label))
            designs = np.array(run["designs"], float)
            groups.append((designs[:, 0], designs[:, 1], f"{LABELS.get(strategy, strategy)} ({len(designs)})"))
        svg_plot(HERE / f"{prefix}_s{seed}_convergence.svg", series, xlabel="target (fluid) evaluations",
                 ylabel="best objective so far", title=f"{result['preset']}, {result['target_grid']} grid, "
                 f"{result['cycles']} cycles, seed {seed}", hlines=[(0.98 * data["best"], "98 % of the best")])
        svg_scatter(HERE / f"{prefix}_s{seed}_designs.svg", groups, xlabel="A1 (rad)", ylabel="A2 (rad)",
                    title=f"Sampled designs, seed {seed}", xlim=(0, 1), ylim=(0, 1),
                    outline=[(0, 0), (1, 0), (1, 1)])
    if len(result["seeds"]) > 1:
        seeds_figure(result, prefix)
    if any(c for d in result["seeds"].values() for r in d["runs"].values() for c in r.get("cycle_objectives", [])):
        print(json.dumps(periods_figures(result, prefix), indent=2))
    return 0


def seeds_figure(result, prefix):
    """Mean over seeds of best-so-far / the seed's best, per strategy, over the evaluations every seed ran."""
    series = []
    for strategy in LABELS:
        curves = [best_so_far(d["runs"][strategy]["objectives"]) / d["best"] for d in result["seeds"].values()
                  if d["runs"].get(strategy, {}).get("objectives")]
        if not curves:
            continue
        n = min(len(c) for c in curves)
        mean = np.mean([c[:n] for c in curves], axis=0)  # -inf until a seed has a first success
        ok = np.isfinite(mean)
        series.append((np.arange(1, n + 1)[ok], mean[ok], f"{LABELS[strategy]} ({len(curves)} seeds)"))
    svg_plot(HERE / f"{prefix}_seeds_convergence.svg", series, xlabel="target (fluid) evaluations",
             ylabel="best so far / the seed's best (mean over seeds)",
             title=f"{result['preset']}, {result['target_grid']} grid, {result['cycles']} cycles, "
             f"{len(result['seeds'])} seeds", hlines=[(0.98, "98 %")], ylim=(0.0, 1.02), legend_frac=0.55)


def spearman(a, b):
    """Spearman's rank correlation (no ties expected among distinct designs' objectives)."""
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def periods_figures(result, prefix):
    """The per-period objectives: how far from periodic the evaluations are after SHORT periods, and how a SHORT-period
    task would have ranked them."""
    from app.bench import evaluations_to

    stats, curves, groups = {"short_period": SHORT, "seeds": {}}, [], []
    for seed, data in result["seeds"].items():
        distinct = {}
        seed_stats = {}
        for strategy, run in data["runs"].items():
            cyc = [c for c in run.get("cycle_objectives", [])]
            short = [None if c is None or c[SHORT - 1] is None else c[SHORT - 1] for c in cyc]
            for x, c in zip(run["designs"], cyc):
                if c is not None and None not in (c[SHORT - 1], c[-2], c[-1]):
                    distinct[tuple(np.round(x, 12))] = (c[SHORT - 1], c[-1], strategy, abs(c[-1] - c[-2]) / abs(c[-1]))
            best_short = max((v for v in short if v is not None), default=None)
            seed_stats[strategy] = {"best_short": best_short, "short_objectives": short}
            if run["objectives"] and any(c for c in cyc):
                k = int(np.nanargmax([-np.inf if v is None else v for v in run["objectives"]]))
                if cyc[k] is not None:
                    c = np.array(cyc[k], float)
                    curves.append((np.arange(1, len(c) + 1), c / c[-1], f"{LABELS.get(strategy, strategy)}, seed {seed}"))
        best = max(v for s_ in seed_stats.values() for v in s_["short_objectives"] if v is not None)
        for s_ in seed_stats.values():
            s_["evaluations_to_98_short"] = evaluations_to(s_.pop("short_objectives"), 0.98 * best)
        pairs = np.array([v[:2] for v in distinct.values()], float)
        top_short = max(distinct.values(), key=lambda v: v[0])
        stats["seeds"][seed] = {"distinct_designs": len(distinct), "spearman_short_vs_full": spearman(pairs[:, 0], pairs[:, 1]),
                                "full_objective_of_the_short_best": top_short[1] / data["best"],
                                "last_period_change": {"median": float(np.median([v[3] for v in distinct.values()])),
                                                       "max": float(max(v[3] for v in distinct.values()))},
                                "strategies": seed_stats}
        for strategy in LABELS:
            pts = np.array([v[:2] for v in distinct.values() if v[2] == strategy], float).reshape(-1, 2)
            if len(pts):
                groups.append((pts[:, 0], pts[:, 1], f"{LABELS[strategy]}, seed {seed} ({len(pts)})"))
    svg_plot(HERE / f"{prefix}_periods.svg", curves, xlabel="period from rest",
             ylabel="objective over that period / over the last", title="Best design of each strategy: approach to "
             "the periodic regime", hlines=[(1.0, "periodic value")], legend_frac=0.55)
    allp = np.concatenate([g[0] for g in groups] + [g[1] for g in groups])
    lim = (0.0, 1.05 * float(allp.max()))
    svg_scatter(HERE / f"{prefix}_short_vs_long.svg", groups, xlabel=f"objective over period {SHORT}",
                ylabel=f"objective over period {result['cycles']}", title="Every distinct fluid evaluation",
                xlim=lim, ylim=lim, outline=[(lim[0], lim[0]), (lim[1], lim[1])])
    return stats


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
