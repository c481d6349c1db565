"""Throughput of the production step kernel (`bench_periodic`) and of a nested grid (`bench_levels`): million
lattice-cell updates per second (MLUPS).

`bench_periodic` uses whatever `ti.init` the caller made (the CLI's `swimopt bench lbm`), e.g.

    python -c "import taichi as ti; ti.init(arch=ti.cpu, cpu_max_num_threads=2, log_level=ti.WARN);
               from swimopt.solver.lbm.bench import bench_periodic; print(bench_periodic())"

(fast_math is Taichi's default and stays on; storage is f32 whatever default_fp is).
"""

import os
import time

import numpy as np
import taichi as ti

from ..errors import check_int
from .fluid import Fluid
from .grid import NestedGrid
from .gridconfig import GridConfig
from .launch import Launcher


def _threads() -> int:
    try:
        return int(ti.lang.impl.current_cfg().cpu_max_num_threads)
    except Exception:  # pragma: no cover - Taichi internals moved
        return -1


def bench_periodic(n: int = 1024, steps: int = 200, collision: str = "bgk", forcing: bool = True,
                   tau: float = 0.6, warmup: int = 10) -> dict:
    """Periodic n x n box with a small shear wave and a uniform force; returns MLUPS with warm-up excluded."""
    n = check_int("bench.n", n, lo=16)
    steps = check_int("bench.steps", steps, lo=1)
    ny = n - n % 8
    fl = Fluid(n, ny, tau, collision=collision, forcing=forcing)
    y = (np.arange(ny) + 0.5) / ny
    u = np.zeros((n, ny, 2), dtype=np.float32)
    u[..., 0] = 0.02 * np.sin(2 * np.pi * y)[None, :]
    if forcing:
        fl.set_force_lu(1e-7, 0.0)
    fl.init_equilibrium(1.0, u)
    fl.step(warmup)  # compiles both ping-pong instances
    ti.sync()
    chunks = max(1, min(5, steps // 20))
    sizes = [steps * (c + 1) // chunks - steps * c // chunks for c in range(chunks)]
    walls, cpus = [], []
    for k in sizes:
        t0, c0 = time.perf_counter(), time.process_time()
        fl.step(k)
        ti.sync()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    seconds, cpu_seconds = sum(walls), sum(cpus)
    cells = n * ny
    threads = _threads()
    status = fl.status()
    return dict(mlups=cells * steps / seconds / 1e6, n=n, ny=ny, steps=steps, threads=threads,
                seconds=seconds, collision=collision, forcing=forcing,
                mlups_best_chunk=max(cells * k / w for k, w in zip(sizes, walls)) / 1e6,
                # CPU time of this process: with 1 thread, robust against other programs on the machine
                mlups_per_cpu_second=cells * steps / cpu_seconds / 1e6 if cpu_seconds > 0 else float("nan"),
                ok=status.ok)


@ti.data_oriented
class _StreamCopy:
    """The memory traffic of one step of an n x n `Fluid` without its arithmetic: read the 9 population vectors and
    the 2 force vectors of every 8 cells, write 9 vectors (the same fields, shapes and padding as `Fluid`)."""

    def __init__(self, fluid: Fluid):
        self.fluid = fluid

    @ti.kernel
    def copy(self, p: ti.i32):
        q = 1 - p
        f = ti.static(self.fluid.f)
        force = ti.static(self.fluid.force_lu)
        for jj, i in ti.ndrange(self.fluid.m, self.fluid.nx):
            bias = force[0, jj, i] + force[1, jj, i]
            for a in ti.static(range(9)):
                f[q, a, jj, i] = f[p, a, jj, i] + bias


def bench_bandwidth(n: int = 1024, steps: int = 200, warmup: int = 10) -> dict:
    """The bandwidth bound of the step kernel on this machine: cells per second of a pure copy with the step's
    traffic (80 bytes per cell read or written, 36 of them written), same layout, same threads."""
    n = check_int("bench.n", n, lo=16)
    steps = check_int("bench.steps", steps, lo=1)
    ny = n - n % 8
    fl = Fluid(n, ny, 0.6)
    fl.clear_force()
    kernel = _StreamCopy(fl)
    for k in range(warmup):
        kernel.copy(k % 2)
    ti.sync()
    t0 = time.perf_counter()
    for k in range(steps):
        kernel.copy(k % 2)
    ti.sync()
    seconds = time.perf_counter() - t0
    cells = n * ny * steps
    return dict(copy_mlups=cells / seconds / 1e6, bandwidth_gbs=cells * 80 / seconds / 1e9, n=n, ny=ny,
                steps=steps, threads=_threads(), bytes_per_cell=80)


@ti.data_oriented
class _Launches:
    """Three kernels over 300 floats (a few hundred immersed-boundary markers): the cost of a launch, of a parallel
    loop and of the same loop run serially, which decides how the small kernels of a coupled step are written."""

    def __init__(self, n: int = 300):
        self.x = ti.field(ti.f32, shape=n)

    @ti.kernel
    def empty(self):
        self.x[0] = 1.0

    @ti.kernel
    def parallel(self):
        for i in range(self.x.shape[0]):
            self.x[i] += 1.0

    @ti.kernel
    def serial(self):  # the form of the immersed boundary's kernels: one serial outer iteration
        ti.loop_config(serialize=True)
        for _ in range(1):
            for i in range(self.x.shape[0]):
                self.x[i] += 1.0

    @ti.kernel
    def with_args(self, p: ti.i32, first: ti.i32, slots: ti.i32, n: ti.i32, w: ti.f32, flag: ti.template(),
                  out: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        """The argument list of the coupled step's kernels (ints, a float, a variant flag, a result array)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            if ti.static(flag):
                out[0, 0] = w * (p + first + slots + n)


def bench_launch(repeat: int = 2000) -> dict:
    """Microseconds per call of `_Launches`' kernels (Python call included), with the caller's threads; `args_us`
    and `args_launcher_us`: a kernel with the coupled step's kind of arguments, called as Taichi does it and through
    `launch.Launcher` (what the solver's hot kernels use)."""
    repeat = check_int("bench.repeat", repeat, lo=10)
    k = _Launches()
    out = {"threads": _threads(), "repeat": repeat}
    result = np.zeros((1, 1), dtype=np.float32)
    fast = Launcher(k, "with_args")
    calls = {"empty": k.empty, "parallel": k.parallel, "serial": k.serial,
             "args": lambda: k.with_args(0, 1, 2, 3, 0.5, True, result),
             "args_launcher": lambda: fast(0, 1, 2, 3, 0.5, True, result)}
    for name, fn in calls.items():
        fn()
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        ti.sync()
        out[f"{name}_us"] = (time.perf_counter() - t0) / repeat * 1e6
    return out


@ti.data_oriented
class _LoopSpread:
    """A top-level loop of n iterations of equal arithmetic (no memory traffic): how many cores the CPU backend puts
    on it, from the process CPU time over the wall time."""

    def __init__(self):
        self.x = ti.field(ti.f32, shape=1 << 16)

    @ti.kernel
    def run(self, n: ti.i32, work: ti.i32):
        for j in range(n):
            v = self.x[j % (1 << 16)]
            for _ in range(work):
                v = v * 0.9999 + 0.0001
            self.x[j % (1 << 16)] = v


def bench_loop_spread(items=(64, 128, 512, 1024, 2048, 8192), total_work: int = 200_000_000) -> dict:
    """Cores used (CPU seconds / wall seconds) by a loop of n iterations, for each n in `items`, each call doing
    `total_work` multiply-adds in all (about 0.1-0.3 s)."""
    k = _LoopSpread()
    k.run(8, 8)
    ti.sync()
    out = {"threads": _threads(), "cores_used": {}}
    for n in items:
        n = check_int("bench.items", n, lo=1)
        t0, c0 = time.perf_counter(), time.process_time()
        k.run(n, max(1, total_work // n))
        ti.sync()
        out["cores_used"][str(n)] = (time.process_time() - c0) / (time.perf_counter() - t0)
    return out


def bench_levels(preset: GridConfig | str | os.PathLike = "coarse", steps: int = 20, warmup: int = 2) -> dict:
    """Throughput of a nested grid (uses whatever `ti.init` the caller made): `steps` coarse steps after
    `warmup`. Returns per level (cells, steps per coarse step, seconds in its step kernel + far field, MLUPS)
    and totals: seconds per coarse step, MLUPS over all cell updates, seconds in the coupling stages."""
    steps = check_int("bench.steps", steps, lo=1)
    grid = NestedGrid(preset)
    cfg = grid.config
    xc, yc = grid.level_box(grid.n_levels - 1).centre
    r0 = 4 * cfg.finest_dx * 8

    def vortex(x, y):  # a weak Gaussian vortex at the finest level's centre: nothing is trivially zero
        r2 = (x - xc) ** 2 + (y - yc) ** 2
        g = 0.5 * cfg.u_ref * np.exp(-r2 / (2 * r0 * r0))
        return 1.0, -(y - yc) / r0 * g, (x - xc) / r0 * g

    grid.init_from(vortex)
    grid.step(warmup)
    n = grid.n_levels
    grid._timers = {"level": [0.0] * n, "coupling": 0.0}
    ti.sync()
    t0 = time.perf_counter()
    grid.step(steps)
    ti.sync()
    total = time.perf_counter() - t0
    timers, grid._timers = grid._timers, None
    levels = []
    updates = 0
    for k, lay in enumerate(grid.layout.levels):
        sub = 2 ** k
        updates += lay.cells * sub * steps
        sec = timers["level"][k]
        levels.append(dict(level=k, nx=lay.nx, ny=lay.ny, cells=lay.cells, dx=lay.dx, tau=lay.tau,
                           steps_per_coarse_step=sub, seconds=sec,
                           mlups=lay.cells * sub * steps / sec / 1e6 if sec > 0 else float("nan")))
    threads = _threads()
    return dict(preset=cfg.name, levels=levels, steps=steps, seconds=total, seconds_per_coarse_step=total / steps,
                mlups=updates / total / 1e6, coupling_seconds=timers["coupling"], threads=threads,
                ok=grid.status().ok)
