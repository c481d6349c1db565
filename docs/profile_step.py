"""Where a coupled step's time goes: per-kernel wall time of `n` coarse steps of ref3's sample gait on a grid preset.

    python docs/profile_step.py [GRID] [N] [THREADS]   # default: default 50, all cores

Every Taichi kernel call is followed by a sync and timed (so the sum is a little above a plain run's time); the
table lists calls and milliseconds per coarse step, heaviest first. A developer's tool for docs/benchmarks.md.
"""
import collections
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def main(grid_name: str = "default", n: int = 50, threads: int | None = None) -> None:
    from swimopt.solver.lbm.runtime import init_taichi

    init_taichi(threads)
    import taichi as ti
    from taichi.lang import kernel_impl

    from swimopt.optim.gaitfile import GaitFile
    from swimopt.assets import EXAMPLES_DIR
    from swimopt.solver.fsi import SwimmerRun
    from swimopt.solver.lbm.grid import NestedGrid
    from swimopt.solver.lbm.launch import Launcher

    gait_file = GaitFile.read(EXAMPLES_DIR / "ref3_sample.json")
    grid = NestedGrid(grid_name)
    run = SwimmerRun(gait_file.body, gait_file.gait, grid)
    grid.step(2, before_finest=run.before_finest)  # compile
    ti.sync()
    stats = collections.defaultdict(lambda: [0, 0.0])
    call = kernel_impl.Kernel.__call__
    launch = Launcher.__call__

    def timed(original, name_of):
        def wrapper(self, *args, **kwargs):
            t0 = time.perf_counter()
            out = original(self, *args, **kwargs)
            ti.sync()
            entry = stats[name_of(self)]
            entry[0] += 1
            entry[1] += time.perf_counter() - t0
            return out
        return wrapper

    # the hot kernels go through `Launcher` (solver/lbm/launch.py), the others through Taichi's own call
    kernel_impl.Kernel.__call__ = timed(call, lambda k: k.func.__qualname__)
    Launcher.__call__ = timed(launch, lambda launcher: launcher._kernel.func.__qualname__)
    t0 = time.perf_counter()
    for _ in range(n):
        grid.step(1, before_finest=run.before_finest)
        grid.track(run.centroid())
    total = (time.perf_counter() - t0) / n * 1e3
    kernel_impl.Kernel.__call__ = call
    Launcher.__call__ = launch
    print(f"{grid_name}: {total:.2f} ms per coarse step ({n} steps, a sync after every kernel)")
    for name, (count, seconds) in sorted(stats.items(), key=lambda kv: -kv[1][1]):
        print(f"  {name:45s} {count / n:5.1f} calls {seconds / n * 1e3:7.2f} ms")
    rest = total - sum(seconds for _, seconds in stats.values()) / n * 1e3
    print(f"  {'outside kernels (Python, dynamics)':45s} {'':11s} {rest:7.2f} ms")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "default", int(sys.argv[2]) if len(sys.argv) > 2 else 50,
         int(sys.argv[3]) if len(sys.argv) > 3 else None)
