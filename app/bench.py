"""Benchmarks (`swimopt bench ...`): throughput figures measured on this machine, never asserted by tests."""
from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from swimopt.optim.study import load_preset
from swimopt.solver.errors import ConfigError
from swimopt.solver.metrics import last_period_change
from swimopt.solver.surrogate import SurrogateEnvironment


def bench_surrogate(batch: int = 4096, repeat: int = 5, presets: tuple[str, ...] = ("ref3", "eq5"),
                    seed: int = 0) -> dict:
    """Gaits per second of the batched surrogate (one period each, torques and work included), best of `repeat`.

    Random feasible gaits of each preset are evaluated in one batch through `evaluate_arrays` (the vectorised path the
    optimiser uses); numpy runs this on one core.
    """
    rng = np.random.default_rng(seed)
    out: dict = {"batch": batch, "repeat": repeat, "samples_per_period": None, "results": {}}
    for name in presets:
        study = load_preset(name)
        feasible = study.feasible_set()
        weights = rng.dirichlet(np.ones(len(feasible.vertices)), size=batch)
        pairs = [study.configs(x) for x in weights @ feasible.vertices]
        env = SurrogateEnvironment(study.case, study.objective)
        out["samples_per_period"] = env.samples
        bodies, gaits = [p[0] for p in pairs], [p[1] for p in pairs]
        env.evaluate_arrays(bodies[:64], gaits[:64])  # warm-up
        best = float("inf")
        for _ in range(repeat):
            start = time.perf_counter()
            env.evaluate_arrays(bodies, gaits)
            best = min(best, time.perf_counter() - start)
        out["results"][name] = {"links": study.body.n_links, "gaits_per_s": batch / best, "seconds": best}
    return out


def bench_lbm(n: int = 1024, steps: int = 200, threads: int | None = None) -> dict:
    """MLUPS of the fluid solver's step kernel (f32, BGK with Guo forcing) on a periodic n x n box, one level; the
    same with the immersed boundary on and for the three levels of the `default` grid.

    Also the bandwidth bound measured in the same run (`solver.lbm.bench.bench_bandwidth`: a copy with the step's
    80 bytes per cell, same layout and threads) and the fraction of it reached, the fraction of the bound estimated
    for this machine (about 500 MLUPS per core: ~36 GB/s at 72 bytes per cell and step), and the ratio to lbmpy's
    generated C with OpenMP (about 470 MLUPS f32 on two cores, measured on this project's 2-core machine). `launch`: the cost
    of a kernel launch, of a small parallel loop and of the same loop serialised (why the coupled step's small
    kernels run serially); `loop_spread`: the cores a loop of n iterations gets (why the step loops over row and
    column chunks)."""
    import os

    from swimopt.solver.lbm.bench import bench_bandwidth, bench_launch, bench_loop_spread, bench_periodic
    from swimopt.solver.lbm.bench import bench_levels
    from swimopt.solver.lbm.runtime import init_taichi

    threads = init_taichi(threads)
    out = {"threads": threads, "periodic": bench_periodic(n=n, steps=steps, collision="bgk", forcing=True),
           "bandwidth": bench_bandwidth(n=n, steps=steps), "ibm": bench_ibm(n=n, steps=steps),
           "levels": bench_levels("default", steps=max(2, steps // 20)), "launch": bench_launch(),
           "loop_spread": bench_loop_spread()}
    mlups = out["periodic"]["mlups"]
    out["mlups"] = mlups
    out["measured_bound_fraction"] = mlups / out["bandwidth"]["copy_mlups"]
    out["bandwidth_fraction"] = mlups / (QUOTED_BOUND_MLUPS_PER_CORE * min(threads, os.cpu_count() or 1))
    return out


def bench_ibm(n: int = 1024, steps: int = 200, warmup: int = 5) -> dict:
    """MLUPS of the periodic n x n box with the immersed boundary on: a 3-link swimmer (2a = 1, 2b = 0.1 at the
    paper's finest dx = 0.01, so 100 cells per link) forced every step (4 multi-direct forcing passes)."""
    import time

    import taichi as ti

    from swimopt.solver.body import BodyConfig
    from swimopt.solver.lbm.fluid import Fluid
    from swimopt.solver.lbm.ibm import ImmersedBoundary
    from swimopt.solver.units import LatticeUnits

    units = LatticeUnits.build(dx=0.01, nu=2e-4, u_ref=0.02, mach=0.03)
    ny = n - n % 8
    fluid = Fluid(n, ny, units.tau)
    fluid.init_equilibrium(1.0, (0.0, 0.0))
    body = BodyConfig()
    poses = body.link_poses(np.array([0.5, -0.4]), head=(n * 0.01 / 2, ny * 0.01 / 2 + 1.5, -np.pi / 2))
    ibm = ImmersedBoundary(fluid, units, [(a, body.b) for a in body.a], measure_slip=False)
    states = np.concatenate([poses, np.tile([0.0, 0.01, 0.0], (len(poses), 1))], axis=1)

    def one() -> None:
        ibm.apply(states)
        fluid.step(1)

    for _ in range(warmup):
        one()
    ti.sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        one()
    ti.sync()
    seconds = time.perf_counter() - t0
    return {"mlups": n * ny * steps / seconds / 1e6, "n": n, "steps": steps, "seconds": seconds,
            "markers": ibm.n_markers, "iterations": ibm.iterations}


def bench_evaluate(grid: str = "coarse", cycles: int = 30, threads: int | None = None) -> dict:
    """Wall time of one 3-link evaluation (ref3's sample gait) on `grid` for `cycles` periods, with the shares of
    LBM, IBM, dynamics and Python overhead; `projected_30_cycles_s` scales a shorter run linearly (stated)."""
    from swimopt.optim.gaitfile import GaitFile
    from swimopt.assets import EXAMPLES_DIR
    from swimopt.optim.study import load_preset
    from swimopt.solver.fsi import LBMEnvironment

    study = load_preset("ref3")
    gait_file = GaitFile.read(EXAMPLES_DIR / "ref3_sample.json")
    env = LBMEnvironment(study.case, study.objective, grid=grid, cycles=cycles, threads=threads)
    record = env.evaluate_one(gait_file.body, gait_file.gait)
    timers = dict(record.get("timers") or {})
    total = timers.get("total", record["wall_s"])
    shares = {k: timers.get(k, 0.0) / total for k in ("lbm", "ibm", "dynamics")} if total else {}
    shares["python_and_other"] = max(0.0, 1.0 - sum(shares.values()))
    out = {"grid": grid, "cycles": cycles, "status": record["status"], "reason": record["reason"],
           "wall_s": record["wall_s"], "shares": shares, "speed": record.get("speed"), "work": record.get("work")}
    out["seconds_per_period"] = record["wall_s"] / cycles
    out["projected_30_cycles_s"] = record["wall_s"] * 30 / cycles
    out["projected"] = cycles != 30
    import os

    out["core_minutes_30_cycles"] = out["projected_30_cycles_s"] * min(threads or os.cpu_count() or 1, os.cpu_count() or 1) / 60
    return out


TRANSFER_STRATEGIES = ("target", "ctl", "cmaes", "cmaes-warm")


def bench_transfer(preset: str = "testA", target_grid: str = "coarse", seeds: int = 3, out: str = "runs/bench-transfer",
                   cycles: int | None = None, target_updates: int = 30, workers: int | None = None,
                   progress: Callable[[str], None] | None = None,
                   strategies: Sequence[str] = TRANSFER_STRATEGIES) -> dict:
    """Appendix C: per seed, PPO from a random policy on the target task, PPO with controlled transfer learning,
    and CMA-ES cold and warm-started, with the same population; for each, the number of target (fluid)
    evaluations needed to reach 98 % of the best objective any of them found for that seed, and the wall time.

    `cycles` shortens every fluid evaluation (default: the preset's 30; say so when quoting the figures). All jobs
    share one workspace, so an evaluation repeated by two strategies is computed once (each still counts it).
    `cycle_objectives` lists, per evaluation, its objective over every period from rest (None for records stored
    before the solver reported them); with them, `evaluations_to_98_periodic` counts the same way with evaluations
    not periodic to PERIODIC_TOL (objective still changing over the last period) counted as failed, and
    `summary.periodic` averages those counts. `progress` receives a line at the start and as each job ends.
    `strategies`: a subset of TRANSFER_STRATEGIES, run in that order (the 98 % level is then that of the best
    among them)."""
    from dataclasses import replace
    from pathlib import Path

    from swimopt.optim.jobs import JobSpec, read_history, run_job
    from swimopt.solver.case import CaseConfig

    unknown = [name for name in strategies if name not in TRANSFER_STRATEGIES]
    if unknown or not strategies:
        raise ConfigError("strategies", ",".join(strategies), f"must be one or more of {', '.join(TRANSFER_STRATEGIES)}")
    strategies = [name for name in TRANSFER_STRATEGIES if name in strategies]
    study = load_preset(preset)
    if cycles is not None:
        study = replace(study, case=CaseConfig(**{**study.case.to_dict(), "cycles": cycles}))
    root = Path(out)
    if progress is not None:
        progress(f"jobs in {root} (follow them with: swimopt jobs --workspace {root})")
    result: dict = {"preset": preset, "target_grid": target_grid, "cycles": study.case.cycles,
                    "population": study.parallel_envs, "target_updates": target_updates, "strategies": strategies,
                    "seeds": {}}
    for seed in range(seeds):
        runs = {}
        for strategy in strategies:
            spec = JobSpec(study=study, strategy=strategy, target_grid=target_grid, seed=seed,
                           target_updates=target_updates, workers=workers, record_frames=False)
            start = time.perf_counter()
            job = run_job(spec, root / f"{strategy}-s{seed}", overwrite=True)
            events = [e for e in read_history(job.out_dir) if e["type"] == "evaluation" and e["phase"] == "target"]
            runs[strategy] = {"objectives": [e["objective"] for e in events], "wall_s": time.perf_counter() - start,
                              "status": job.status, "designs": [e["design"] for e in events],
                              "cycle_objectives": [study.objective.per_cycle(e["metrics"]) for e in events]}
            if progress is not None:
                run = runs[strategy]
                best = max((v for v in run["objectives"] if v is not None), default=None)
                progress(f"seed {seed} {strategy}: {job.status}, {len(run['objectives'])} fluid evaluations, best "
                         f"{'-' if best is None else f'{best:.5g}'}, {run['wall_s']:.0f} s")
            if job.status in ("cancelled", "interrupted"):  # SIGTERM or Ctrl-C: stop the benchmark, not just the job
                result["stopped"] = f"job {strategy}-s{seed} {job.status}; rerun the same command to continue " \
                                    f"(its evaluations are in {root}'s store)"
                break
        if "stopped" in result:
            break
        result["seeds"][seed] = _seed_counts(runs)
    result["summary"] = _transfer_summary(result["seeds"])
    result["summary"]["periodic"] = (_transfer_summary(result["seeds"], "evaluations_to_98_periodic")
                                     if all(s["best_periodic"] is not None for s in result["seeds"].values()) else None)
    return result


def _seed_counts(runs: dict) -> dict:
    """Per strategy: evaluations to 98 % of the best any strategy found; with per-period objectives, the same with
    the evaluations not periodic to PERIODIC_TOL counted as failed (their objective is a transient's)."""
    best = max((v for r in runs.values() for v in r["objectives"] if v is not None), default=None)
    periodic = {name: periodic_objectives(r) for name, r in runs.items()}
    for name, r in runs.items():
        r["not_periodic"] = None if periodic[name] is None else \
            sum(v is not None and p is None for v, p in zip(r["objectives"], periodic[name]))
    have = all(v is not None for v in periodic.values())
    best_periodic = max((v for o in periodic.values() for v in o if v is not None), default=None) if have else None
    for name, r in runs.items():
        r["evaluations_to_98"] = evaluations_to(r["objectives"], 0.98 * best) if best is not None else None
        r["evaluations_to_98_periodic"] = (evaluations_to(periodic[name], 0.98 * best_periodic)
                                           if best_periodic is not None else None)
        r["target_evaluations"] = len(r["objectives"])
        r["best"] = max((v for v in r["objectives"] if v is not None), default=None)
    return {"best": best, "best_periodic": best_periodic, "runs": runs}


PERIODIC_TOL = 0.05  # an evaluation whose objective changes by more over its last period is not yet periodic


def periodic_objectives(run: dict) -> list[float | None] | None:
    """A strategy's objectives with the evaluations not periodic to PERIODIC_TOL as failures (None); None when a
    successful evaluation has no per-period objectives (the surrogate, records stored before the solver kept them)."""
    changes = [last_period_change(c) for c in run["cycle_objectives"]]
    if any(c is None for c, v in zip(changes, run["objectives"]) if v is not None):
        return None
    return [v if c is not None and c <= PERIODIC_TOL else None for v, c in zip(run["objectives"], changes)]


def evaluations_to(objectives, level: float) -> int | None:
    best = float("-inf")
    for k, v in enumerate(objectives, start=1):
        if v is not None:
            best = max(best, v)
        if best >= level:
            return k
    return None


def _transfer_summary(seeds: dict, key: str = "evaluations_to_98") -> dict:
    """Mean evaluations to 98 % per strategy (over the seeds where it got there) and CTL's saving over PPO."""
    out: dict = {}
    for strategy in TRANSFER_STRATEGIES:
        counts = [s["runs"][strategy][key] for s in seeds.values() if strategy in s["runs"]]
        if not counts:
            continue
        reached = [c for c in counts if c is not None]
        out[strategy] = {"mean_evaluations_to_98": float(np.mean(reached)) if reached else None,
                         "reached": f"{len(reached)}/{len(counts)}"}
    ppo, ctl = (out.get(name, {}).get("mean_evaluations_to_98") for name in ("target", "ctl"))
    out["ctl_saving_vs_target"] = None if not (ppo and ctl) else 1.0 - ctl / ppo
    return out


QUOTED_BOUND_MLUPS_PER_CORE = 500.0  # the bound estimated for the 2-core machine: ~36 GB/s / 72 B per cell update


def bench_job(preset: str = "testA", population: int = 8, updates: int = 200, seed: int = 0) -> dict:
    """Wall time of a surrogate job of `population` x `updates` evaluations (the phase runs its whole budget), in a
    fresh temporary workspace, and how the job spent it (`JobResult.seconds`: the optimiser's ask/tell, the
    evaluations with their store lookups and writes, the bookkeeping of events, checkpoints and files). The one-time
    start-up of the process's optimiser libraries (`warmup_s`) is measured apart, before the job."""
    import tempfile
    from pathlib import Path

    from swimopt.optim.jobs import JobSpec, run_job
    from swimopt.optim.optimizer import start_optimizer

    study = load_preset(preset)
    spec = JobSpec(study=study, strategy="source", population=population, updates=updates, spread_tol=0.0, seed=seed)
    start = time.perf_counter()  # once per process, not per job: torch's optimiser machinery loads on first use
    warm = start_optimizer("ppo", study.feasible_set(), population, seed)
    warm.tell(warm.ask(), list(range(population)))
    warmup_s = time.perf_counter() - start
    with tempfile.TemporaryDirectory(prefix="swimopt-bench-job-") as workspace:
        start = time.perf_counter()
        result = run_job(spec, Path(workspace) / "job")
        wall = time.perf_counter() - start
    n = sum(result.evaluations.values())
    return {"preset": preset, "population": population, "updates": result.updates, "evaluations": n,
            "status": result.status, "wall_s": wall, "evaluations_per_s": n / wall, "seconds": result.seconds,
            "warmup_s": warmup_s, "target_s": 10.0}


def bench_explorer(seconds: float = 30.0, settle_s: float = 15.0) -> dict:
    """What the explorer costs while nothing moves: its page open in headless Chromium (WebGL in software, as on a
    machine without a GPU), the animation paused, no job running. Once the page shows its panel, and `settle_s`
    later, the CPU seconds per wall second over `seconds` of the browser's processes and of the server (this
    process)."""
    import tempfile

    import psutil

    from swimopt.app.browser import chromium
    from swimopt.app.recording import free_port
    from swimopt.app.ui import ExplorerApp

    def cpu(processes) -> float:
        total = 0.0
        for proc in processes:
            try:
                t = proc.cpu_times()
                total += t.user + t.system
            except psutil.Error:  # a renderer that ended meanwhile
                pass
        return total

    with tempfile.TemporaryDirectory(prefix="swimopt-bench-explorer-") as workspace, \
            ExplorerApp(port=free_port("127.0.0.1"), workspace=workspace, animate=False) as app:
        driver = chromium()
        panel = lambda: "Start from" in (driver.execute_script("return document.body.innerText") or "")  # noqa: E731
        try:
            driver.get(app.url)
            deadline = time.perf_counter() + 120.0
            while not panel() and time.perf_counter() < deadline:
                time.sleep(0.25)
            time.sleep(settle_s)
            browser = psutil.Process(driver.service.process.pid)
            server = psutil.Process()
            procs = [browser, *browser.children(recursive=True)]
            b0, s0, t0 = cpu(procs), cpu([server]), time.perf_counter()
            time.sleep(seconds)
            b1, s1, t1 = cpu(procs), cpu([server]), time.perf_counter()
            loaded = panel()
        finally:
            driver.quit()
    return {"seconds": t1 - t0, "browser_cores": (b1 - b0) / (t1 - t0), "server_cores": (s1 - s0) / (t1 - t0),
            "page_loaded": loaded, "webgl": "software (headless Chromium, SwiftShader)"}
