"""`Fluid`: the D2Q9 populations of one uniform lattice level, and one fused step kernel.

Domain: nx x ny cells, cell (i, j) centred at (i + 1/2, j + 1/2) in lattice units. Always periodic in
x. In y either periodic (`walls=False`, the periodic box) or closed by two resting no-slip walls with
half-way bounce-back (`walls=True`, the channel): walls at y = 0 and y = ny.

Step (pull form, A-B arrays): the arrays hold post-collision populations f*(t). One kernel streams
them in (f_a(x, t+1) = f*_a(x - e_a, t), or bounce-back f*_opp(a)(x, t) across a wall), computes rho
and the half-force velocity (Eq. 4) with the force field `force_lu`, collides (BGK or TRT, Guo source
Eq. 3, in the pair form of `collision.pair_relax`) and writes f*(t+1) to the other array.
Storage is zero-centred: h_a = f_a - w_a (f32 keeps the small deviations from rest accurately;
`populations()` adds w_a back).

Memory layout (the reason this kernel vectorises): the populations are one
`ti.Vector.field(8, f32)` of shape (2, 9, m + pad_rows, nxp), m = ny / 8, [copy, a, jj, i] (the A-B
copies in one field: one compiled step kernel serves both directions). Lane k of [., a, jj, i] is cell
(i, k*m + jj): the 8 lanes are 8 cells, one per horizontal strip of m rows. Streaming in x and,
for rows 0 < jj < m-1, in y moves whole 8-vectors, so the collision is written once on vectors and
LLVM's SLP vectoriser turns it into AVX instructions. The two strip-edge rows jj = 0 and jj = m-1
get their y-neighbours from the next strip, i.e. from the other edge row with the lanes rotated by
one; they take a second code path of the same parallel loop over rows, which is also where the walls
(lane 0 of row 0, lane 7 of row m-1) bounce populations back. nxp >= nx pads the contiguous dimension away from powers of two and
`pad_rows` spreads the 18 streams of the hot loop over the L1 cache sets; pad cells are never read.

The force field `force_lu` (lattice units, force per cell volume) has the same lane layout, shape
(2, m, nxp). It is an input: fill it with `set_force_lu`, `set_force_field_lu`, or, from Taichi code (the
immersed boundary), with `add_force(i, j, fx, fy)`; it stays in place across steps until changed.

Macroscopic output (`rho_lu`, `velocity_lu`, `pressure_lu`, `vorticity_lu`: numpy arrays [i, j]) is
computed on request from the post-collision state: rho = sum f*, rho u = sum e f* - F/2, which is
exactly the half-force velocity of the last step provided `force_lu` still holds the force that step
used. `status()` is the guard rail: non-finite populations, non-positive density, Mach number
(from the stored momentum, i.e. including the last step's half force: a bound, not an output).
For the immersed boundary: `add_force(i, j, fx, fy)`, `cell_force(i, j)` and
`pulled_moments(parity, i, j)` (the unforced moments of the next step, Eq. 5) are Taichi functions.
A stage that acts cell by cell on the post-collision populations (the absorbing layer,
`boundary.SpongeLayer`) is attached to the step (`attach_post_collision`) instead of making a pass of its own.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..errors import ConfigError, check_int, check_number
from . import collision as col
from .equilibrium import edot, feq
from .forcing import half_force_velocity
from .launch import Launcher
from .lattice import CS2, EX, EY, OPP, PAIRS, Q, W, W_NP
from .moments import moments

LANES = 8
PARALLEL_ITEMS = 8192  # iterations of the step's outer loop wanted for Taichi to spread it over the threads
F32_EXP_MASK = 0x7F800000


def padded_width(nx: int) -> int:
    """Row length of the storage: nx padded so that a row (32 bytes per element) is not a multiple of 1 KiB."""
    nxp = nx
    while (nxp * 32) % 1024 == 0 or (nxp * 32) % 4096 < 256 or (nxp * 32) % 4096 > 4096 - 256:
        nxp += 1
    return nxp


def plane_pad_rows(m: int, nxp: int) -> int:
    """Unused rows appended to each population plane so that the 18 streams of the hot loop (9 reads
    from rows jj-1..jj+1, 9 writes to the other copy) fall into different L1 sets (64 B lines,
    4 KiB period); without it, with m a multiple of 128, all planes alias."""
    row = nxp * 32
    best, best_r = None, 0
    for r in range(9):
        plane = (m + r) * row
        copy = Q * plane
        lines = [(a * plane - EY[a] * row) // 64 % 64 for a in range(Q)]
        lines += [(copy + a * plane) // 64 % 64 for a in range(Q)]
        worst = max(lines.count(x) for x in set(lines))
        if best is None or worst < best:
            best, best_r = worst, r
    return best_r


@ti.func
def non_finite(x):
    """inf or nan, by the exponent bits of an f32 (fast_math would fold isnan/isinf away)."""
    return (ti.bit_cast(x, ti.u32) & ti.u32(F32_EXP_MASK)) == ti.u32(F32_EXP_MASK)


@dataclass(frozen=True)
class FluidStatus:
    """What `Fluid.status()` found. `ok` is False when the run must stop; `reason` says why, with numbers."""

    ok: bool
    reason: str
    step: int
    nonfinite: int
    first_bad: tuple[int, int] | None
    rho_min: float
    rho_max: float
    u_max: float
    mach_max: float


@ti.data_oriented
class Fluid:
    """D2Q9 populations of one uniform level in lattice units; see the module docstring."""


    def __init__(self, nx: int, ny: int, tau: float, *, walls: bool = False, collision: str = "bgk",
                 trt_magic: float = col.TRT_MAGIC, forcing: bool = True, mach_limit: float = 0.3):
        self.nx = check_int("fluid.nx", nx, lo=3)
        self.ny = check_int("fluid.ny", ny, lo=LANES)
        if self.ny % LANES:
            raise ConfigError("fluid.ny", ny, f"must be a multiple of {LANES} (lane layout)")
        self.tau = check_number("fluid.tau", tau, lo=0.5, lo_open=True)
        self.collision = col.check_collision(collision)
        self.trt_magic = check_number("fluid.trt_magic", trt_magic, lo=0.0, lo_open=True)
        self.walls = bool(walls)
        self.forcing = bool(forcing)
        self.mach_limit = check_number("fluid.mach_limit", mach_limit, lo=0.0, lo_open=True)
        self.m = self.ny // LANES
        self.nxp = padded_width(self.nx)
        self.omega_plus = 1.0 / self.tau
        self.omega_minus = (col.trt_omega_minus(self.omega_plus, self.trt_magic)
                            if self.collision == "trt" else self.omega_plus)

        # [parity, a, jj, i]: the two A-B copies in one field, so one compiled step serves both
        self.pad_rows = plane_pad_rows(self.m, self.nxp)
        self._f = ti.Vector.field(LANES, ti.f32, shape=(2, Q, self.m + self.pad_rows, self.nxp))
        self.force_lu = ti.Vector.field(LANES, ti.f32, shape=(2, self.m, self.nxp))
        self._rho = ti.field(ti.f32, shape=(self.nx, self.ny))
        self._u = ti.Vector.field(2, ti.f32, shape=(self.nx, self.ny))
        self._w = ti.field(ti.f32, shape=(self.nx, self.ny))
        # `status` partial results per (strip row, column chunk): (rho_min, rho_max, |u|^2 max), (bad, first bad)
        chunks = -(-self.nx // self._col_chunk)
        self._scan_part = ti.Vector.field(3, ti.f32, shape=(self.m, chunks))
        self._scan_bad = ti.Vector.field(2, ti.i32, shape=(self.m, chunks))
        self._cur = 0
        self.steps_done = 0
        self.post_collision = None  # see attach_post_collision
        self._launch_step = Launcher(self, "_step")
        self.init_equilibrium()

    # ------------------------------------------------------------------ state access

    @property
    def f(self):
        """Both population copies, lane layout [parity, a, jj, i]; `parity` is the current one."""
        return self._f

    @property
    def parity(self) -> int:
        return self._cur

    def step(self, n: int = 1) -> None:
        """Advance n time steps with the force field as it is now."""
        for _ in range(n):
            self._launch_step(self._cur, self.omega_plus, self.omega_minus)
            self._cur = 1 - self._cur
        self.steps_done += n

    def attach_post_collision(self, stage) -> None:
        """Have every step pass each cell's post-collision populations through `stage.relax_lanes(jj, i, out)`
        (a Taichi function of the lane vectors, e.g. `boundary.SpongeLayer`) before storing them. Before the
        first step: the step kernel is compiled with it."""
        if self.steps_done or self.post_collision is not None:
            raise ConfigError("fluid.post_collision", type(stage).__name__,
                              "must be attached once, before the first step")
        self.post_collision = stage

    @property
    def _has_post(self) -> bool:
        return self.post_collision is not None

    def clear(self) -> None:
        """Every field to zero and copy 0 current, as the level was allocated (`NestedGrid.reset`)."""
        for field in (self._f, self.force_lu, self._rho, self._u, self._w, self._scan_part, self._scan_bad):
            field.fill(0)
        self._cur = 0
        self.steps_done = 0

    def init_equilibrium(self, rho_lu=1.0, u_lu=(0.0, 0.0)) -> None:
        """Set the state to equilibrium: rho_lu scalar or (nx, ny); u_lu a pair or (nx, ny, 2).

        The populations get f_eq(rho, u + F/(2 rho)), so that with a force already set, `velocity_lu()` at
        t = 0 returns u. Resets `steps_done`.
        """
        rho_a = np.broadcast_to(np.asarray(rho_lu, dtype=np.float32), (self.nx, self.ny))
        u_a = np.broadcast_to(np.asarray(u_lu, dtype=np.float32), (self.nx, self.ny, 2))
        if not (np.all(np.isfinite(rho_a)) and np.all(rho_a > 0)):
            raise ConfigError("fluid.init rho", float(np.min(rho_a)), "must be finite and > 0")
        if not np.all(np.isfinite(u_a)):
            raise ConfigError("fluid.init u", "non-finite", "must be finite")
        self._init(np.ascontiguousarray(rho_a), np.ascontiguousarray(u_a), self._cur)
        self.steps_done = 0

    # ------------------------------------------------------------------ force input, cell access for IBM

    @ti.func
    def lane_of(self, i, j):
        """(jj, i, k): where cell (i, j) lives in the lane layout."""
        return j % self.m, i, j // self.m

    @ti.func
    def add_force(self, i, j, fx, fy):
        """Atomically add (fx, fy) (lattice units) to the force of cell (i, j); for Taichi callers (IBM)."""
        jj = j % self.m
        k = j // self.m
        self.force_lu[0, jj, i][k] += fx
        self.force_lu[1, jj, i][k] += fy

    @ti.func
    def cell_force(self, i, j):
        """Force (fx, fy) of cell (i, j), lattice units."""
        jj = j % self.m
        k = j // self.m
        return self.force_lu[0, jj, i][k], self.force_lu[1, jj, i][k]

    @ti.func
    def pulled_moments(self, p, i, j):
        """(rho, jx, jy) of the populations that stream into cell (i, j) from copy `p` (pass `parity`):
        the moments of the next step before any force is applied, so j / rho is the immersed
        boundary's unforced velocity u^noF(x, t + dt) of Eq. 5. Scalar code for a few cells."""
        jj0 = j % self.m
        k0 = j // self.m
        drho, jx, jy = moments([self._pulled(p, a, i, j, jj0, k0) for a in ti.static(range(Q))])
        return 1.0 + drho, jx, jy  # zero-centred storage

    @ti.func
    def _pulled(self, p, a: ti.template(), i, j, jj0, k0):
        """Population a that streams into cell (i, j) (lane coordinates (jj0, k0)) from copy p."""
        m = ti.static(self.m)
        si = self._col(i, ti.static(EX[a]))
        jj, k = jj0, k0  # the source row j - EY[a] in lane coordinates (periodic: lane 7 wraps to 0)
        if ti.static(EY[a] == 1):
            jj = ti.select(jj0 > 0, jj0 - 1, m - 1)
            k = ti.select(jj0 > 0, k0, (k0 + LANES - 1) % LANES)
        if ti.static(EY[a] == -1):
            jj = ti.select(jj0 < m - 1, jj0 + 1, 0)
            k = ti.select(jj0 < m - 1, k0, (k0 + 1) % LANES)
        v = self._f[p, a, jj, si][k]
        if ti.static(self.walls and EY[a] != 0):
            sj = j - ti.static(EY[a])
            if sj < 0 or sj >= self.ny:  # half-way bounce-back
                v = self._f[p, ti.static(OPP[a]), jj0, i][k0]
        return v

    def set_force_lu(self, fx: float = 0.0, fy: float = 0.0) -> None:
        """Uniform force density (lattice units) in every cell."""
        self._fill_force(float(fx), float(fy))

    def clear_force(self) -> None:
        self._fill_force(0.0, 0.0)

    def set_force_field_lu(self, force_lu) -> None:
        """force_lu: array (nx, ny, 2), lattice units."""
        a = np.asarray(force_lu, dtype=np.float32)
        if a.shape != (self.nx, self.ny, 2):
            raise ConfigError("fluid.force shape", a.shape, f"must be ({self.nx}, {self.ny}, 2)")
        self._force_from(np.ascontiguousarray(a))

    # ------------------------------------------------------------------ outputs (numpy, [i, j])

    def macroscopic(self) -> None:
        """Fill the internal rho and u fields (nx, ny) from the current state."""
        self._macro(self._cur)

    def rho_lu(self) -> np.ndarray:
        self.macroscopic()
        return self._rho.to_numpy()

    def velocity_lu(self) -> np.ndarray:
        """(nx, ny, 2) half-force velocity, lattice units."""
        self.macroscopic()
        return self._u.to_numpy()

    def pressure_lu(self) -> np.ndarray:
        """p = c_s^2 rho (Eq. 4), lattice units (subtract c_s^2 rho0 for the gauge pressure)."""
        return CS2 * self.rho_lu()

    def vorticity_lu(self) -> np.ndarray:
        """dv/dx - du/dy, central differences; at walls second order one-sided with u = 0 on the wall."""
        self.macroscopic()
        self._vorticity()
        return self._w.to_numpy()

    def populations(self) -> np.ndarray:
        """Post-collision populations as (9, nx, ny) float64 (tests, checkpoints)."""
        a = self._f.to_numpy()[self._cur, :, : self.m, : self.nx, :]  # (9, m, nx, 8)
        h = a.transpose(0, 2, 3, 1).reshape(Q, self.nx, self.ny).astype(np.float64)
        return h + W_NP[:, None, None]

    def set_populations(self, f) -> None:
        """Inverse of `populations`."""
        a = np.asarray(f, dtype=np.float64)
        if a.shape != (Q, self.nx, self.ny):
            raise ConfigError("fluid.populations shape", a.shape, f"must be ({Q}, {self.nx}, {self.ny})")
        a = (a - W_NP[:, None, None]).astype(np.float32)
        lanes = self._f.to_numpy()
        lanes[self._cur, :, : self.m, : self.nx, :] = a.reshape(Q, self.nx, LANES, self.m).transpose(0, 3, 1, 2)
        self._f.from_numpy(lanes)

    def status(self) -> FluidStatus:
        """Guard rail: scan the state; never raises for bad physics, reports it."""
        self._scan(self._cur)
        part, part_bad = self._scan_part.to_numpy(), self._scan_bad.to_numpy()
        bad = int(part_bad[..., 0].sum())
        rmin, rmax, u2 = float(part[..., 0].min()), float(part[..., 1].max()), float(part[..., 2].max())
        umax = float(np.sqrt(max(u2, 0.0)))
        mach = umax / float(np.sqrt(CS2))
        first = None
        if bad:
            flat = int(part_bad[..., 1].min())  # index into (jj, i, k)
            jj, rest = divmod(flat, self.nxp * LANES)
            i, k = divmod(rest, LANES)
            first = (i, k * self.m + jj)
            reason = (f"{bad} non-finite populations after step {self.steps_done} "
                      f"(first at cell i={first[0]}, j={first[1]}); tau = {self.tau:.4g}")
            return FluidStatus(False, reason, self.steps_done, bad, first, rmin, rmax, umax, mach)
        if rmin <= 0.0:
            reason = f"density {rmin:.4g} <= 0 after step {self.steps_done}"
            return FluidStatus(False, reason, self.steps_done, 0, None, rmin, rmax, umax, mach)
        if mach > self.mach_limit:
            reason = (f"lattice Mach number {mach:.3g} (|u| = {umax:.3g}) exceeds {self.mach_limit:g} "
                      f"after step {self.steps_done}")
            return FluidStatus(False, reason, self.steps_done, 0, None, rmin, rmax, umax, mach)
        return FluidStatus(True, "ok", self.steps_done, 0, None, rmin, rmax, umax, mach)

    # ------------------------------------------------------------------ Taichi internals

    @property
    def _col_chunk(self) -> int:
        """Columns per iteration of the step's parallel loop over (row, column chunk): a power of two in [4, 64],
        the largest that still gives >= PARALLEL_ITEMS iterations (Taichi's CPU backend runs a loop of a few
        hundred iterations on one thread; measured in docs/lbm_notes.md, "Threads")."""
        c = 64
        while c > 4 and self.m * -(-self.nx // c) < PARALLEL_ITEMS:
            c //= 2
        return c

    @ti.func
    def _col(self, i, d: ti.template()):
        """Periodic column i - d for d in {-1, 0, 1}."""
        c = i
        if ti.static(d == 1):
            c = ti.select(i > 0, i - 1, self.nx - 1)
        if ti.static(d == -1):
            c = ti.select(i < self.nx - 1, i + 1, 0)
        return c

    @ti.func
    def _pull_bulk(self, p, jj, i):
        """Streamed-in populations of the 8 cells [jj, i], 0 < jj < m-1: whole-vector moves only."""
        return [self._f[p, a, jj - ti.static(EY[a]), self._col(i, ti.static(EX[a]))] for a in ti.static(range(Q))]

    @ti.func
    def _pull_edge(self, p, jj, i):
        """Streamed-in populations for an edge row jj in {0, m-1}: lane rotation across strips, walls."""
        return [self._pull_edge_a(p, a, jj, i) for a in ti.static(range(Q))]

    @ti.func
    def _pull_edge_a(self, p, a: ti.template(), jj, i):
        m = ti.static(self.m)
        c = self._col(i, ti.static(EX[a]))
        v = self._f[p, a, jj, c]
        if ti.static(EY[a] == 1):  # from row j - 1
            top = jj == 0
            v = self._f[p, a, ti.select(top, m - 1, jj - 1), c]
            if top:  # lane k takes lane k-1 of the strip below
                v = ti.Vector([v[(k - 1) % LANES] for k in ti.static(range(LANES))])
                if ti.static(self.walls):  # cell j = 0: the wall at y = 0 returns f*_opp(a)
                    v[0] = self._f[p, ti.static(OPP[a]), jj, i][0]
        if ti.static(EY[a] == -1):  # from row j + 1
            bottom = jj == m - 1
            v = self._f[p, a, ti.select(bottom, 0, jj + 1), c]
            if bottom:  # lane k takes lane k+1 of the strip above
                v = ti.Vector([v[(k + 1) % LANES] for k in ti.static(range(LANES))])
                if ti.static(self.walls):  # cell j = ny - 1: the wall at y = ny
                    v[LANES - 1] = self._f[p, ti.static(OPP[a]), jj, i][LANES - 1]
        return v

    @ti.func
    def _collide(self, h: ti.template(), fx, fy, omega_p, omega_m):
        """Post-collision zero-centred populations from the streamed-in ones h (list of 9), force (fx, fy)."""
        drho, jx, jy = moments(h)
        rho = 1.0 + drho
        ux, uy = jx / rho, jy / rho
        if ti.static(self.forcing):
            ux, uy = half_force_velocity(rho, jx, jy, fx, fy)  # Eq. 4
        out = [h[a] for a in ti.static(range(Q))]
        # pair form of BGK/TRT with Guo forcing (collision.pair_relax); BGK is omega_m == omega_p
        ca, cp, cr = col.pair_cell_terms(rho, drho, ux, uy, fx, fy, omega_p, omega_m, self.forcing)
        out[0] = col.rest_relax(h[0], ti.static(W[0]), ca, omega_p)
        for pr in ti.static(PAIRS):
            a, o = ti.static(pr[0], pr[1])
            eu = edot(a, ux, uy)
            ef = eu  # unused without forcing
            if ti.static(self.forcing):
                ef = edot(a, fx, fy)
            out[a], out[o] = col.pair_relax(h[a], h[o], ti.static(W[a]), eu, ef, ca, cp, cr,
                                            omega_p, omega_m, self.forcing)
        return out

    @ti.func
    def _post(self, jj, i, out: ti.template()):
        """The attached post-collision stage (`attach_post_collision`), if any."""
        if ti.static(self._has_post):
            return self.post_collision.relax_lanes(jj, i, out)
        else:
            return out

    @ti.func
    def _force_at(self, jj, i):
        fx = ti.Vector([0.0] * LANES, ti.f32)
        fy = ti.Vector([0.0] * LANES, ti.f32)
        if ti.static(self.forcing):
            fx = self.force_lu[0, jj, i]
            fy = self.force_lu[1, jj, i]
        return fx, fy

    @ti.kernel
    def _step(self, p: ti.i32, omega_p: ti.f32, omega_m: ti.f32):
        q = 1 - p
        # one parallel loop (a parallel loop's launch costs ~0.1 ms on this backend, which small levels feel) over
        # (strip row, chunk of C columns): enough iterations for the CPU backend to use every thread; the inner
        # loop runs along the chunk. Rows 0 < jj < m-1 stream whole vectors, the strip-edge rows jj = 0 and m-1
        # rotate lanes (`_pull_edge`).
        C = ti.static(self._col_chunk)
        for jj, c in ti.ndrange(self.m, (self.nx + C - 1) // C):
            i_end = ti.min(c * C + C, self.nx)
            if 0 < jj < self.m - 1:
                for i in range(c * C, i_end):
                    fx, fy = self._force_at(jj, i)
                    out = self._post(jj, i, self._collide(self._pull_bulk(p, jj, i), fx, fy, omega_p, omega_m))
                    for a in ti.static(range(Q)):
                        self._f[q, a, jj, i] = out[a]
            else:
                for i in range(c * C, i_end):
                    fx, fy = self._force_at(jj, i)
                    out = self._post(jj, i, self._collide(self._pull_edge(p, jj, i), fx, fy, omega_p, omega_m))
                    for a in ti.static(range(Q)):
                        self._f[q, a, jj, i] = out[a]

    @ti.kernel
    def _init(self, rho: ti.types.ndarray(), u: ti.types.ndarray(), p: ti.i32):
        for i, j in ti.ndrange(self.nx, self.ny):
            jj = j % self.m
            k = j // self.m
            r = rho[i, j]
            ux = u[i, j, 0]
            uy = u[i, j, 1]
            if ti.static(self.forcing):
                ux += 0.5 * self.force_lu[0, jj, i][k] / r
                uy += 0.5 * self.force_lu[1, jj, i][k] / r
            for a in ti.static(range(Q)):
                self._f[p, a, jj, i][k] = feq(a, r, ux, uy) - ti.static(W[a])

    @ti.kernel
    def _fill_force(self, fx: ti.f32, fy: ti.f32):
        for jj, i in ti.ndrange(self.m, self.nxp):
            self.force_lu[0, jj, i] = ti.Vector([fx] * LANES, ti.f32)
            self.force_lu[1, jj, i] = ti.Vector([fy] * LANES, ti.f32)

    @ti.kernel
    def _force_from(self, a: ti.types.ndarray()):
        for i, j in ti.ndrange(self.nx, self.ny):
            jj = j % self.m
            k = j // self.m
            self.force_lu[0, jj, i][k] = a[i, j, 0]
            self.force_lu[1, jj, i][k] = a[i, j, 1]

    @ti.kernel
    def _macro(self, p: ti.i32):
        for jj, i in ti.ndrange(self.m, self.nx):
            drho, jx, jy = moments([self._f[p, a, jj, i] for a in ti.static(range(Q))])
            rho = 1.0 + drho  # zero-centred storage
            fx, fy = self._force_at(jj, i)
            ux = (jx - 0.5 * fx) / rho
            uy = (jy - 0.5 * fy) / rho
            for k in ti.static(range(LANES)):
                j = k * self.m + jj
                self._rho[i, j] = rho[k]
                self._u[i, j] = ti.Vector([ux[k], uy[k]])

    @ti.kernel
    def _vorticity(self):
        for i, j in self._w:
            ip = (i + 1) % self.nx
            im = (i - 1 + self.nx) % self.nx
            dvdx = 0.5 * (self._u[ip, j][1] - self._u[im, j][1])
            dudy = 0.0
            if ti.static(self.walls):
                if j == 0:
                    dudy = self._u[i, 0][0] + self._u[i, 1][0] / 3.0
                elif j == self.ny - 1:
                    dudy = -(self._u[i, j][0] + self._u[i, j - 1][0] / 3.0)
                else:
                    dudy = 0.5 * (self._u[i, j + 1][0] - self._u[i, j - 1][0])
            else:
                jp = (j + 1) % self.ny
                jm = (j - 1 + self.ny) % self.ny
                dudy = 0.5 * (self._u[i, jp][0] - self._u[i, jm][0])
            self._w[i, j] = dvdx - dudy

    @ti.kernel
    def _scan(self, p: ti.i32):
        # per (strip row, column chunk), like the step's loop: one partial result each, reduced in numpy (float
        # atomics on one global from every cell cost tens of ms per level)
        C = ti.static(self._col_chunk)
        for jj, c in ti.ndrange(self.m, (self.nx + C - 1) // C):
            nbad = 0
            first = 2**30
            rmin = 3.0e38
            rmax = -3.0e38
            u2max = 0.0
            for i in range(c * C, ti.min(c * C + C, self.nx)):
                drho, jx, jy = moments([self._f[p, a, jj, i] for a in ti.static(range(Q))])
                rho = 1.0 + drho  # zero-centred storage
                for k in ti.static(range(LANES)):
                    # a non-finite population makes rho non-finite (nan, or +-inf); the populations are counted
                    # only then
                    if non_finite(rho[k]):
                        count = 0
                        for a in range(Q):
                            if non_finite(self._f[p, a, jj, i][k]):
                                count += 1
                        nbad += ti.max(count, 1)  # none: the sum overflowed, as bad
                        first = ti.min(first, (jj * self.nxp + i) * LANES + k)
                    else:
                        rmin = ti.min(rmin, rho[k])
                        rmax = ti.max(rmax, rho[k])
                        if rho[k] > 0.0:
                            u2max = ti.max(u2max, (jx[k] * jx[k] + jy[k] * jy[k]) / (rho[k] * rho[k]))
            self._scan_part[jj, c] = ti.Vector([rmin, rmax, u2max])
            self._scan_bad[jj, c] = ti.Vector([nbad, first])

    # ------------------------------------------------------------------ cell access for boundaries and IBM
    # (appended for the immersed boundary and the far-field boundaries; scalar code for a few cells)

    @ti.func
    def stored_pop(self, p, a, i, j):
        """Zero-centred stored population h_a = f*_a - w_a of cell (i, j) in copy `p` (post-collision)."""
        return self._f[p, a, j % self.m, i][j // self.m]

    @ti.func
    def store_pop(self, p, a, i, j, h):
        """Overwrite the zero-centred stored population h_a = f*_a - w_a of cell (i, j) in copy `p`."""
        self._f[p, a, j % self.m, i][j // self.m] = h

    @ti.func
    def stored_lanes(self, p, a, jj, i):
        """The 8-vector of stored populations h_a of cells (i, k m + jj), k = 0..7, copy `p` (lane layout)."""
        return self._f[p, a, jj, i]

    @ti.func
    def store_lanes(self, p, a, jj, i, h):
        self._f[p, a, jj, i] = h

    @ti.func
    def cell_moments(self, p, i, j):
        """(rho, jx, jy) of the stored post-collision populations of cell (i, j) in copy `p`; the fluid
        momentum of the last step is (jx, jy) - F/2 (with `force_lu` still holding that step's force)."""
        drho, jx, jy = moments([self._f[p, a, j % self.m, i][j // self.m] for a in ti.static(range(Q))])
        return 1.0 + drho, jx, jy

    @ti.func
    def zero_force(self, i, j):
        """Set the force of cell (i, j) to zero (for the immersed boundary's stencil reset)."""
        jj = j % self.m
        k = j // self.m
        self.force_lu[0, jj, i][k] = 0.0
        self.force_lu[1, jj, i][k] = 0.0

    # ------------------------------------------------------------------ moving window
    # For solver/lbm/window.py: a whole-cell shift of the state (refinement.py reads and writes cells with
    # `stored_pop` / `store_pop` above). None of them changes `_step`.

    def shift_cells(self, di: int, dj: int, rho_lu: float = 1.0, u_lu=(0.0, 0.0)) -> None:
        """Move the window of this level by (di, dj) whole cells: the new cell (i, j) holds what was cell
        (i + di, j + dj); the cells that enter get the equilibrium f_eq(rho_lu, u_lu) (with no force). The
        state is copied exactly (current copy -> other copy, then the copies swap), so nothing is created or
        lost in the cells that stay; the force field moves with it (entering cells: zero force)."""
        di, dj = int(di), int(dj)
        ux, uy = (float(v) for v in u_lu)
        self._shift(self._cur, di, dj, float(rho_lu), ux, uy)
        self._cur = 1 - self._cur
        if self.forcing and (di or dj):
            fx = self._force_lanes_to_cells()
            moved = np.zeros_like(fx)
            src_i = slice(max(di, 0), self.nx + min(di, 0))
            dst_i = slice(max(-di, 0), self.nx + min(-di, 0))
            src_j = slice(max(dj, 0), self.ny + min(dj, 0))
            dst_j = slice(max(-dj, 0), self.ny + min(-dj, 0))
            moved[dst_i, dst_j] = fx[src_i, src_j]
            self._force_from(np.ascontiguousarray(moved))

    def _force_lanes_to_cells(self) -> np.ndarray:
        a = self.force_lu.to_numpy()[:, :, : self.nx, :]  # (2, m, nx, 8)
        return np.ascontiguousarray(a.transpose(2, 3, 1, 0).reshape(self.nx, self.ny, 2))

    @ti.kernel
    def _shift(self, p: ti.i32, di: ti.i32, dj: ti.i32, rho: ti.f32, ux: ti.f32, uy: ti.f32):
        q = 1 - p
        for i, j in ti.ndrange(self.nx, self.ny):
            si = i + di
            sj = j + dj
            inside = si >= 0 and si < self.nx and sj >= 0 and sj < self.ny
            for a in ti.static(range(Q)):
                v = feq(a, rho, ux, uy) - ti.static(W[a])
                if inside:
                    v = self._f[p, a, sj % self.m, si][sj // self.m]
                self._f[q, a, j % self.m, i][j // self.m] = v

    def force_field_lu(self) -> np.ndarray:
        """The force field as (nx, ny, 2), lattice units (inverse of `set_force_field_lu`)."""
        a = self.force_lu.to_numpy()[:, :, : self.nx, :]  # (2, m, nx, 8)
        return a.transpose(2, 3, 1, 0).reshape(self.nx, self.ny, 2).astype(np.float64)
