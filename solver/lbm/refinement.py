"""`LevelCoupling`: the exchange of populations between a coarse level and the finer level nested in it
(refinement ratio 2, cell-centred, acoustic scaling dx_f = dx_c / 2, dt_f = dt_c / 2, so the lattice
velocity and Mach number are the same on both and tau_f - 1/2 = 2 (tau_c - 1/2)).

The transferred state of a cell is (rho, j, f*neq_0..8), f*neq_a = f*_a - f_eq_a(rho, j / rho) of the
stored post-collision populations; a receiving cell gets f_eq(rho, u) + s f*neq with the rescaling s below.

- coarse -> fine (`fill_ring`, `fill_region`): the fine level's buffer ring (every array cell outside its
  valid box, see `grid.LevelLayout`) is rebuilt from the 3 x 3 coarse cells around the fine cell's parent,
  tensor-product quadratic Lagrange interpolation at the fine centre (offsets -+1/4 of a coarse cell,
  interpolation error O(dx^3)). In time, fine step 0 of a coarse step uses the coarse state at t_c (the
  coarse level's other A-B copy, which the coarse step left untouched), fine step 1 the average of t_c and
  t_c + 1 (linear, O(dt^2)), as in Dupuis & Chopard (2003).
- fine -> coarse (`restrict`): coarse cells under the fine valid box get the 4 x 4-point cubic
  interpolation of the fine states at the coarse centre (weights (-1, 9, 9, -1)/16 per axis, one-sided
  (5, 15, -5, 1)/16 next to the ring; error O(dx^4)). Every coarse step this is done for the band of
  `BAND` coarse cells along the box edge, which is all the coarse level ever reads (its cells outside the
  box pull from the first layer, the ring interpolation reads the first layer); `restrict_all` covers the
  whole box (outputs, window shifts, start).

Rescaling (Dupuis & Chopard 2003, Phys. Rev. E 67, 066707): at the Navier-Stokes order
f_neq = -tau dt (...)(grad u), so between levels of the same physical viscosity
f_neq_f = tau_f / (2 tau_c) f_neq_c. The stored state is post-collision, f*neq = (1 - 1/tau) f_neq, hence

    f*neq_f = (tau_f - 1) / (2 (tau_c - 1)) f*neq_c,    f*neq_c = 2 (tau_c - 1) / (tau_f - 1) f*neq_f

(`grid.GridLayout` refuses tau within 0.02 of 1, where this is ill-conditioned; for TRT the factor is
that of the even relaxation rate, which carries the viscous stress).

Measured choices (docs/refinement.md): a plain 4-child average for the restriction, or a regularised
transfer (only the Pi*neq part of the non-equilibrium, Latt & Chopard 2006), both leave an interface
error of first order in the diffusive convergence test (shear wave, Taylor-Green); the full non-
equilibrium with the cubic restriction converges at second order like the uniform lattice.

The interface cells are assumed force-free (the body stays inside the finest level's valid box, well
away from its ring; the window keeps it there).
"""
import numpy as np
import taichi as ti

from .fluid import Fluid
from .launch import Launcher
from .lattice import EX, EY, Q, W
from .moments import moments

# quadratic Lagrange weights on the parent cells (-1, 0, +1) for a child at -1/4 (even index) or +1/4 (odd)
QUAD_W = ((0.15625, 0.9375, -0.09375), (-0.09375, 0.9375, 0.15625))
BAND = 2  # coarse cells along the box edge restricted every coarse step
NV = 3 + Q  # rho, jx, jy, f*neq_0..8


def c2f_factor(tau_c: float, tau_f: float) -> float:
    """Post-collision non-equilibrium rescaling coarse -> fine."""
    return (tau_f - 1.0) / (2.0 * (tau_c - 1.0))


def f2c_factor(tau_c: float, tau_f: float) -> float:
    return 2.0 * (tau_c - 1.0) / (tau_f - 1.0)


@ti.func
def heq_zero(a: ti.template(), rho, ux, uy):
    """Zero-centred equilibrium f_eq_a - w_a (accurate in f32 for rho near 1)."""
    ex = ti.static(float(EX[a]))
    ey = ti.static(float(EY[a]))
    eu = ex * ux + ey * uy
    return ti.static(W[a]) * ((rho - 1.0) + rho * (3.0 * eu + 4.5 * eu * eu - 1.5 * (ux * ux + uy * uy)))


@ti.func
def cell_state(fl: ti.template(), p, i, j):
    """(rho, jx, jy, f*neq_0..8) of cell (i, j), copy p of fluid `fl`."""
    h = ti.Vector([fl.stored_pop(p, a, i, j) for a in ti.static(range(Q))])
    drho, jx, jy = moments(h)
    rho = 1.0 + drho
    ux = jx / rho
    uy = jy / rho
    return ti.Vector([rho, jx, jy] + [h[a] - heq_zero(a, rho, ux, uy) for a in ti.static(range(Q))])


@ti.func
def rebuild_cell(fl: ti.template(), q, i, j, m, s):
    """Write f_eq(rho, u) + s f*neq of state m (see `cell_state`) into cell (i, j), copy q."""
    rho = m[0]
    ux = m[1] / rho
    uy = m[2] / rho
    for a in ti.static(range(Q)):
        fl.store_pop(q, a, i, j, heq_zero(a, rho, ux, uy) + s * m[3 + a])


@ti.func
def cubic_axis(f, lo, hi):
    """First fine index and weights of the 4-point restriction onto the coarse centre between fine cells
    f and f + 1, using valid fine cells [lo, hi) only: centred, or one-sided next to the ring."""
    s = f - 1
    w = ti.Vector([-0.0625, 0.5625, 0.5625, -0.0625])
    if f - 1 < lo:
        s = f
        w = ti.Vector([0.3125, 0.9375, -0.3125, 0.0625])
    elif f + 2 >= hi:
        s = f - 2
        w = ti.Vector([0.0625, -0.3125, 0.9375, 0.3125])
    return s, w


def _band_rects(i0, i1, j0, j1, b):
    """Four rectangles covering the cells of [i0, i1) x [j0, j1) within b of its edge (or the box)."""
    if i1 - i0 <= 2 * b or j1 - j0 <= 2 * b:
        return [(i0, i1, j0, j1)]
    return [(i0, i1, j0, j0 + b), (i0, i1, j1 - b, j1), (i0, i0 + b, j0 + b, j1 - b), (i1 - b, i1, j0 + b, j1 - b)]


@ti.data_oriented
class LevelCoupling:
    """Exchange between `coarse` (level k) and `fine` (level k + 1). `fine_layout` is the fine level's
    `grid.LevelLayout`; its `parent_cell0` (coarse cell holding fine array cell (0, 0)) and `valid` box
    are used."""

    # rectangle groups in _rect: (first slot, number of slots)
    RING, REGION, BAND_G, BOX, STENCIL, INNER = (0, 4), (4, 1), (5, 4), (9, 1), (10, 4), (14, 4)

    def __init__(self, coarse: Fluid, fine: Fluid, fine_layout):
        self.coarse = coarse
        self.fine = fine
        if not (fine.nx == fine_layout.nx and fine.ny == fine_layout.ny):
            raise ValueError("fine fluid and layout sizes differ")
        self.pi0, self.pj0 = fine_layout.parent_cell0
        self.i0, self.i1, self.j0, self.j1 = fine_layout.valid
        self.c2f = c2f_factor(coarse.tau, fine.tau)
        self.f2c = f2c_factor(coarse.tau, fine.tau)
        self._wq = ti.field(ti.f32, shape=(2, 3))
        self._wq.from_numpy(np.array(QUAD_W, dtype=np.float32))
        self._rect = ti.field(ti.i32, shape=(18, 5))  # (i0, i1, j0, j1, first cell number in its group)
        self._count = {}
        nx, ny = fine.nx, fine.ny
        i0, i1, j0, j1 = self.i0, self.i1, self.j0, self.j1
        self._set_group(self.RING, [(0, nx, 0, j0), (0, nx, j1, ny), (0, i0, j0, j1), (i1, nx, j0, j1)])
        # the ring layer next to the valid box: the only ring cells the valid cells stream from
        self._set_group(self.INNER, [(i0 - 1, i1 + 1, j0 - 1, j0), (i0 - 1, i1 + 1, j1, j1 + 1),
                                     (i0 - 1, i0, j0, j1), (i1, i1 + 1, j0, j1)])
        box = (self.pi0 + i0 // 2, self.pi0 + i1 // 2, self.pj0 + j0 // 2, self.pj0 + j1 // 2)  # coarse cells
        self.box = box
        self._set_group(self.BAND_G, _band_rects(*box, BAND))
        self._set_group(self.BOX, [box])
        # coarse cells read by the ring interpolation: the fine array's coarse footprint (+1) minus its inside
        f_ = (self.pi0 - 1, self.pi0 + nx // 2 + 1, self.pj0 - 1, self.pj0 + ny // 2 + 1)
        g_ = (self.pi0 + i0 // 2 + 1, self.pi0 + i1 // 2 - 1, self.pj0 + j0 // 2 + 1, self.pj0 + j1 // 2 - 1)
        self._set_group(self.STENCIL, [(f_[0], f_[1], f_[2], g_[2]), (f_[0], f_[1], g_[3], f_[3]),
                                       (f_[0], g_[0], g_[2], g_[3]), (g_[1], f_[1], g_[2], g_[3])])
        # the coarse states (time-blended) of those cells, indexed from the footprint's corner
        self._cs = ti.Vector.field(NV, ti.f32, shape=(nx // 2 + 2, ny // 2 + 2))
        self._launch_fill_ring = Launcher(self, "_fill_ring")
        self._launch_restrict = Launcher(self, "_restrict")

    # ------------------------------------------------------------------ public stages

    def clear(self) -> None:
        """The coarse states kept between fills to zero, as allocated (`NestedGrid.reset`)."""
        self._cs.fill(0)

    def fill_ring(self, weight_new: float, full: bool = True, reuse_old: bool = False) -> None:
        """Overwrite the fine buffer ring (current copy) from the coarse state at (1 - weight_new) t_old +
        weight_new t_new; t_new = the coarse level's current copy, t_old its other copy. `full=False` writes
        only the ring layer next to the valid box (all that the next step streams into valid cells; the outer
        layer then holds one step of periodic-wrap values until the next full fill, and is never read).
        `reuse_old=True` takes the t_old states from this coupling's previous fill, which must have been at
        weight_new = 0 with the coarse level unchanged since (the second fine step of a coarse step)."""
        pn = self.coarse.parity
        self._launch_fill_ring(1 - pn, pn, float(weight_new), int(reuse_old), self.fine.parity, *self._group(self.STENCIL),
                        *self._group(self.RING if full else self.INNER))

    def fill_region(self, i0: int, i1: int, j0: int, j1: int) -> None:
        """Overwrite fine array cells [i0, i1) x [j0, j1) (current copy) from the coarse current state."""
        i0, i1 = max(int(i0), 0), min(int(i1), self.fine.nx)
        j0, j1 = max(int(j0), 0), min(int(j1), self.fine.ny)
        if i1 > i0 and j1 > j0:
            self._set_group(self.REGION, [(i0, i1, j0, j1)])
            pn = self.coarse.parity
            self._fill(pn, pn, 1.0, self.fine.parity, *self._group(self.REGION))

    def restrict(self) -> None:
        """Overwrite the band of coarse cells along the fine box edge (current copy) from the fine current copy."""
        self._launch_restrict(self.fine.parity, self.coarse.parity, *self._group(self.BAND_G))

    def restrict_all(self) -> None:
        """Overwrite every coarse cell under the fine valid box (current copy) from the fine current copy."""
        self._restrict(self.fine.parity, self.coarse.parity, *self._group(self.BOX))

    # ------------------------------------------------------------------ rectangles

    def _set_group(self, group, rects) -> None:
        first, slots = group
        assert len(rects) <= slots
        start = 0
        for s in range(slots):
            r = rects[s] if s < len(rects) else (0, 0, 0, 0)
            for c in range(4):
                self._rect[first + s, c] = r[c]
            self._rect[first + s, 4] = start if s < len(rects) else 2 ** 30
            start += (r[1] - r[0]) * (r[3] - r[2])
        self._count[group] = start

    def _group(self, group):
        return group[0], group[1], self._count[group]

    @ti.func
    def _cell_of(self, t, first, slots):
        """Cell number t of the rectangle group starting at slot `first` -> (i, j)."""
        s = first
        for r in ti.static(range(1, 4)):
            if r < slots and t >= self._rect[first + r, 4]:
                s = first + r
        w = self._rect[s, 1] - self._rect[s, 0]
        u = t - self._rect[s, 4]
        return self._rect[s, 0] + u % w, self._rect[s, 2] + u // w

    # ------------------------------------------------------------------ Taichi

    @ti.func
    def _fill_cell(self, pa, pb, wb, q, i, j):
        ci = self.pi0 + i // 2
        cj = self.pj0 + j // 2
        sx = i % 2
        sy = j % 2
        m = ti.Vector([0.0] * NV)
        for t in range(9):  # not unrolled: keeps the compiled kernel small
            a = t // 3
            b = t % 3
            w = self._wq[sx, a] * self._wq[sy, b]
            v = cell_state(self.coarse, pa, ci + a - 1, cj + b - 1)
            if wb > 0.0:
                v = (1.0 - wb) * v + wb * cell_state(self.coarse, pb, ci + a - 1, cj + b - 1)
            m += w * v
        rebuild_cell(self.fine, q, i, j, m, ti.static(self.c2f))

    @ti.kernel
    def _fill_ring(self, pa: ti.i32, pb: ti.i32, wb: ti.f32, reuse_old: ti.i32, q: ti.i32, sfirst: ti.i32,
                   sslots: ti.i32, sn: ti.i32, first: ti.i32, slots: ti.i32, n: ti.i32):
        # serial: a few thousand cells; a parallel loop's launch costs about 0.1 ms on this backend (measured
        # slower in parallel, docs/lbm_notes.md)
        ti.loop_config(serialize=True)
        for _ in range(1):
            # stage 1: the time-blended states of the coarse cells the ring reads, each computed once
            for t in range(sn):
                ci, cj = self._cell_of(t, sfirst, sslots)
                fi, fj = ci - self.pi0 + 1, cj - self.pj0 + 1
                v = self._cs[fi, fj]  # t_old's, left by the previous fill
                if not reuse_old:
                    v = cell_state(self.coarse, pa, ci, cj)
                if wb > 0.0:
                    v = (1.0 - wb) * v + wb * cell_state(self.coarse, pb, ci, cj)
                self._cs[fi, fj] = v
            # stage 2: quadratic interpolation of those states at the ring cells
            for t in range(n):
                i, j = self._cell_of(t, first, slots)
                ci = i // 2  # footprint index of the parent minus 1 (the stencil's first cell)
                cj = j // 2
                sx = i % 2
                sy = j % 2
                m = ti.Vector([0.0] * NV)
                for u in range(9):
                    a = u // 3
                    b = u % 3
                    m += (self._wq[sx, a] * self._wq[sy, b]) * self._cs[ci + a, cj + b]
                rebuild_cell(self.fine, q, i, j, m, ti.static(self.c2f))

    @ti.kernel
    def _fill(self, pa: ti.i32, pb: ti.i32, wb: ti.f32, q: ti.i32, first: ti.i32, slots: ti.i32, n: ti.i32):
        for t in range(n):
            i, j = self._cell_of(t, first, slots)
            self._fill_cell(pa, pb, wb, q, i, j)

    @ti.kernel
    def _restrict(self, pf: ti.i32, pc: ti.i32, first: ti.i32, slots: ti.i32, n: ti.i32):
        for t in range(n):
            I, J = self._cell_of(t, first, slots)
            si, wx = cubic_axis(2 * (I - self.pi0), self.i0, self.i1)
            sj, wy = cubic_axis(2 * (J - self.pj0), self.j0, self.j1)
            m = ti.Vector([0.0] * NV)
            for u in range(16):
                a = u // 4
                b = u % 4
                m += (wx[a] * wy[b]) * cell_state(self.fine, pf, si + a, sj + b)
            rebuild_cell(self.coarse, pc, I, J, m, ti.static(self.f2c))
