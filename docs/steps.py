"""Fixed work for back-to-back timing of two checkouts: a process to be timed from outside as a whole.

    python docs/steps.py coupled GRID N        # ref3's sample gait, N coarse steps on GRID, the window following
    python docs/steps.py fluid NX NY N [force] # one periodic level of NX x NY cells, N steps (with a force field)
    python docs/steps.py evaluations GRID N C  # N evaluations of ref3's sample gait, C periods each, in one
                                               # fluid environment (as a worker of a job runs them)

One Taichi thread. `coupled` prints the links' final states, the hinge torques and the window shifts (two
checkouts that compute the same thing print the same line), then the time per coarse step of the stepping alone
(after 4 warm-up steps); `fluid` prints the MLUPS of its stepping alone, per wall and per CPU second. Time whole
processes, alternating the two checkouts, e.g. with `/usr/bin/time -f "%U %S"` or hyperfine; docs/benchmarks.md
quotes the ratios of CPU seconds pair by pair. `evaluations` prints each evaluation's CPU and wall seconds and its
speed (the first pays for Taichi's compilation, the next ones for whatever a worker redoes per evaluation). A
developer's tool.
"""
import os
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # one line of output to compare


def coupled(grid_name: str, n: int) -> None:
    import taichi as ti

    from swimopt.assets import EXAMPLES_DIR
    from swimopt.optim.gaitfile import GaitFile
    from swimopt.solver.fsi import SwimmerRun
    from swimopt.solver.lbm.grid import NestedGrid

    gait_file = GaitFile.read(EXAMPLES_DIR / "ref3_sample.json")
    grid = NestedGrid(grid_name)
    run = SwimmerRun(gait_file.body, gait_file.gait, grid)

    def steps(count: int) -> None:
        for _ in range(count):
            grid.step(1, before_finest=run.before_finest)
            grid.track(run.centroid())
        ti.sync()

    warm = min(4, n)
    steps(warm)  # compiles every kernel of the step
    t0, c0 = time.perf_counter(), time.process_time()
    steps(n - warm)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(repr(run.states.tolist()), run.tau.tolist(), grid.window.shifts)
    if n > warm:
        print(f"{wall / (n - warm) * 1e3:.2f} ms per coarse step (wall), {cpu / (n - warm) * 1e3:.2f} ms CPU, "
              f"after {warm} warm-up steps")


def fluid(nx: int, ny: int, n: int, force: bool) -> None:
    import taichi as ti

    from swimopt.solver.lbm.fluid import Fluid

    fl = Fluid(nx, ny, 0.526, forcing=force)
    fl.step(4)  # compiles the step kernel
    ti.sync()
    t0, c0 = time.perf_counter(), time.process_time()
    fl.step(n)
    ti.sync()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"{nx * ny * n / wall / 1e6:.1f} MLUPS per wall second, {nx * ny * n / cpu / 1e6:.1f} per CPU second")


def evaluations(grid_name: str, n: int, cycles: int) -> None:
    from swimopt.assets import EXAMPLES_DIR
    from swimopt.optim.gaitfile import GaitFile
    from swimopt.optim.study import load_preset
    from swimopt.solver.fsi import LBMEnvironment

    study = load_preset("ref3")
    gait_file = GaitFile.read(EXAMPLES_DIR / "ref3_sample.json")
    env = LBMEnvironment(study.case, study.objective, grid=grid_name, cycles=cycles, threads=1)
    for k in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        record = env.evaluate_one(gait_file.body, gait_file.gait)
        print(f"evaluation {k + 1}: {time.process_time() - c0:.2f} s CPU, {time.perf_counter() - t0:.2f} s wall, "
              f"speed {record['speed']!r}")


if __name__ == "__main__":
    from swimopt.solver.lbm.runtime import init_taichi

    init_taichi(1)
    what, args = sys.argv[1], sys.argv[2:]
    if what == "coupled":
        coupled(args[0], int(args[1]))
    elif what == "fluid":
        fluid(int(args[0]), int(args[1]), int(args[2]), len(args) > 3 and args[3] == "force")
    elif what == "evaluations":
        evaluations(args[0], int(args[1]), int(args[2]))
    else:
        raise SystemExit(__doc__)
