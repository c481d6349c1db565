"""Figures and the progress table of docs/studies.md, from a studies workspace (matplotlib).

    python docs/studies/figures.py [--workspace studies] [--out docs/studies]

For every study with a search in the workspace: `<name>-convergence.png`, one panel per fidelity of its search
(surrogate, coarse, default): the objective of every evaluation against the fluid (or surrogate) evaluation count,
each update's mean and the best so far; failed evaluations are marked apart at the bottom of the panel; and
`<name>-joint-power.png`, the power of each hinge and P_tot over the last period of the best design on each fluid
grid, of the design the verification took when it is not the search's own, and of the optimum verified on `paper`
(from the evaluation's record, in 1/2 rho U_ref^2 (2a)^2 per period T: the area under P_tot is W_tot). Prints the rows of the progress table (evaluations per fidelity, best so far on each).

    python docs/studies/figures.py --snapshots default [--cycles 30] [--threads 1] [--study ref3-efficiency]

also draws `<name>-vorticity-<grid>.png`: the vorticity around the best design of the search on that grid (or the
design its verification took, when another job or a verification's neighbour found a better one) and around the
surrogate's best design, each swimming `--cycles` periods from rest in the fluid on that grid, at the middle and
the end of the last period. Each run is made once and its two frames kept in the study's job directory
(`snapshots/`, the evaluation's frame files); a later call draws from them, until the solver's source changes
(the run is then made again).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swimopt.app.recording import VORTICITY_RANGE, load_frame  # noqa: E402
from swimopt.optim.backends import FrameWriter  # noqa: E402
from swimopt.optim.jobs.directory import best_by  # noqa: E402
from swimopt.optim.paper_studies import STUDIES, search_progress, verified_design_kind  # noqa: E402
from swimopt.optim.store import DB_NAME, Store, solver_fingerprint  # noqa: E402
from swimopt.optim.study import load_preset  # noqa: E402
from swimopt.optim.verify import read_verification  # noqa: E402
from swimopt.solver.metrics import power_integrals  # noqa: E402

OBJECTIVE_LABEL = {"efficiency": "F_eta = E_k / W_tot", "speed": "F_U (W_target = 24)"}
OBJECTIVE_SYMBOL = {"efficiency": "F_eta", "speed": "F_U"}


def axis_floor(values: np.ndarray, penalised: np.ndarray) -> float:
    """The lowest objective a convergence panel shows: all of them, unless some carry the speed score's work
    penalty (F_U below U_t: W_tot > W_target) and lie below the rest by more than a tenth of the rest's range
    (they reach -10^3 where the others are about 1); those are drawn at the floor and counted."""
    if values.size == 0:
        return -np.inf
    rest = values[~penalised] if (~penalised).any() else values
    floor = rest.min() - 0.1 * (np.ptp(rest) or abs(rest.min()) or 1.0)
    return float(floor) if values.min() < floor else float(values.min())


def convergence_figure(name: str, objective: str, events: list[dict], path: Path) -> Path | None:
    evaluations = [e for e in events if e.get("type") == "evaluation"]
    fidelities = list(dict.fromkeys(e["fidelity"] for e in evaluations))
    if not fidelities:
        return None
    fig, axes = plt.subplots(1, len(fidelities), figsize=(4.2 * len(fidelities), 3.6), constrained_layout=True,
                             squeeze=False)
    for ax, fidelity in zip(axes[0], fidelities):
        mine = [e for e in evaluations if e["fidelity"] == fidelity]
        n = np.arange(1, len(mine) + 1)
        value = np.array([np.nan if e["objective"] is None else e["objective"] for e in mine], dtype=float)
        ok = np.array([e["metrics"].get("status") == "ok" and e["objective"] is not None for e in mine])
        speed = np.array([e["metrics"].get("speed", np.nan) for e in mine], dtype=float)
        penalised = ok & (objective == "speed") & (value < speed - 1e-12)
        floor = axis_floor(value[ok], penalised[ok])
        shown = ok & (value >= floor)
        ax.scatter(n[shown], value[shown], s=8, alpha=0.5, color="tab:blue", label="evaluation")
        if (ok & ~shown).any():  # speed scores under the work penalty: down to -10^3
            ax.scatter(n[ok & ~shown], np.full((ok & ~shown).sum(), floor), marker="v", color="tab:purple", s=14,
                       alpha=0.6, label=f"W_tot > W_target, F_U below the axis ({(ok & ~shown).sum()})")
        best = np.fmax.accumulate(np.where(ok, value, -np.inf))
        ax.plot(n, np.where(best >= floor, best, np.nan), color="tab:red", linewidth=1.5, label="best so far")
        updates = sorted({e["update"] for e in mine})
        means = np.array([np.nanmean(np.where(ok, value, np.nan)[[e["update"] == u for e in mine]])
                          for u in updates])
        ends = np.array([max(i + 1 for i, e in enumerate(mine) if e["update"] == u) for u in updates])
        ax.plot(ends, np.where(means >= floor, means, np.nan), color="0.3", linewidth=1.0, marker="o",
                markersize=2.5, label="update mean" + (" (where above)" if (means < floor).any() else ""))
        if (~ok).any():
            low = floor if ok.any() else 0.0
            ax.scatter(n[~ok], np.full((~ok).sum(), low), marker="x", color="0.5", s=14, label="failed")
        ax.set(title=f"{fidelity}: {len(mine)} evaluation{'s' * (len(mine) != 1)}, "
                     f"{len(updates)} update{'s' * (len(updates) != 1)}",
               xlabel=f"{fidelity} evaluations", ylabel=OBJECTIVE_LABEL.get(objective, objective))
        ax.grid(True, color="0.9")
        ax.legend(fontsize=8, frameon=False, loc="best")
    fig.suptitle(f"{name}: the search so far")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def params_text(params: dict[str, float], per_line: int = 3) -> str:
    """The free parameters, `per_line` to a line (eq5 has 7, var3 6 with L2)."""
    items = [f"{k} = {v:.3f}" for k, v in params.items()]
    return "\n".join(", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line))


def verified_elsewhere(events: list[dict], verification: dict | None) -> dict | None:
    """The design the verification took on the search's grid, as an evaluation of the study (`id`, `design`,
    `params`, `metrics`, `fidelity`, `source`: where it came from, and `again`: whether it is the search's own best
    evaluated again), when it is not the search's own best there as the search recorded it (another job's
    evaluation, an earlier verification's neighbour, or the search's best evaluated again by the verification's
    solver); else None."""
    if verification is None or verification["search"]["status"] != "ok":
        return None
    grid = verification["search"]["grid"]
    own = best_by(events, "fidelity").get(grid)
    kind = verified_design_kind(verification, own)
    if kind is None:
        return None
    again = kind == "again"
    found = verification.get("found_by")
    if again:
        source = f"evaluation {own['id']} again, current solver"
    elif found is None:
        source = "a verification's neighbour"
    else:
        source = f"evaluation {found['evaluation']} of {found['job']}"
    key = hashlib.sha1(json.dumps(verification["design"]).encode()).hexdigest()[:10]
    return {"id": f"design-{key}", "design": verification["design"], "params": verification["params"],
            "metrics": verification["search"]["metrics"], "fidelity": grid, "source": source, "again": again}


def joint_power_figure(study, events: list[dict], path: Path, verification: dict | None = None) -> Path | None:
    """Hinge powers tau_i dq_i/dt and P_tot over the last period of the best design on each fluid grid, of the
    design the verification took when it is another (`verified_elsewhere`), and of the optimum re-evaluated on the
    verification's grid (`verification`: the study's verification.json)."""
    panels = [(f"{f}: evaluation {e['id']}", e["design"], e["params"], e["metrics"])
              for f, e in best_by(events, "fidelity").items() if f != "surrogate" and e["metrics"].get("joint_power")]
    other = verified_elsewhere(events, verification)
    if other is not None and other["metrics"].get("joint_power"):
        title = other["source"] if other["again"] else f"the store's best, {other['source']}"
        panels.append((f"{other['fidelity']}: {title}", other["design"],
                       other["params"], other["metrics"]))
    if verification and verification["verify"] and verification["verify"]["metrics"].get("joint_power"):
        panels.append((f"{verification['verify']['grid']}: the {verification['search']['grid']} optimum verified",
                       verification["design"], verification["params"], verification["verify"]["metrics"]))
    if not panels:
        return None
    config = load_preset(study.preset).with_objective(study.objective)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.4), constrained_layout=True,
                             squeeze=False, sharey=True)
    for ax, (title, design, params, m) in zip(axes[0], panels):
        _, gait = config.configs(design)
        t = np.asarray(m["times"], float)
        phase = (t - t[0]) / gait.period
        scale = gait.period / config.case.energy_unit  # power in 1/2 rho U_ref^2 (2a)^2 per period
        power = np.asarray(m["joint_power"], float) * scale
        for i in range(power.shape[1]):
            ax.plot(phase, power[:, i], linewidth=1.2, label=f"hinge {i + 1}")
        ax.plot(phase, power.sum(1), color="k", linewidth=1.8, label="P_tot")
        ax.axhline(0.0, color="0.6", linewidth=0.8)
        params = params_text(params)
        ax.set(title=f"{title}\n{params}", xlabel="t / T over the last period",
               ylabel="power (1/2 rho U_ref^2 (2a)^2 per T)")
        hinge_work = power_integrals(power.T, phase[1] - phase[0], periodic=False)["net_work"]  # t_0..t_N, uniform
        per_hinge = ", ".join(f"{w:.3g}" for w in hinge_work)
        ax.text(0.02, 0.03, f"W_tot = {m['work']:.3g}, W+ = {m['positive_work']:.3g}, W- = {m['negative_work']:.3g}"
                f"\nper hinge: {per_hinge}", transform=ax.transAxes, fontsize=8)
        ax.grid(True, color="0.9")
        ax.legend(fontsize=8, frameon=False, loc="upper right")
    fig.suptitle(f"{study.name}: joint power of the best design so far")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def snapshot_frames(study, event: dict, grid: str, cache: Path, cycles: int,
                    threads: int | None) -> tuple[list[dict], dict]:
    """Frames at the middle and the end of the last of `cycles` periods of `event`'s design swimming from rest on
    `grid`, and the run's record (`record.json`: its status, objective and solver): computed once (one fluid
    evaluation), then read from `cache` while the solver is the one that made them."""
    directory = cache / f"{grid}-{cycles}-evaluation-{event['id']}"
    done = directory / "record.json"
    solver = solver_fingerprint()
    if not done.exists() or json.loads(done.read_text()).get("solver") != solver:
        import shutil

        from swimopt.solver.fsi import LBMEnvironment

        shutil.rmtree(directory, ignore_errors=True)  # an interrupted run's frames
        config = load_preset(study.preset).with_objective(study.objective)
        body, gait = config.configs(event["design"])
        writer = FrameWriter(directory, period=gait.period, cycles=cycles)
        last = (cycles - 0.75) * gait.period  # the frames come every half period, give or take a step
        env = LBMEnvironment(config.case, config.objective, grid, cycles=cycles, threads=threads)
        record = env.evaluate_one(body, gait, on_frame=lambda f: writer(f) if f["t"] >= last else None,
                                  frames_per_cycle=2)
        ok = record.get("status") == "ok"
        done.write_text(json.dumps({"evaluation": event["id"], "fidelity": event["fidelity"], "grid": grid,
                                    "status": record.get("status"), "objective": config.objective.value(record)
                                    if ok else None, "solver": solver}))
    return [load_frame(p) for p in sorted(directory.glob("*/[0-9]*.npz"))], json.loads(done.read_text())


def vorticity_figure(study, events: list[dict], grid: str, cache: Path, path: Path, cycles: int = 30,
                     threads: int | None = None, verification: dict | None = None) -> Path | None:
    """Vorticity around the study's optimum on `grid` (the best design of the search there, or the design the
    verification took, `verified_elsewhere`) and the surrogate's best, both swimming in the fluid on `grid`."""
    best = best_by(events, "fidelity")
    other = verified_elsewhere(events, verification)
    if other is not None and other["fidelity"] == grid:
        best[grid] = other
    rows = [(f"best on {f} ({best[f].get('source') or 'evaluation ' + str(best[f]['id'])})", best[f])
            for f in (grid, "surrogate") if f in best]
    if not rows:
        return None
    u_ref = load_preset(study.preset).case.u_ref
    fig, axes = plt.subplots(len(rows), 2, figsize=(8.4, 4.4 * len(rows)), constrained_layout=True, squeeze=False)
    image = None
    for ax_row, (label, event) in zip(axes, rows):
        frames, run = snapshot_frames(study, event, grid, cache, cycles, threads)
        for ax, frame in zip(ax_row, frames[-2:]):
            (x0, x1), (y0, y1) = frame["box"]["x"], frame["box"]["y"]
            omega = np.asarray(frame["vorticity"], dtype=np.float32).T / u_ref  # [i, j] -> rows of y
            image = ax.imshow(omega, origin="lower", extent=(x0, x1, y0, y1), cmap="RdBu_r",
                              vmin=-VORTICITY_RANGE, vmax=VORTICITY_RANGE)
            for outline in frame["outlines"]:
                ax.fill(outline[:, 0], outline[:, 1], color="0.25", linewidth=0)
            mid = np.asarray(frame["midline"])
            ax.plot(mid[:, 0], mid[:, 1], color="w", linewidth=0.8, marker="o", markersize=2)
            ax.set(xlim=(x0, x1), ylim=(y0, y1), aspect="equal", xlabel="x (2a)", ylabel="y (2a)",
                   title=f"t / T = {frame['t'] / frame['period']:.2f}")
            ax.text(0.02, 0.98, params_text(event["params"]),
                    transform=ax.transAxes, fontsize=7, color="k", va="top")
        value = "failed" if run["objective"] is None else f"{run['objective']:.4g}"
        ax_row[0].set_ylabel(f"{label}\n{OBJECTIVE_SYMBOL[study.objective]} here: {value}\ny (2a)")
    fig.colorbar(image, ax=axes, shrink=0.6, label="vorticity (U_ref / 2a)")
    fig.suptitle(f"{study.name}: swimming in the fluid on {grid}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workspace", default="studies")
    parser.add_argument("--out", default=str(Path(__file__).parent))
    parser.add_argument("--snapshots", metavar="GRID", help="also the vorticity snapshots on this fluid grid")
    parser.add_argument("--cycles", type=int, default=30, help="periods from rest of the snapshot runs (default 30)")
    parser.add_argument("--threads", type=int, help="threads of the snapshot runs (default all cores)")
    parser.add_argument("--study", action="append", choices=[s.name for s in STUDIES],
                        help="only this study (repeatable; default every study with a search in the workspace)")
    args = parser.parse_args()
    workspace = Path(args.workspace)
    if not (workspace / DB_NAME).exists():
        raise SystemExit(f"{workspace} holds no studies store ({DB_NAME})")
    store = Store(workspace, readonly=True)
    day = _dt.date.today().isoformat()
    try:
        for study in STUDIES:
            if args.study and study.name not in args.study:
                continue
            progress = search_progress(store, study)
            if progress is None:
                continue
            events = store.events(study.name)
            figure = convergence_figure(study.name, study.objective, events,
                                        Path(args.out) / f"{study.name}-convergence.png")
            checked = read_verification(workspace / study.name)
            verification = None if checked is None or checked["verify"] is None else checked  # not verified yet
            power = joint_power_figure(study, events, Path(args.out) / f"{study.name}-joint-power.png", checked)
            done = dict(progress["evaluations"])
            if verification:  # the optimum once on the verification's grid, outside the search's own evaluations
                grid = verification["verify"]["grid"]
                done[grid] = done.get(grid, 0) + 1
            counts = " / ".join(str(done.get(f, 0)) for f in ("surrogate", study.middle_grid, study.target_grid,
                                                             study.verify_grid))
            best = "; ".join(f"{f} {b['objective']:.4g} at " + ", ".join(f"{k} = {v:.3f}" for k, v in b["params"].items())
                             for f, b in progress["best"].items())
            if verification:
                best += (f"; {verification['verify']['grid']} {verification['verify']['objective']:.4g} "
                         f"(the {verification['search']['grid']} optimum verified)")
            print(f"| {day} | `{study.name}` ({progress['status']}, phase {progress['phase']}) | {counts} | {best} |")
            snapshots = None
            if args.snapshots:
                snapshots = vorticity_figure(study, events, args.snapshots, workspace / study.name / "snapshots",
                                             Path(args.out) / f"{study.name}-vorticity-{args.snapshots}.png",
                                             args.cycles, args.threads, checked)
            for path in (figure, power, snapshots):
                if path:
                    print(f"  figure: {path}")
    finally:
        store.close()


if __name__ == "__main__":
    main()
