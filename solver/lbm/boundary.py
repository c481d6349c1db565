"""Far-field boundaries for a non-periodic box, acting on a `Fluid`'s stored populations.

The fused step kernel of `Fluid` is periodic in x (and in y without walls). A non-periodic box is made by
using the outermost layer of cells on a chosen side as *boundary cells*: after every step their stored
(post-collision) populations f*(t + 1) are overwritten, so the next step's pull streaming brings the
prescribed values into the first interior layer. Whatever the step kernel computed in a boundary cell
(from the periodic wrap) is discarded; the interior never pulls from across the wrap because the
boundary layer sits in between. The physical box is therefore the cell centres of the boundary layers,
x from 1/2 to nx - 1/2 (lattice units), and only the populations that stream inwards matter.

Order per time step:  `ImmersedBoundary.apply` -> `Fluid.step(1)` -> `FarField.apply()`;
call `apply()` once after `Fluid.init_equilibrium` as well (it is idempotent for equilibrium sides).

Kinds of side (one kernel each; the equilibrium sides share one launch):

- "equilibrium": f* = f_eq(rho_inf, u_inf), the far-field stream (inflow) or, with u_inf = 0, the
  quiescent far field. Fixes velocity and density; reflects part of an outgoing acoustic wave.
- "velocity": velocity inflow by non-equilibrium extrapolation (Guo, Zheng & Shi 2002, Chin. Phys. 11,
  366): f* = f_eq(rho_n, u_inf) + (f*_n - f_eq(rho_n, u_n)), n the inward neighbour. The velocity is
  imposed, the density floats with the interior (pressure waves and the pressure built up by the
  flow's resistance are not pinned to 1, unlike "equilibrium", which fixes rho = 1 and so imposes only a
  mixture of velocity and pressure: in a channel it delivers less than the prescribed flux).
- "outflow": zero-gradient, f*(boundary) = f*(first interior cell) of the same step, or convective,
  f*_new(b) = (f*_old(b) + U f*_new(b - n)) / (1 + U), the implicit upwind form of
  d f / dt + U d f / dn = 0 with the far-field normal speed U (the old value is the other A-B copy, which
  still holds the previous state). `outflow="convective"` is the default (measured in
  tests/lbm/test_boundary.py: it returns less of a vortex leaving the box than zero-gradient).
- "wall": a resting no-slip wall by half-way bounce-back on the face between the boundary layer and the
  first interior layer: every population a that the step pulls from a boundary cell into an interior
  cell x gets f*_opp(a)(x) of the same step, the population x sent towards the wall (the rule `Fluid`
  applies at its own walls). The fluid's box then ends on that face, one cell inside the array (x = 1 on
  the left, x = nx - 1 on the right); closes a channel (`Fluid(walls=True)`) at its ends.
- "periodic": nothing is done (the side wraps to the opposite one, which must then be periodic too).

Corners belong to two sides: outflow sides are written first, then velocity sides, then walls,
equilibrium sides last, so an equilibrium side owns its corners.

With `Fluid(walls=True)` the bottom and top are the fluid's own no-slip walls; only "periodic" is
allowed there. Everything here is in lattice units.
"""
import numpy as np
import taichi as ti

from ..errors import ConfigError, check_number
from .equilibrium import feq
from .fluid import LANES, Fluid
from .launch import Launcher
from .lattice import EX, EY, OPP, Q, W

SIDES = ("left", "right", "bottom", "top")
KINDS = ("equilibrium", "velocity", "outflow", "wall", "periodic")
OUTFLOWS = ("convective", "zero_gradient")
_NORMAL = {"left": (-1, 0), "right": (1, 0), "bottom": (0, -1), "top": (0, 1)}  # outward


@ti.data_oriented
class FarField:
    """Boundary cells on the sides of a `Fluid` (see the module docstring).

    fluid:      the `Fluid` whose stored populations are overwritten.
    left/right/bottom/top: "equilibrium", "velocity", "outflow", "wall" or "periodic".
    u_lu, rho_lu: the far-field velocity and density of the equilibrium sides (lattice units).
    outflow:    "convective" or "zero_gradient" for the outflow sides.
    u_conv_lu:  convection speed of the convective outflow; default: the far-field velocity's outward
                normal component on that side (zero-gradient where that is <= 0).
    """

    def __init__(self, fluid: Fluid, *, left: str = "equilibrium", right: str = "outflow",
                 bottom: str = "equilibrium", top: str = "equilibrium", u_lu=(0.0, 0.0), rho_lu: float = 1.0,
                 outflow: str = "convective", u_conv_lu: float | None = None):
        self.fluid = fluid
        kinds = {"left": left, "right": right, "bottom": bottom, "top": top}
        for side, kind in kinds.items():
            if kind not in KINDS:
                raise ConfigError(f"boundary.{side}", kind, f"must be one of {', '.join(KINDS)}")
            if fluid.walls and side in ("bottom", "top") and kind != "periodic":
                raise ConfigError(f"boundary.{side}", kind,
                                  "the fluid has no-slip walls at the bottom and top; use 'periodic' (= leave them)")
        for a, b in (("left", "right"), ("bottom", "top")):
            if (kinds[a] == "periodic") != (kinds[b] == "periodic"):
                raise ConfigError(f"boundary.{a}/{b}", (kinds[a], kinds[b]),
                                  "a periodic side needs a periodic opposite side")
        if outflow not in OUTFLOWS:
            raise ConfigError("boundary.outflow", outflow, f"must be one of {', '.join(OUTFLOWS)}")
        self.kinds = kinds
        self.outflow = outflow
        self.u_conv_lu = None if u_conv_lu is None else check_number("boundary.u_conv_lu", u_conv_lu, lo=0.0, hi=1.0)
        self.set_far_field(u_lu, rho_lu)
        self._primed = False  # the convective outflow needs an old value: zero-gradient on the first call
        self._launch_equilibrium_sides = Launcher(self, "_equilibrium_sides")

    def set_far_field(self, u_lu, rho_lu: float = 1.0) -> None:
        """Velocity and density of the equilibrium sides (lattice units)."""
        ux, uy = (float(v) for v in u_lu)
        if not (np.isfinite(ux) and np.isfinite(uy)) or ux * ux + uy * uy > 0.3 ** 2 / 3.0:
            raise ConfigError("boundary.u_lu", (ux, uy), "must be finite with lattice Mach number <= 0.3")
        self.u_lu = (ux, uy)
        self.rho_lu = check_number("boundary.rho_lu", rho_lu, lo=0.0, lo_open=True)

    @classmethod
    def quiescent(cls, fluid: Fluid, rho_lu: float = 1.0) -> "FarField":
        """Fluid at rest on all four sides (the coarsest level of a nested grid)."""
        return cls(fluid, left="equilibrium", right="equilibrium", bottom="equilibrium", top="equilibrium",
                   u_lu=(0.0, 0.0), rho_lu=rho_lu)

    @classmethod
    def stream(cls, fluid: Fluid, u_lu, *, outflow: str = "convective", inflow: str = "equilibrium") -> "FarField":
        """Uniform stream u_lu entering on the left, top and bottom (`inflow`: "equilibrium" or "velocity");
        outflow on the right."""
        return cls(fluid, left=inflow, right="outflow", bottom=inflow, top=inflow, u_lu=u_lu, outflow=outflow)

    # ------------------------------------------------------------------ per step

    def apply(self) -> None:
        """Overwrite the boundary cells of the fluid's current state (call after every `Fluid.step`)."""
        p = self.fluid.parity
        for side, kind in self.kinds.items():
            if kind != "outflow":
                continue
            s, n = SIDES.index(side), self._length(side)
            lam = self._conv_speed(side)
            if self.outflow == "convective" and lam > 0.0 and self._primed:
                self._outflow_convective(p, s, n, lam)
            else:
                self._outflow_zero_gradient(p, s, n)
        for side, kind in self.kinds.items():
            if kind == "velocity":
                self._velocity_side(p, SIDES.index(side), self._length(side), *self.u_lu)
        for side, kind in self.kinds.items():
            if kind == "wall":
                self._wall_side(p, SIDES.index(side), self._length(side))
        mask = sum(1 << SIDES.index(side) for side, kind in self.kinds.items() if kind == "equilibrium")
        if mask:
            self._launch_equilibrium_sides(p, mask, self.rho_lu, *self.u_lu)
        self._primed = True

    def reset(self) -> None:
        """Forget the previous state (after `Fluid.init_equilibrium` or `set_populations`)."""
        self._primed = False

    # ------------------------------------------------------------------ helpers

    def _length(self, side: str) -> int:
        return self.fluid.ny if side in ("left", "right") else self.fluid.nx

    def _conv_speed(self, side: str) -> float:
        if self.u_conv_lu is not None:
            return self.u_conv_lu
        nx, ny = _NORMAL[side]
        return max(0.0, nx * self.u_lu[0] + ny * self.u_lu[1])

    @ti.func
    def _cell(self, side, s):
        """Boundary cell number s along `side` and its inward neighbour."""
        nx, ny = ti.static(self.fluid.nx, self.fluid.ny)
        i, j, ii, jj = 0, s, 1, s  # left
        if side == 1:  # right
            i, j, ii, jj = nx - 1, s, nx - 2, s
        elif side == 2:  # bottom
            i, j, ii, jj = s, 0, s, 1
        elif side == 3:  # top
            i, j, ii, jj = s, ny - 1, s, ny - 2
        return i, j, ii, jj

    @ti.kernel
    def _equilibrium_sides(self, p: ti.i32, mask: ti.i32, rho: ti.f32, ux: ti.f32, uy: ti.f32):
        """Every side whose bit (1 << SIDES index) is set in `mask`, in one launch."""
        ti.loop_config(serialize=True)  # a few hundred cells a side, cheaper than a parallel launch
        for side in range(4):
            if mask & (1 << side):
                n = ti.static(self.fluid.ny) if side < 2 else ti.static(self.fluid.nx)
                for s in range(n):
                    i, j, _ii, _jj = self._cell(side, s)
                    for a in ti.static(range(Q)):
                        self.fluid.store_pop(p, a, i, j, feq(a, rho, ux, uy) - ti.static(W[a]))

    @ti.kernel
    def _velocity_side(self, p: ti.i32, side: ti.i32, n: ti.i32, ux: ti.f32, uy: ti.f32):
        ti.loop_config(serialize=True)  # one side: a few hundred cells, cheaper than a parallel launch
        for s in range(n):
            i, j, ii, jj = self._cell(side, s)
            rho, jx, jy = self.fluid.cell_moments(p, ii, jj)
            vx = jx / rho
            vy = jy / rho
            for a in ti.static(range(Q)):
                neq = self.fluid.stored_pop(p, a, ii, jj) + ti.static(W[a]) - feq(a, rho, vx, vy)
                self.fluid.store_pop(p, a, i, j, feq(a, rho, ux, uy) + neq - ti.static(W[a]))

    @ti.kernel
    def _wall_side(self, p: ti.i32, side: ti.i32, n: ti.i32):
        """Half-way bounce-back: boundary cell c holds, for each population a that points into the box, the
        population opp(a) that its puller c + e_a sent towards the wall."""
        ti.loop_config(serialize=True)  # one side: a few hundred cells, cheaper than a parallel launch
        nx, ny = ti.static(self.fluid.nx, self.fluid.ny)
        for s in range(n):
            i, j, ii, jj = self._cell(side, s)
            for a in ti.static(range(Q)):
                if ti.static(EX[a] != 0 or EY[a] != 0):
                    pi, pj = i + ti.static(EX[a]), j + ti.static(EY[a])
                    inward = (ii - i) * ti.static(EX[a]) + (jj - j) * ti.static(EY[a]) > 0
                    if inward and 0 <= pi < nx and 0 <= pj < ny:
                        self.fluid.store_pop(p, a, i, j, self.fluid.stored_pop(p, ti.static(OPP[a]), pi, pj))

    @ti.kernel
    def _outflow_zero_gradient(self, p: ti.i32, side: ti.i32, n: ti.i32):
        ti.loop_config(serialize=True)  # one side: a few hundred cells, cheaper than a parallel launch
        for s in range(n):
            i, j, ii, jj = self._cell(side, s)
            for a in ti.static(range(Q)):
                self.fluid.store_pop(p, a, i, j, self.fluid.stored_pop(p, a, ii, jj))

    @ti.kernel
    def _outflow_convective(self, p: ti.i32, side: ti.i32, n: ti.i32, lam: ti.f32):
        ti.loop_config(serialize=True)  # one side: a few hundred cells, cheaper than a parallel launch
        for s in range(n):
            i, j, ii, jj = self._cell(side, s)
            for a in ti.static(range(Q)):
                old = self.fluid.stored_pop(1 - p, a, i, j)
                inner = self.fluid.stored_pop(p, a, ii, jj)
                self.fluid.store_pop(p, a, i, j, (old + lam * inner) / (1.0 + lam))


# ---------------------------------------------------------------------------------------------
# Appended by the refinement work (nested grid, coarsest level): an absorbing layer in front of the far
# field. The equilibrium and outflow sides above reflect a good part of an outgoing pressure wave; a sponge
# relaxes the stored populations towards the far-field equilibrium with a strength that rises smoothly
# from 0 to `strength` over `width` cells next to the box edge, so waves are damped before they reach it.
# ---------------------------------------------------------------------------------------------


@ti.data_oriented
class SpongeLayer:
    """f* <- f* - sigma(d) (f* - f_eq(rho_inf, u_inf)) in every step, sigma(d) = strength ((w - d) / w)^2 for a
    cell whose centre is d cells (0 for the outermost layer) from the nearest box edge, d < w = width.
    Lattice units. The layer attaches itself to the fluid's step (`Fluid.attach_post_collision`): the relaxation
    is applied to the post-collision populations as they are stored, so it costs no pass of its own over the
    band. Use it together with a `FarField` (which overwrites the edge cells after the step)."""

    def __init__(self, fluid: Fluid, width: int, *, strength: float = 0.5, u_lu=(0.0, 0.0), rho_lu: float = 1.0):
        self.fluid = fluid
        if not isinstance(width, int) or width < 1 or 2 * width > min(fluid.nx, fluid.ny):
            raise ConfigError("sponge.width", width, f"must be a whole number of cells in [1, {min(fluid.nx, fluid.ny) // 2}]")
        self.width = width
        self.strength = check_number("sponge.strength", strength, lo=0.0, lo_open=True, hi=1.0)
        self._eq = ti.field(ti.f32, shape=Q)  # zero-centred far-field equilibrium
        self.set_far_field(u_lu, rho_lu)
        fluid.attach_post_collision(self)

    def set_far_field(self, u_lu, rho_lu: float = 1.0) -> None:
        """The state the layer relaxes towards (lattice units); takes effect from the next step."""
        ux, uy = (float(v) for v in u_lu)
        self.u_lu = (ux, uy)
        self.rho_lu = check_number("sponge.rho_lu", rho_lu, lo=0.0, lo_open=True)
        eq = [w * self.rho_lu * (1 + 3 * (ex * ux + ey * uy) + 4.5 * (ex * ux + ey * uy) ** 2 - 1.5 * (ux * ux + uy * uy)) - w
              for ex, ey, w in zip(EX, EY, W)]  # float64 on the host
        self._eq.from_numpy(np.array(eq, dtype=np.float32))

    @ti.func
    def sigma_lanes(self, jj, i):
        """sigma of the 8 cells (i, k m + jj), k = 0..7 (the fluid's lane layout)."""
        nx, ny, m, w = ti.static(self.fluid.nx, self.fluid.ny, self.fluid.m, self.width)
        j = ti.Vector([k * m for k in range(LANES)], ti.i32) + jj
        d = ti.min(ti.min(i, nx - 1 - i), ti.min(j, ny - 1 - j))
        s = ti.cast(ti.max(w - d, 0), ti.f32) * ti.static(1.0 / w)
        return ti.static(self.strength) * s * s

    @ti.func
    def relax_lanes(self, jj, i, out):
        """The post-collision lanes `out` (9 vectors) of cells (i, k m + jj) relaxed towards the far field."""
        sigma = self.sigma_lanes(jj, i)
        return [out[a] - sigma * (out[a] - self._eq[a]) for a in ti.static(range(Q))]
