"""Direct-forcing immersed boundary for rigid elliptical bodies (paper Sec. II.A, Eqs. 5-8).

Each body is an ellipse (semi-axes a, b; a circle has a == b) described by its rigid-body state
(x, y, theta, vx, vy, omega) given from outside every step. Its outline carries Lagrangian markers at
equal arc length, about `spacing_lu` lattice cells apart; marker b has the arc length dS_b (and, in the
lattice-unit formulas below, the thickness of one cell, so its "volume" is dS_b dx).

One forcing pass per step, before `Fluid.step` (all in lattice units, dx = dt = 1):

1. the markers are placed at the bodies' positions of the step about to be computed (on the outline
   retracted by `retraction_lu` cells, default 0.3, Breugem 2012) and get the rigid desired velocity
   u^d = v + omega x (x_b - c);
2. interpolation (Eq. 5, second part): U_b = sum_x D(x - x_b) u(x), with u = (j + F/2)/rho built from
   the populations that the next step pulls in (`Fluid.pulled_moments`) and the force already spread in
   this pass; with no force yet, u is the unforced velocity u^noF(x_b, t + dt) of Eq. 5;
3. force (Eq. 5): df_b = 2 rho_b (u^d - U_b) / dt. The factor 2 belongs to the half-force (Guo) scheme
   of the core, u = (sum e f + F dt/2)/rho (Eq. 4): a cell velocity is moved by F dt/(2 rho), so the force
   that moves u^noF to u^d is 2 rho (u^d - u^noF)/dt;
4. spreading (Eq. 6): F(x) += D(x - x_b) df_b dS_b into the fluid's force field (`Fluid.add_force`);
5. multi-direct forcing (Luo, Wang, Fan, Cen & Cen 2007; Wang, Fan & Luo 2008): steps 2-4 are repeated
   `iterations` times, each pass correcting the slip left by the previous ones, f_b = sum of the passes.

Discrete delta (Eq. 7): D(x) = phi(x/dx) phi(y/dx) / dx^2. The extracted Eq. 8 is garbled; its first
branch is Peskin's 4-point function. The paper cites Yang, Zhang, Li & He (2009), "A smoothing technique
for discrete delta functions with application to immersed boundary method in moving boundary
simulations", J. Comput. Phys. 228, 7821-7836; their smoothed 4-point function (the default here,
kernel "yang4") is Peskin's 4-point function convolved with the unit box, r = |x|/dx:

    phi(r) = 3/8 + pi/32 - r^2/4                                                  r <= 1/2
           = 1/4 + (1 - r)/8 sqrt(-2 + 8r - 4r^2) - asin(sqrt(2) (r - 1))/8          1/2 <= r <= 3/2
           = 17/16 - pi/64 - 3r/4 + r^2/8 + (r - 2)/16 sqrt(-14 + 16r - 4r^2)
             + asin(sqrt(2) (r - 2))/16                                            3/2 <= r <= 5/2
           = 0                                                                     r >= 5/2

It has sum_j phi(r - j) = 1, sum_j (r - j) phi(r - j) = 0 for every r, continuous first and second
derivatives (Peskin's function is C1 only: its second derivative jumps at r = 1 and 2), and support
|r| < 5/2 (a 6-cell stencil per direction). Peskin's 4-point function
(`kernel="peskin4"`) is kept for comparison.

Outputs per body (case units through `LatticeUnits`): the hydrodynamic force and torque on the body,
minus the sum of the marker forces, torque about the body's centre (`IBMForces`); the measured slip
|U_b - u^d| after forcing (max and rms, lattice units); and, on request after the step, the momentum
and angular momentum of the fluid inside each ellipse (`enclosed_momentum`, for the internal-mass
correction of neutrally buoyant bodies, Suzuki & Inamuro 2011), integrated with a smooth indicator
H = clamp(1/2 - d, 0, 1) of the signed distance d to the outline (one cell wide ramp).

The immersed boundary owns the fluid's force field: each pass first zeroes the cells it spread into on
the previous step (the whole field on the first call), then spreads the new forces.

Each stage is a Taichi function with one loop over the markers (`_stage_*`); a forcing pass composes
them in one kernel launch (`_pass`), because on small levels the launches, not the arithmetic, cost.
Validation: docs/validation.md.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..errors import ConfigError, check_int, check_number
from ..units import LatticeUnits
from .fluid import Fluid
from .launch import Launcher

KERNELS = {"yang4": 2.5, "peskin4": 2.0}  # name -> support radius (cells)
DEFAULT_KERNEL = "yang4"
SQRT2 = math.sqrt(2.0)
# multi-direct forcing passes: chosen by measurement (docs/validation.md, "No-slip error")
DEFAULT_ITERATIONS = 4
# markers retracted into the body by this many cells (Breugem 2012); docs/validation.md, "Retraction"
DEFAULT_RETRACTION = 0.3


# ---------------------------------------------------------------------------------------------- kernels

def delta_yang4_np(r):
    """Smoothed 4-point function of Yang et al. (2009), numpy, elementwise in r (cells)."""
    r = np.abs(np.asarray(r, dtype=np.float64))
    out = np.zeros_like(r)
    m1 = r <= 0.5
    m2 = (r > 0.5) & (r <= 1.5)
    m3 = (r > 1.5) & (r < 2.5)
    r1, r2, r3 = r[m1], r[m2], r[m3]
    out[m1] = 3.0 / 8.0 + math.pi / 32.0 - r1 * r1 / 4.0
    out[m2] = (0.25 + (1.0 - r2) / 8.0 * np.sqrt(np.maximum(-2.0 + 8.0 * r2 - 4.0 * r2 * r2, 0.0))
               - np.arcsin(np.clip(math.sqrt(2.0) * (r2 - 1.0), -1.0, 1.0)) / 8.0)
    out[m3] = (17.0 / 16.0 - math.pi / 64.0 - 0.75 * r3 + r3 * r3 / 8.0
               + (r3 - 2.0) / 16.0 * np.sqrt(np.maximum(-14.0 + 16.0 * r3 - 4.0 * r3 * r3, 0.0))
               + np.arcsin(np.clip(math.sqrt(2.0) * (r3 - 2.0), -1.0, 1.0)) / 16.0)
    return out


def delta_peskin4_np(r):
    """Peskin's 4-point function, numpy, elementwise in r (cells)."""
    r = np.abs(np.asarray(r, dtype=np.float64))
    out = np.zeros_like(r)
    m1 = r < 1.0
    m2 = (r >= 1.0) & (r < 2.0)
    r1, r2 = r[m1], r[m2]
    out[m1] = (3.0 - 2.0 * r1 + np.sqrt(1.0 + 4.0 * r1 - 4.0 * r1 * r1)) / 8.0
    out[m2] = (5.0 - 2.0 * r2 - np.sqrt(np.maximum(-7.0 + 12.0 * r2 - 4.0 * r2 * r2, 0.0))) / 8.0
    return out


DELTA_NP = {"yang4": delta_yang4_np, "peskin4": delta_peskin4_np}


@ti.func
def delta_yang4(r):
    """Smoothed 4-point function of Yang et al. (2009), r in cells (Taichi, scalar)."""
    x = ti.abs(r)
    v = 0.0
    if x <= 0.5:
        v = 3.0 / 8.0 + math.pi / 32.0 - x * x / 4.0
    elif x <= 1.5:
        v = (0.25 + (1.0 - x) / 8.0 * ti.sqrt(ti.max(-2.0 + 8.0 * x - 4.0 * x * x, 0.0))
             - ti.asin(ti.min(ti.max(SQRT2 * (x - 1.0), -1.0), 1.0)) / 8.0)
    elif x < 2.5:
        v = (17.0 / 16.0 - math.pi / 64.0 - 0.75 * x + x * x / 8.0
             + (x - 2.0) / 16.0 * ti.sqrt(ti.max(-14.0 + 16.0 * x - 4.0 * x * x, 0.0))
             + ti.asin(ti.min(ti.max(SQRT2 * (x - 2.0), -1.0), 1.0)) / 16.0)
    return v


@ti.func
def delta_peskin4(r):
    """Peskin's 4-point function, r in cells (Taichi, scalar)."""
    x = ti.abs(r)
    v = 0.0
    if x < 1.0:
        v = (3.0 - 2.0 * x + ti.sqrt(1.0 + 4.0 * x - 4.0 * x * x)) / 8.0
    elif x < 2.0:
        v = (5.0 - 2.0 * x - ti.sqrt(ti.max(-7.0 + 12.0 * x - 4.0 * x * x, 0.0))) / 8.0
    return v


# ---------------------------------------------------------------------------------------------- markers

def ellipse_markers(a_lu: float, b_lu: float, spacing_lu: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Markers at equal arc length on the ellipse (x/a)^2 + (y/b)^2 = 1 (body frame, lattice units).

    Returns (points (N, 2), dS (N,)) with N = max(8, round(perimeter / spacing_lu)) and dS = perimeter / N.
    The first marker is at the +x tip (the body's forward axis).
    """
    s = np.linspace(0.0, 2.0 * math.pi, 4097)
    x, y = a_lu * np.cos(s), b_lu * np.sin(s)
    seg = np.hypot(np.diff(x), np.diff(y))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    perimeter = float(arc[-1])
    n = max(8, int(round(perimeter / spacing_lu)))
    target = np.arange(n) * perimeter / n
    t = np.interp(target, arc, s)
    pts = np.stack([a_lu * np.cos(t), b_lu * np.sin(t)], axis=1)
    return pts, np.full(n, perimeter / n)


# ---------------------------------------------------------------------------------------------- results

@dataclass(frozen=True)
class IBMForces:
    """What one forcing pass gives: per body, force (n, 2) and torque (n,) exerted by the fluid on the
    body (case units, per unit depth), the same in lattice units, and the no-slip residual at the markers
    after forcing (lattice velocity units; NaN if not measured)."""

    force: np.ndarray
    torque: np.ndarray
    force_lu: np.ndarray
    torque_lu: np.ndarray
    slip_max_lu: float
    slip_rms_lu: float
    iterations: int


@dataclass(frozen=True)
class EnclosedFluid:
    """Fluid inside each body (smooth indicator): momentum (n, 2), angular momentum about the body's centre
    (n,), and the indicator's area (n,), case units per unit depth; `*_lu` in lattice units."""

    momentum: np.ndarray
    angular_momentum: np.ndarray
    area: np.ndarray
    momentum_lu: np.ndarray
    angular_momentum_lu: np.ndarray
    area_lu: np.ndarray


# ---------------------------------------------------------------------------------------------- the IBM

@ti.data_oriented
class ImmersedBoundary:
    """Direct-forcing IBM for n rigid ellipses on one `Fluid` level; see the module docstring.

    fluid:     the `Fluid` (lattice units) whose force field this IBM owns.
    units:     its `LatticeUnits` (case <-> lattice conversion of states and outputs).
    semi_axes: [(a_i, b_i), ...] per body, case units (a along the body's axis theta).
    origin:    case coordinates of the lattice corner (0, 0) (cell (i, j) is centred at
               origin + (i + 1/2, j + 1/2) dx); an attribute, so a moving window can shift it.
    retraction_lu: markers on the ellipse with semi-axes (a - r, b - r), r in cells: the diffuse
               interface makes the body look larger by a fraction of a cell (Breugem 2012 retracts by
               0.3 dx, the default here; measured in docs/validation.md). The enclosed-fluid indicator
               keeps (a, b).
    """

    def __init__(self, fluid: Fluid, units: LatticeUnits, semi_axes, *, kernel: str = DEFAULT_KERNEL,
                 iterations: int = DEFAULT_ITERATIONS, spacing_lu: float = 1.0, origin=(0.0, 0.0),
                 measure_slip: bool = True, retraction_lu: float = DEFAULT_RETRACTION):
        if kernel not in KERNELS:
            raise ConfigError("ibm.kernel", kernel, f"must be one of {', '.join(KERNELS)}")
        self.fluid = fluid
        self.units = units
        self.kernel = kernel
        self.iterations = check_int("ibm.iterations", iterations, lo=1, hi=50)
        self.spacing_lu = check_number("ibm.spacing_lu", spacing_lu, lo=0.2, hi=2.0)
        self.measure_slip = bool(measure_slip)
        self.retraction_lu = check_number("ibm.retraction_lu", retraction_lu, lo=0.0, hi=1.0)
        self.origin = (float(origin[0]), float(origin[1]))
        axes = np.asarray(semi_axes, dtype=float).reshape(-1, 2)
        if len(axes) == 0 or not np.all(np.isfinite(axes)) or np.any(axes <= 0):
            raise ConfigError("ibm.semi_axes", axes.tolist(), "must be a list of (a, b) > 0, one per body")
        self.semi_axes = axes
        self.n_bodies = len(axes)
        axes_lu = axes / units.dx

        pts, ds, body = [], [], []
        if np.any(axes_lu <= self.retraction_lu + 1.0):
            raise ConfigError("ibm.semi_axes", axes.tolist(), "must exceed (1 + retraction) lattice cells")
        for k, (a, b) in enumerate(axes_lu):
            p, d = ellipse_markers(a - self.retraction_lu, b - self.retraction_lu, self.spacing_lu)
            pts.append(p)
            ds.append(d)
            body.append(np.full(len(p), k))
        self.markers_per_body = tuple(len(p) for p in pts)
        self.n_markers = int(sum(self.markers_per_body))
        # stencil: first cell floor(X - 1/2) - lo, width w (covers the support radius)
        support = KERNELS[kernel]
        self._lo = int(math.ceil(support - 0.5))  # 2 for yang4, 1 for peskin4
        self._w = 2 * self._lo + 2  # 6 / 4

        n, nb = self.n_markers, self.n_bodies
        self._local = ti.Vector.field(2, ti.f32, shape=n)
        self._ds = ti.field(ti.f32, shape=n)
        self._body = ti.field(ti.i32, shape=n)
        self._axes = ti.Vector.field(2, ti.f32, shape=nb)
        self._state = ti.field(ti.f32, shape=(nb, 6))  # lattice units: x, y, theta, vx, vy, omega
        self._x = ti.Vector.field(2, ti.f32, shape=n)
        self._ud = ti.Vector.field(2, ti.f32, shape=n)
        self._u = ti.Vector.field(2, ti.f32, shape=n)
        self._rho = ti.field(ti.f32, shape=n)
        self._fm = ti.Vector.field(2, ti.f32, shape=n)  # marker force density, sum of the passes
        # kernel weights of each marker's stencil columns/rows, computed once per placement (phi costs a
        # sqrt and an asin; the passes reuse them)
        self._wx = ti.field(ti.f32, shape=(n, self._w))
        self._wy = ti.field(ti.f32, shape=(n, self._w))
        # and the wrapped column / row of each stencil column / row (row -1: outside a closed wall)
        self._si = ti.field(ti.i32, shape=(n, self._w))
        self._sj = ti.field(ti.i32, shape=(n, self._w))
        # the pulled moments (rho, jx, jy, exists) of each marker's stencil cells: fixed during a pass (only
        # the force changes between its iterations), gathered once
        self._pm = ti.Vector.field(4, ti.f32, shape=(n, self._w * self._w))
        # results, written by the kernels straight into numpy arrays (a field's to_numpy costs a launch):
        # rows 0..nb-1 force x, y, torque on the fluid per body; row nb: max |U - u^d|, sum |U - u^d|^2, unused
        self._red = np.zeros((nb + 1, 3), dtype=np.float32)
        self._enc = np.zeros((nb, 4), dtype=np.float32)  # momentum x, y, angular momentum, area

        self._local.from_numpy(np.concatenate(pts).astype(np.float32))
        self._ds.from_numpy(np.concatenate(ds).astype(np.float32))
        self._body.from_numpy(np.concatenate(body).astype(np.int32))
        self._axes.from_numpy(axes_lu.astype(np.float32))
        self._fresh = True
        self._placed = False
        self._launch_move_pass = Launcher(self, "_move_pass")
        self._launch_enclosed = Launcher(self, "_enclosed")

    # ------------------------------------------------------------------ conversion of states

    def states_to_lu(self, states) -> np.ndarray:
        """(n, 6) case-unit states (x, y, theta, vx, vy, omega) to lattice units (positions from the
        lattice corner, velocities in cells per step, omega in radians per step)."""
        s = np.asarray(states, dtype=np.float64).reshape(self.n_bodies, 6)
        if not np.all(np.isfinite(s)):
            raise ConfigError("ibm.states", "non-finite", "body states must be finite")
        u = self.units
        out = np.empty_like(s)
        out[:, 0] = u.length_to_lu(s[:, 0] - self.origin[0])
        out[:, 1] = u.length_to_lu(s[:, 1] - self.origin[1])
        out[:, 2] = s[:, 2]
        out[:, 3] = u.velocity_to_lu(s[:, 3])
        out[:, 4] = u.velocity_to_lu(s[:, 4])
        out[:, 5] = s[:, 5] * u.dt
        return out

    def rebase(self, origin) -> None:
        """The lattice moved under the bodies (a window shift by whole cells): re-express the placed bodies and
        markers in lattice units from the new `origin`, so that what is measured before the next placement (the
        enclosed fluid) is measured where the bodies are."""
        origin = (float(origin[0]), float(origin[1]))
        shift = [(new - old) / self.units.dx for new, old in zip(origin, self.origin)]
        cells = [round(v) for v in shift]
        if any(abs(v - c) > 1e-6 for v, c in zip(shift, cells)):
            raise ConfigError("ibm.origin", origin, f"must move by whole cells from {self.origin}")
        self.origin = origin
        if not self._placed or not any(cells):
            return
        state = self._state.to_numpy()
        state[:, 0] -= cells[0]
        state[:, 1] -= cells[1]
        self._state.from_numpy(state)
        self._x.from_numpy(self._x.to_numpy() - np.array(cells, dtype=np.float32))

    def set_states(self, states) -> None:
        """Body states (n, 6) in case units for the step about to be computed; places the markers."""
        self.set_states_lu(self.states_to_lu(states))

    def set_states_lu(self, states_lu) -> None:
        self._move(self._states_f32(states_lu), bool(self._placed))  # zero the cells the previous markers
        self._placed = True  # spread into, place the new ones

    def _states_f32(self, states_lu) -> np.ndarray:
        """Lattice-unit states as the kernels take them; the first placement clears the fluid's force field."""
        s = np.ascontiguousarray(np.asarray(states_lu, dtype=np.float32).reshape(self.n_bodies, 6))
        if self._fresh:
            self.fluid.clear_force()
            self._fresh = False
        return s

    # ------------------------------------------------------------------ the forcing pass

    def apply(self, states=None, *, states_lu=None) -> IBMForces:
        """One forcing pass for the next `Fluid.step`: place markers (case-unit `states` or `states_lu`,
        or keep the last ones), interpolate, force, spread, `iterations` times; return the forces.
        All stages run in one kernel launch (`_move_pass` with new states, else `_pass`): small levels are
        launch-bound."""
        n_iter = check_int("ibm.iterations", self.iterations, lo=1, hi=50)
        if states is not None:
            states_lu = self.states_to_lu(states)
        if states_lu is not None:  # move and force in one launch
            s = self._states_f32(states_lu)
            self._launch_move_pass(s, bool(self._placed), self.fluid.parity, n_iter, int(self.measure_slip), self._red)
            self._placed = True
        elif not self._placed:
            raise ConfigError("ibm.states", None, "give the body states before the first forcing pass")
        else:
            self._pass(self.fluid.parity, n_iter, int(self.measure_slip), self._red)
        return self._forces(self.measure_slip)

    def interpolate_lu(self) -> np.ndarray:
        """(n_markers, 2) velocity (j + F/2)/rho of the next step interpolated to the markers, lattice units."""
        self._interpolate(self.fluid.parity)
        return self._u.to_numpy()

    def spread_lu(self, marker_force_lu) -> IBMForces:
        """Spread given marker force densities (n_markers, 2) (lattice units) instead of computing them;
        for tests and diagnostics. Resets the force field around the markers first."""
        f = np.asarray(marker_force_lu, dtype=np.float32).reshape(self.n_markers, 2)
        if not self._placed:
            raise ConfigError("ibm.states", None, "give the body states before spreading")
        self._fm.from_numpy(np.ascontiguousarray(f))
        self._spread_given(self._red)
        return self._forces(False)

    def _forces(self, with_slip: bool) -> IBMForces:
        red = self._red.astype(np.float64)
        sums = red[: self.n_bodies]
        slip_max = slip_rms = float("nan")
        if with_slip:
            slip_max, slip_rms = float(red[-1, 0]), float(math.sqrt(max(red[-1, 1], 0.0) / self.n_markers))
        force_lu = -sums[:, :2]
        torque_lu = -sums[:, 2]
        u = self.units
        force = u.force_from_lu(force_lu)
        torque = u.force_from_lu(torque_lu) * u.dx
        return IBMForces(force, torque, force_lu, torque_lu, slip_max, slip_rms, self.iterations)

    # ------------------------------------------------------------------ enclosed fluid

    def enclosed_momentum(self) -> EnclosedFluid:
        """Momentum and angular momentum (about each centre) of the fluid inside each body, from the fluid's
        current state (call after `Fluid.step`, before the next forcing pass changes the force field)."""
        if not self._placed:
            raise ConfigError("ibm.states", None, "give the body states first")
        self._launch_enclosed(self.fluid.parity, self._enc)
        e = self._enc.astype(np.float64)
        u = self.units
        mom_scale = u.rho * u.dx ** 3 / u.dt
        return EnclosedFluid(e[:, :2] * mom_scale, e[:, 2] * mom_scale * u.dx, e[:, 3] * u.dx ** 2,
                             e[:, :2].copy(), e[:, 2].copy(), e[:, 3].copy())

    # ------------------------------------------------------------------ marker access (numpy, lattice units)

    def marker_positions_lu(self) -> np.ndarray:
        return self._x.to_numpy()

    def desired_velocity_lu(self) -> np.ndarray:
        return self._ud.to_numpy()

    def marker_force_lu(self) -> np.ndarray:
        """(n_markers, 2) marker force density on the fluid (sum of the passes), lattice units."""
        return self._fm.to_numpy()

    def marker_ds_lu(self) -> np.ndarray:
        return self._ds.to_numpy()

    def marker_body(self) -> np.ndarray:
        return self._body.to_numpy()

    # ------------------------------------------------------------------ Taichi internals

    @ti.func
    def _phi(self, r):
        v = 0.0
        if ti.static(self.kernel == "yang4"):
            v = delta_yang4(r)
        else:
            v = delta_peskin4(r)
        return v

    @ti.func
    def _cell(self, i, j):
        """Wrapped cell indices and whether the cell exists (y is closed when the fluid has walls)."""
        nx, ny = ti.static(self.fluid.nx, self.fluid.ny)
        ii = ((i % nx) + nx) % nx
        jj = j
        ok = True
        if ti.static(self.fluid.walls):
            ok = 0 <= j < ny
            jj = ti.min(ti.max(j, 0), ny - 1)
        else:
            jj = ((j % ny) + ny) % ny
        return ii, jj, ok

    # Stages: Taichi functions, each a loop over the markers, composed by the kernels below. Every kernel here
    # runs serially (one outer loop of one iteration, `ti.loop_config(serialize=True)`): a few hundred markers
    # cost microseconds, a parallel loop's launch on this CPU backend about 0.1 ms.

    @ti.func
    def _stencil_origin(self, b):
        """First cell (i0, j0) of marker b's stencil (unwrapped)."""
        x = self._x[b]
        return (ti.cast(ti.floor(x[0] - 0.5), ti.i32) - ti.static(self._lo),
                ti.cast(ti.floor(x[1] - 0.5), ti.i32) - ti.static(self._lo))

    @ti.func
    def _stage_clear(self):
        """Zero the fluid force in the stencils of the markers where they are now."""
        for b in range(self.n_markers):
            for di in range(ti.static(self._w)):
                ii = self._si[b, di]
                for dj in range(ti.static(self._w)):
                    jj = self._sj[b, dj]
                    if jj >= 0:
                        self.fluid.zero_force(ii, jj)

    @ti.func
    def _stage_place(self, states: ti.template()):
        """Body states (lattice units) in; marker positions, rigid desired velocities and stencil weights out."""
        for k in range(self.n_bodies):
            for c in ti.static(range(6)):
                self._state[k, c] = states[k, c]
        for b in range(self.n_markers):
            k = self._body[b]
            th = self._state[k, 2]
            om = self._state[k, 5]
            c, s = ti.cos(th), ti.sin(th)
            l = self._local[b]
            rx = c * l[0] - s * l[1]
            ry = s * l[0] + c * l[1]
            x = ti.Vector([self._state[k, 0] + rx, self._state[k, 1] + ry])
            self._x[b] = x
            self._ud[b] = ti.Vector([self._state[k, 3] - om * ry, self._state[k, 4] + om * rx])
            self._fm[b] = ti.Vector([0.0, 0.0])
            i0, j0 = self._stencil_origin(b)
            for d in ti.static(range(self._w)):
                self._wx[b, d] = self._phi(ti.cast(i0 + d, ti.f32) + 0.5 - x[0])
                self._wy[b, d] = self._phi(ti.cast(j0 + d, ti.f32) + 0.5 - x[1])
                ii, jj, ok = self._cell(i0 + d, j0 + d)
                self._si[b, d] = ii
                self._sj[b, d] = ti.select(ok, jj, -1)

    @ti.func
    def _stage_reset_marker_force(self):
        for b in range(self.n_markers):
            self._fm[b] = ti.Vector([0.0, 0.0])

    @ti.func
    def _stage_gather(self, p):
        """The moments (rho, j) of the populations the next step pulls into each stencil cell (Eq. 5's
        u^noF = j / rho), once per pass."""
        for b in range(self.n_markers):
            for di in range(ti.static(self._w)):
                ii = self._si[b, di]
                for dj in range(ti.static(self._w)):
                    jj = self._sj[b, dj]
                    m = ti.Vector([1.0, 0.0, 0.0, 0.0])
                    if jj >= 0:
                        rho, jx, jy = self.fluid.pulled_moments(p, ii, jj)
                        m = ti.Vector([rho, jx, jy, 1.0])
                    self._pm[b, di * ti.static(self._w) + dj] = m

    @ti.func
    def _stage_interpolate(self):
        """U_b = sum_x D u(x), u = (j + F/2)/rho with the gathered j, rho and the force spread so far (Eq. 5)."""
        for b in range(self.n_markers):
            ux = 0.0
            uy = 0.0
            rb = 0.0
            for di in range(ti.static(self._w)):
                wx = self._wx[b, di]
                ii = self._si[b, di]
                for dj in range(ti.static(self._w)):
                    jj = self._sj[b, dj]
                    if jj >= 0:
                        m = self._pm[b, di * ti.static(self._w) + dj]
                        fx, fy = self.fluid.cell_force(ii, jj)
                        wgt = wx * self._wy[b, dj]
                        ux += wgt * (m[1] + 0.5 * fx) / m[0]
                        uy += wgt * (m[2] + 0.5 * fy) / m[0]
                        rb += wgt * m[0]
            self._u[b] = ti.Vector([ux, uy])
            self._rho[b] = rb

    @ti.func
    def _spread_one(self, b, fx, fy):
        ds = self._ds[b]
        for di in range(ti.static(self._w)):
            wx = self._wx[b, di] * ds
            ii = self._si[b, di]
            for dj in range(ti.static(self._w)):
                jj = self._sj[b, dj]
                if jj >= 0:
                    wy = self._wy[b, dj]
                    self.fluid.add_force(ii, jj, wx * wy * fx, wx * wy * fy)

    @ti.func
    def _stage_force_spread(self):
        """Eq. 5 (dt = 1) at each marker, accumulated over the passes, and Eq. 6 into the fluid."""
        for b in range(self.n_markers):
            df = 2.0 * self._rho[b] * (self._ud[b] - self._u[b])
            self._fm[b] += df
            self._spread_one(b, df[0], df[1])

    @ti.func
    def _stage_measure_slip(self, out: ti.template()):
        nb = ti.static(self.n_bodies)
        emax = 0.0
        e2 = 0.0
        for b in range(self.n_markers):
            e = (self._u[b] - self._ud[b]).norm()
            emax = ti.max(emax, e)
            e2 += e * e
        out[nb, 0] = emax
        out[nb, 1] = e2
        out[nb, 2] = 0.0

    @ti.func
    def _stage_reduce(self, out: ti.template()):
        """Per body: the force on the fluid sum f_b dS_b and its torque about the body's centre."""
        for k in range(self.n_bodies):
            for c in ti.static(range(3)):
                out[k, c] = 0.0
        for b in range(self.n_markers):
            k = self._body[b]
            f = self._fm[b] * self._ds[b]
            rx = self._x[b][0] - self._state[k, 0]
            ry = self._x[b][1] - self._state[k, 1]
            out[k, 0] += f[0]
            out[k, 1] += f[1]
            out[k, 2] += rx * f[1] - ry * f[0]

    @ti.kernel
    def _move(self, states: ti.types.ndarray(dtype=ti.f32, ndim=2), clear_old: ti.template()):
        ti.loop_config(serialize=True)
        for _ in range(1):
            if ti.static(clear_old):
                self._stage_clear()
            self._stage_place(states)

    @ti.func
    def _stage_forcing(self, p, n_iter, extra, out: ti.template()):
        """The forcing pass: reset the stencils and the marker forces; gather the pulled moments; n_iter x
        (interpolate, force, spread); with extra = 1 one more interpolation for the slip after forcing; the
        per-body sums into `out`. The stencil reset is needed even right after a move: a window shift moves the
        force field under markers that still hold their old lattice positions, so the move's reset of the old
        stencils can miss cells that the shifted force now occupies."""
        self._stage_clear()
        self._stage_reset_marker_force()
        self._stage_gather(p)
        for it in range(n_iter + extra):
            self._stage_interpolate()
            if it < n_iter:
                self._stage_force_spread()
        self._stage_measure_slip(out)
        self._stage_reduce(out)

    @ti.kernel
    def _pass(self, p: ti.i32, n_iter: ti.i32, extra: ti.i32, out: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self._stage_forcing(p, n_iter, extra, out)

    @ti.kernel
    def _move_pass(self, states: ti.types.ndarray(dtype=ti.f32, ndim=2), clear_old: ti.template(), p: ti.i32,
                   n_iter: ti.i32, extra: ti.i32, out: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        """`_move` then `_pass` in one launch (the coupled step's: one launch fewer per fluid step)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            if ti.static(clear_old):
                self._stage_clear()
            self._stage_place(states)
            self._stage_forcing(p, n_iter, extra, out)

    @ti.kernel
    def _interpolate(self, p: ti.i32):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self._stage_gather(p)
            self._stage_interpolate()

    @ti.kernel
    def _spread_given(self, out: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self._stage_clear()
            for b in range(self.n_markers):
                f = self._fm[b]
                self._spread_one(b, f[0], f[1])
            self._stage_reduce(out)

    @ti.kernel
    def _enclosed(self, p: ti.i32, out: ti.types.ndarray(dtype=ti.f32, ndim=2)):
        """Smooth-indicator integrals over each body's bounding box (serial: a few thousand cells)."""
        ti.loop_config(serialize=True)
        for k in range(self.n_bodies):
            for c in ti.static(range(4)):
                out[k, c] = 0.0
            cx = self._state[k, 0]
            cy = self._state[k, 1]
            th = self._state[k, 2]
            a = self._axes[k][0]
            bb = self._axes[k][1]
            c, s = ti.cos(th), ti.sin(th)
            # half extents of the rotated ellipse's bounding box, plus the indicator ramp and a margin
            hx = ti.sqrt((a * c) ** 2 + (bb * s) ** 2) + 2.0
            hy = ti.sqrt((a * s) ** 2 + (bb * c) ** 2) + 2.0
            ilo = ti.cast(ti.floor(cx - hx), ti.i32)
            jlo = ti.cast(ti.floor(cy - hy), ti.i32)
            ni = ti.cast(ti.floor(cx + hx), ti.i32) - ilo + 1
            nj = ti.cast(ti.floor(cy + hy), ti.i32) - jlo + 1
            for di in range(ni):
                for dj in range(nj):
                    i = ilo + di
                    j = jlo + dj
                    dx = ti.cast(i, ti.f32) + 0.5 - cx
                    dy = ti.cast(j, ti.f32) + 0.5 - cy
                    xl = c * dx + s * dy
                    yl = -s * dx + c * dy
                    q = ti.sqrt((xl / a) ** 2 + (yl / bb) ** 2)
                    h = 1.0
                    if q > 0.25:  # signed distance ~ (q - 1) / |grad q|
                        g = ti.sqrt((xl / (a * a)) ** 2 + (yl / (bb * bb)) ** 2) / q
                        d = (q - 1.0) / g
                        h = ti.min(ti.max(0.5 - d, 0.0), 1.0)
                    if h > 0.0:
                        ii, jj, ok = self._cell(i, j)
                        if ok:
                            rho, jx, jy = self.fluid.cell_moments(p, ii, jj)
                            fx, fy = self.fluid.cell_force(ii, jj)
                            mx = jx - 0.5 * fx
                            my = jy - 0.5 * fy
                            out[k, 0] += h * mx
                            out[k, 1] += h * my
                            out[k, 2] += h * (dx * my - dy * mx)
                            out[k, 3] += h
