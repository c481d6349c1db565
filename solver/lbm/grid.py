"""`NestedGrid`: the multi-level fluid on a `GridConfig`'s levels (geometry `layout.GridLayout`) that steps the
levels in their sub-cycles, keeps them consistent, follows the body and reports fields.

Level numbering: 0 is the coarsest. Level k + 1 lies inside level k with half its spacing and takes two
steps per step of level k (see `refinement.LevelCoupling` for the exchange). Inner levels' buffer rings are filled
from their parents before every step (`layout` describes the geometry).
"""
from __future__ import annotations

import os
import time
from dataclasses import replace
from typing import Sequence

import numpy as np
import taichi as ti

from ..errors import ConfigError, check_int, check_number
from .boundary import FarField, SpongeLayer
from .fluid import Fluid
from .gridconfig import Box, GridConfig, load_grid_config
from .layout import GridLayout
from .refinement import LevelCoupling
from .resample import level_fields, resample
from .window import BodyWindow, shift_levels


class NestedGrid:
    """Nested levels of `Fluid`, coarsest first, coupled by `refinement.LevelCoupling`, a far field on the
    coarsest level (`boundary.FarField`), and a body-following window (`window.BodyWindow`).

    config:       a `GridConfig`, a preset name (`coarse`, `default`, `paper`) or a JSON path.
    forcing:      "finest" (only the finest level reads a force field: the immersed boundary's), "all", "none".
    far_velocity: (ux, uy) of the far field, case units (default: at rest).

    One `step()` is one step of the coarsest level (`dt`, case units) and 2^k steps of level k:
    level k steps, then its child takes two steps with its ring filled from level k at t and t + 1/2, then
    the child is restricted onto level k. `before_finest(grid)`, if given, runs before every step of the
    finest level (the immersed boundary sets the force there, from `pulled_moments` of the current copy).

    Cell (i, j) of level k is centred at `level_origin(k) + (i + 1/2, j + 1/2) * dx_k` (physical, window
    offset included). Outputs (`level_fields`, `resample`) are numpy arrays in case units, indexed [i, j].
    """

    def __init__(self, config: GridConfig | str | os.PathLike, *, forcing: str = "finest",
                 far_velocity: Sequence[float] = (0.0, 0.0)):
        if not isinstance(config, GridConfig):
            config = load_grid_config(config)
        if forcing not in ("finest", "all", "none"):
            raise ConfigError("grid.forcing", forcing, "must be one of finest, all, none")
        self.config = config
        self.layout = GridLayout(config)
        n = len(self.layout)
        self.fluids = [Fluid(lay.nx, lay.ny, lay.tau, collision=config.collision,
                             forcing=forcing == "all" or (forcing == "finest" and lay.k == n - 1),
                             mach_limit=config.mach_limit) for lay in self.layout.levels]
        self.couplings = [LevelCoupling(self.fluids[k], self.fluids[k + 1], self.layout[k + 1]) for k in range(n - 1)]
        self.far_velocity = (check_number("grid.far_velocity[0]", far_velocity[0]),
                             check_number("grid.far_velocity[1]", far_velocity[1]))
        u0 = self.layout[0].units
        self.u_inf_lu = (u0.velocity_to_lu(self.far_velocity[0]), u0.velocity_to_lu(self.far_velocity[1]))
        fl0 = self.fluids[0]
        if config.far_field == "periodic":
            self.far_field = None
        elif config.far_field == "equilibrium":
            self.far_field = FarField(fl0, left="equilibrium", right="equilibrium", bottom="equilibrium",
                                      top="equilibrium", u_lu=self.u_inf_lu)
        else:  # zero_gradient
            self.far_field = FarField(fl0, left="outflow", right="outflow", bottom="outflow", top="outflow",
                                      u_lu=self.u_inf_lu, outflow="zero_gradient")
        ns = GridLayout.sponge_cells(config) if config.sponge_width > 0 else 0
        self.sponge = SpongeLayer(fl0, ns, u_lu=self.u_inf_lu) if ns > 0 else None
        self.window = BodyWindow(self.layout[0].dx, config.window_threshold)
        self.steps_done = 0
        self._timers: dict | None = None
        self.init_equilibrium()

    def set_far_velocity(self, u: Sequence[float]) -> None:
        """Far-field velocity (case units) of the equilibrium sides, the sponge and cells entering on shifts."""
        self.far_velocity = (check_number("grid.far_velocity[0]", u[0]), check_number("grid.far_velocity[1]", u[1]))
        u0 = self.layout[0].units
        self.u_inf_lu = (u0.velocity_to_lu(self.far_velocity[0]), u0.velocity_to_lu(self.far_velocity[1]))
        if self.far_field is not None:
            self.far_field.set_far_field(self.u_inf_lu)
        if self.sponge is not None:
            self.sponge.set_far_field(self.u_inf_lu)

    # ------------------------------------------------------------------ geometry

    @property
    def n_levels(self) -> int:
        return len(self.fluids)

    @property
    def finest(self):
        return self.fluids[-1]

    @property
    def dt(self) -> float:
        """Step of the coarsest level (one `step()`), case units."""
        return self.layout[0].units.dt

    @property
    def time(self) -> float:
        return self.steps_done * self.dt

    @property
    def offset(self) -> tuple[float, float]:
        """Total displacement of the window since the start (case units)."""
        return self.window.offset

    @property
    def window_anchor(self) -> tuple[float, float]:
        """Where the tracked point belongs (physical, moves with the window)."""
        a = self.config.window_anchor or self.layout[-1].box.centre
        return a[0] + self.offset[0], a[1] + self.offset[1]

    def units(self, k: int):
        return self.layout[k].units

    def level_origin(self, k: int) -> tuple[float, float]:
        """Physical lower-left corner of level k's array (window offset included), case units."""
        ox, oy = self.layout[k].origin
        return ox + self.offset[0], oy + self.offset[1]

    def level_box(self, k: int) -> Box:
        """Physical valid region of level k."""
        return self.layout[k].box.shifted(*self.offset)

    def cell_centres(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Physical x (nx,) and y (ny,) of level k's array cell centres."""
        lay = self.layout[k]
        ox, oy = self.level_origin(k)
        return ox + (np.arange(lay.nx) + 0.5) * lay.dx, oy + (np.arange(lay.ny) + 0.5) * lay.dx

    def describe(self) -> str:
        return self.layout.describe()

    # ------------------------------------------------------------------ state

    def init_equilibrium(self, rho: float = 1.0, u: Sequence[float] = (0.0, 0.0)) -> None:
        """Uniform equilibrium (case units) on every level; resets the step count (not the window)."""
        u_lu = tuple(self.layout[0].units.velocity_to_lu(float(v)) for v in u)
        for fl in self.fluids:
            fl.init_equilibrium(rho, u_lu)
        self._after_init()

    def reset(self) -> None:
        """Back to the state of a new grid on the same config and far velocity: every field as allocated, the
        window at its start, the uniform equilibrium at rest. Costs a few kernel launches where building the grid
        again instantiates and compiles every kernel (seconds); the evaluation environment reuses its grid so."""
        for fl in self.fluids:
            fl.clear()
        for c in self.couplings:
            c.clear()
        self.window = BodyWindow(self.layout[0].dx, self.config.window_threshold)
        self._timers = None
        self.init_equilibrium()

    def init_from(self, func) -> None:
        """Equilibrium of func(x, y) -> (rho, ux, uy) on every level (x, y: physical cell centres as (nx, ny)
        arrays, results broadcastable to them, case units)."""
        for k, fl in enumerate(self.fluids):
            x, y = self.cell_centres(k)
            X, Y = np.meshgrid(x, y, indexing="ij")
            rho, ux, uy = func(X, Y)
            units = self.layout[k].units
            u = np.stack(np.broadcast_arrays(units.velocity_to_lu(np.asarray(ux, dtype=float)),
                                             units.velocity_to_lu(np.asarray(uy, dtype=float))), axis=-1)
            fl.init_equilibrium(np.broadcast_to(np.asarray(rho, dtype=float), X.shape), u)
        self._after_init()

    def _after_init(self) -> None:
        self.steps_done = 0
        if self.far_field is not None:
            self.far_field.reset()
            self.far_field.apply()
        self.sync()

    def sync(self) -> None:
        """Make the levels consistent at the current time: restrict every level onto all the parent cells
        under it (finest first) and fill every inner level's buffer ring from its parent's current state, so
        outputs see the finest data everywhere and interpolated neighbours at level edges, not the periodic
        wrap. Does not change the dynamics: the coarse cells under a level are read only in the band that every
        step restricts anyway, and the ring fill is what the next step's first fill writes."""
        for k in range(len(self.couplings) - 1, -1, -1):
            self.couplings[k].restrict_all()
        for c in self.couplings:
            c.fill_ring(1.0)

    # ------------------------------------------------------------------ time stepping

    def step(self, n: int = 1, before_finest=None) -> None:
        """n steps of the coarsest level (2^k n steps of level k)."""
        for _ in range(check_int("grid.step n", n, lo=0)):
            self._advance(0, before_finest)
            self.steps_done += 1

    def _advance(self, k: int, hook) -> None:
        fl = self.fluids[k]
        if hook is not None and k == len(self.fluids) - 1:
            hook(self)
        t = self._timers
        if t is not None:
            ti.sync()
            t0 = time.perf_counter()
        fl.step(1)
        if k == 0:  # (the sponge, if any, acts inside the coarsest level's step)
            if self.far_field is not None:
                self.far_field.apply()
        if t is not None:
            ti.sync()
            t["level"][k] += time.perf_counter() - t0
        if k + 1 < len(self.fluids):
            c = self.couplings[k]
            for w in (0.0, 0.5):
                if t is not None:
                    t0 = time.perf_counter()
                c.fill_ring(w, full=w == 0.0, reuse_old=w > 0.0)  # the second reuses t_old's states
                if t is not None:
                    ti.sync()
                    t["coupling"] += time.perf_counter() - t0
                self._advance(k + 1, hook)
            if t is not None:
                t0 = time.perf_counter()
            c.restrict()
            if t is not None:
                ti.sync()
                t["coupling"] += time.perf_counter() - t0

    # ------------------------------------------------------------------ moving window

    def track(self, point: Sequence[float]) -> tuple[int, int]:
        """Follow `point` (physical, case units; e.g. the swimmer's centroid): if it is further than the
        config's window_threshold from `window_anchor` (along x or y), shift all levels by whole coarsest cells
        to bring the anchor onto it. Returns the shift done (coarsest cells, (0, 0) if none). Call between steps."""
        di, dj = self.window.shift_for(point, self.window_anchor)
        self.shift(di, dj)
        return di, dj

    def shift(self, di: int, dj: int) -> None:
        """Move the window by (di, dj) cells of the coarsest level (physical position += (di, dj) dx0)."""
        if not (di or dj):
            return
        for k in range(len(self.couplings) - 1, -1, -1):  # cells that come to lie in a band must be current
            self.couplings[k].restrict_all()
        shift_levels(self.fluids, self.couplings, di, dj, 1.0, self.u_inf_lu)
        self.window.record(di, dj)
        if self.far_field is not None:
            self.far_field.reset()
            self.far_field.apply()

    # ------------------------------------------------------------------ outputs

    def status(self):
        """The first failing level's `FluidStatus` (reason prefixed with the level), else the one with the
        highest Mach number."""
        worst = None
        for k, fl in enumerate(self.fluids):
            s = fl.status()
            if not s.ok:
                return replace(s, reason=f"level {k}: {s.reason}")
            if worst is None or s.mach_max > worst.mach_max:
                worst = s
        return worst

    def level_fields(self, k: int, *, sync: bool = True) -> dict:
        """Fields of level k's valid region, case units (`resample.level_fields`)."""
        return level_fields(self, k, sync=sync)

    def resample(self, field: str, box, shape: Sequence[int]) -> np.ndarray:
        """`field` sampled on a (nx, ny) = shape image of `box`, NaN outside every level (`resample.resample`)."""
        return resample(self, field, box, shape)
