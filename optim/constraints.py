"""Hard linear constraints on the optimised parameters and the mapping layer that enforces them.

The feasible set is given by its H-representation (Eq. 16)

    C = {x in R^m | A_ub x <= b_ub, A_eq x == b_eq}

and converted once, with the double description method (pycddlib), to its V-representation (Eqs. 17-18)

    C = conv(V) + cone(R) + lin(L),

vertices V (n_v, m), extreme rays R (n_r, m) and lines L (n_l, m). The actor of the single-step PPO outputs
n_v + n_r + n_l latent coefficients z, and `FeasibleSet.map` sends them into C:

    x = sum_i softmax(z_V)_i v_i + sum_j |z_R|_j r_j + sum_k (z_L)_k l_k,

so every candidate is feasible by construction, whatever the actor outputs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from swimopt.optim.linexpr import Row, format_linear, parse_constraint, parse_expression, resolve_substitutions
from swimopt.solver.errors import ConfigError, check_known_keys

__all__ = ["LinearConstraints", "FeasibleSet", "InfeasibleError", "inspect_constraints", "relative_violation"]

_TIGHT = 1e-10      # relative tolerance for "row holds with equality on the whole set" and vertex verification
_SNAP = 1e-12       # round-off cleaning of cdd output


class InfeasibleError(ConfigError):
    """The constraints admit no point, or (unless allowed) only a set flatter than its free parameters."""


def _floats(values: Any, field: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) + 0.0 for v in values)   # + 0.0 turns -0.0 into 0.0
    except (TypeError, ValueError):
        raise ConfigError(field, values, "must be a list of numbers") from None
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(field, values, "numbers must be finite")
    return out


def _matrix(rows: Any, m: int, field: str) -> tuple[tuple[float, ...], ...]:
    out = tuple(_floats(row, f"{field}[{i}]") for i, row in enumerate(rows))
    for i, row in enumerate(out):
        if len(row) != m:
            raise ConfigError(f"{field}[{i}]", list(row), f"must have {m} coefficients, one per parameter")
    return out


@dataclass(frozen=True)
class LinearConstraints:
    """H-representation `A_ub x <= b_ub`, `A_eq x == b_eq` over `names` (Eq. 16), stored as tuples (hashable).

    `derived` holds derived parameters `(name, coeffs, constant)` meaning `name = coeffs . x + constant`
    (e.g. `L2 = 3 - L1 - L3`); they are not optimised, only recorded so callers can evaluate them.
    """
    names: tuple[str, ...]
    ub_rows: tuple[tuple[float, ...], ...] = ()
    ub_rhs: tuple[float, ...] = ()
    eq_rows: tuple[tuple[float, ...], ...] = ()
    eq_rhs: tuple[float, ...] = ()
    derived: tuple[tuple[str, tuple[float, ...], float], ...] = ()

    def __post_init__(self):
        names = tuple(self.names) if not isinstance(self.names, str) else (self.names,)
        if not names or not all(isinstance(n, str) and n.isidentifier() for n in names):
            raise ConfigError("constraints.names", list(names), "must be a non-empty list of identifiers")
        if len(set(names)) != len(names):
            raise ConfigError("constraints.names", list(names), "parameter names must be unique")
        m = len(names)
        fix = {"names": names,
               "ub_rows": _matrix(self.ub_rows, m, "constraints.A_ub"),
               "ub_rhs": _floats(self.ub_rhs, "constraints.b_ub"),
               "eq_rows": _matrix(self.eq_rows, m, "constraints.A_eq"),
               "eq_rhs": _floats(self.eq_rhs, "constraints.b_eq"),
               "derived": tuple((str(n), _matrix([c], m, f"constraints.derived.{n}")[0],
                                 _floats([k], f"constraints.derived.{n}")[0]) for n, c, k in self.derived)}
        for rows, rhs in (("ub_rows", "ub_rhs"), ("eq_rows", "eq_rhs")):
            if len(fix[rows]) != len(fix[rhs]):
                raise ConfigError(f"constraints.{rhs}", list(fix[rhs]),
                                  f"must have one value per row ({len(fix[rows])})")
        for key, value in fix.items():
            object.__setattr__(self, key, value)

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def A_ub(self) -> np.ndarray:
        return np.array(self.ub_rows, dtype=float).reshape(-1, self.dim)

    @property
    def b_ub(self) -> np.ndarray:
        return np.array(self.ub_rhs, dtype=float)

    @property
    def A_eq(self) -> np.ndarray:
        return np.array(self.eq_rows, dtype=float).reshape(-1, self.dim)

    @property
    def b_eq(self) -> np.ndarray:
        return np.array(self.eq_rhs, dtype=float)

    def rows_text(self) -> list[str]:
        """Every row as readable text, inequalities first."""
        return ([format_linear(a, self.names, b, "<=") for a, b in zip(self.ub_rows, self.ub_rhs)]
                + [format_linear(a, self.names, b, "==") for a, b in zip(self.eq_rows, self.eq_rhs)])

    def derived_values(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Values of the derived parameters at points `x` (..., m)."""
        x = np.asarray(x, dtype=float)
        return {n: x @ np.array(c) + k for n, c, k in self.derived}

    def to_dict(self) -> dict:
        return {"names": list(self.names), "A_ub": [list(r) for r in self.ub_rows], "b_ub": list(self.ub_rhs),
                "A_eq": [list(r) for r in self.eq_rows], "b_eq": list(self.eq_rhs),
                "derived": [{"name": n, "coeffs": list(c), "constant": k} for n, c, k in self.derived]}

    @classmethod
    def from_dict(cls, data: Mapping) -> "LinearConstraints":
        if not isinstance(data, Mapping) or "names" not in data:
            raise ConfigError("constraints", data, "must be a mapping with names, A_ub, b_ub, A_eq, b_eq")
        check_known_keys("constraints", data, ("names", "A_ub", "b_ub", "A_eq", "b_eq", "derived"), "constraints")
        try:
            derived = tuple((d["name"], d["coeffs"], d["constant"]) for d in data.get("derived", ()))
        except (TypeError, KeyError):
            raise ConfigError("constraints.derived", data.get("derived"),
                              "must be a list of {name, coeffs, constant}") from None
        return cls(tuple(data["names"]), data.get("A_ub", ()), data.get("b_ub", ()), data.get("A_eq", ()),
                   data.get("b_eq", ()), derived)

    @classmethod
    def build(cls, names: Sequence[str], bounds: Mapping[str, tuple[Any, Any]] | None = None,
              rows: Sequence[str] = (), substitutions: Mapping[str, str] | None = None,
              field: str = "constraints") -> "LinearConstraints":
        """Assemble the H-representation from per-parameter `bounds` {name: (lo, hi)} (None = open side;
        numbers or constant expressions such as "-2*pi"; derived names allowed), text `rows` such as
        "0 <= A2 <= A1 <= 1", and derived parameters `substitutions` {"L2": "3 - L1 - L3"}."""
        names = tuple(names) if not isinstance(names, str) else (names,)
        cls(names)  # validates the names
        subs = resolve_substitutions(names, substitutions, f"{field}.substitutions")
        parsed: list[Row] = []
        for name, pair in (bounds or {}).items():
            where = f"{field}.bounds.{name}"
            if name not in names and name not in subs:
                raise ConfigError(where, pair, "unknown name; known names are " + ", ".join(list(names) + list(subs)))
            if isinstance(pair, (str, bytes)) or not hasattr(pair, "__len__") or len(pair) != 2:
                raise ConfigError(where, pair, "must be a pair (lo, hi); use None for an open side")
            lo, hi = (_bound(v, f"{where}[{k}]") for k, v in enumerate(pair))
            if lo is not None and hi is not None and lo > hi:
                raise ConfigError(where, pair, "the lower bound must be <= the upper bound")
            coeffs, const = parse_expression(name, names, subs, where)
            text = f"{lo} <= {name} <= {hi}"
            if lo is not None and lo == hi:
                parsed.append(Row(coeffs, lo - const, "==", text))
                continue
            if lo is not None:
                parsed.append(Row(-coeffs, const - lo, "<=", text))
            if hi is not None:
                parsed.append(Row(coeffs, hi - const, "<=", text))
        if isinstance(rows, str):
            rows = [rows]
        for i, text in enumerate(rows):
            parsed.extend(parse_constraint(text, names, subs, f"{field}.rows[{i}]"))
        ub = [r for r in parsed if r.kind == "<="]
        eq = [r for r in parsed if r.kind == "=="]
        return cls(names, [r.coeffs for r in ub], [r.rhs for r in ub], [r.coeffs for r in eq],
                   [r.rhs for r in eq], tuple((n, c, k) for n, (c, k) in subs.items()))


def _bound(value: Any, field: str) -> float | None:
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isinf(value)):
        return None
    if isinstance(value, str):
        coeffs, const = parse_expression(value, (), None, field)
        return const
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise ConfigError(field, value, "must be a number, a constant expression such as '-2*pi', or None")
    return float(value)


def relative_violation(A: np.ndarray, b: np.ndarray, x: np.ndarray, equality: bool = False) -> np.ndarray:
    """Per point and row, how much `A x <= b` (or `==`) fails, relative to |A||x| + |b| + 1 (0 if it holds)."""
    x = np.asarray(x, dtype=float)
    gap = x @ A.T - b
    scale = np.abs(x) @ np.abs(A).T + np.abs(b) + 1.0
    return (np.abs(gap) if equality else np.maximum(gap, 0.0)) / scale


# ------------------------------------------------------------------------------------------------------------------
# H -> V conversion (Eqs. 16-18)

def _box(A: np.ndarray, b: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Centre and power-of-two width per parameter from its single-parameter bounds (0 and 1 where open)."""
    lo, hi = np.full(m, -np.inf), np.full(m, np.inf)
    for a, rhs in zip(A, b):
        nz = np.flatnonzero(a)
        if len(nz) == 1:
            j = nz[0]
            if a[j] > 0:
                hi[j] = min(hi[j], rhs / a[j])
            else:
                lo[j] = max(lo[j], rhs / a[j])
    has_lo, has_hi = np.isfinite(lo), np.isfinite(hi)
    lo, hi = np.where(has_lo, lo, 0.0), np.where(has_hi, hi, 0.0)
    boxed = has_lo & has_hi & (hi > lo)
    centre = np.where(boxed, (lo + hi) / 2, np.where(has_lo, lo, hi))
    return centre, np.where(boxed, _pow2(np.where(boxed, hi - lo, 1.0)), 1.0)


def _pow2(v: np.ndarray) -> np.ndarray:
    return 2.0 ** np.round(np.log2(v))


def _generators(A: np.ndarray, b: np.ndarray, A_eq: np.ndarray, b_eq: np.ndarray, row_order=None):
    """Raw V-representation (vertices, rays, lines) from pycddlib, or None when the set is empty.

    cdd works on y with x = centre + D y (centre and power-of-two widths from the parameter bounds) and
    power-of-two row scaling, which keeps float cdd out of trouble on badly scaled parameters."""
    import cdd

    m = A.shape[1]
    keep = np.abs(A).max(axis=1, initial=0.0) > 0
    keep_eq = np.abs(A_eq).max(axis=1, initial=0.0) > 0
    if np.any(b[~keep] < 0) or np.any(b_eq[~keep_eq] != 0):   # a row 0 <= b < 0 or 0 == b != 0
        return None
    A, b, A_eq, b_eq = A[keep], b[keep], A_eq[keep_eq], b_eq[keep_eq]
    centre, D = _box(A, b, m)
    b, b_eq = b - A @ centre, b_eq - A_eq @ centre
    A, A_eq = A * D, A_eq * D
    s, s_eq = _pow2(np.abs(A).max(axis=1, initial=0.0)), _pow2(np.abs(A_eq).max(axis=1, initial=0.0))
    rows = np.vstack([np.hstack([(b / s)[:, None], -A / s[:, None]]),
                      np.hstack([(b_eq / s_eq)[:, None], -A_eq / s_eq[:, None]]),
                      np.eye(1, m + 1)])   # 1 >= 0 keeps a vertex for pointed cones
    mat = cdd.matrix_from_array(rows.tolist(), lin_set=range(len(b), len(b) + len(b_eq)),
                                rep_type=cdd.RepType.INEQUALITY)
    try:
        gen = cdd.copy_generators(cdd.polyhedron_from_matrix(mat, row_order))
    except RuntimeError as err:   # "Numerical inconsistency is found"
        raise _IllConditioned(str(err)) from None
    arr = np.array(gen.array, dtype=float).reshape(-1, m + 1)
    if len(arr) == 0:
        return None
    is_line = np.isin(np.arange(len(arr)), list(gen.lin_set))
    # float cdd may return a ray as [4e-16, r]: a "point" at 1e16 that would hide the ray
    is_point = (arr[:, 0] > 1e-13 * np.abs(arr[:, 1:]).max(axis=1, initial=0.0)) & ~is_line
    if not is_point.any():
        raise _IllConditioned("no vertex")
    return (centre + arr[is_point, 1:] / arr[is_point, :1] * D, arr[~is_point & ~is_line, 1:] * D,
            arr[is_line, 1:] * D)


class _IllConditioned(Exception):
    """float cdd failed on these constraints (retried with other row orders)."""


def _is_empty_lp(A, b, A_eq, b_eq) -> bool:
    """Second opinion (HiGHS LP) before calling a set empty."""
    from scipy.optimize import linprog

    res = linprog(np.zeros(A.shape[1]), A_ub=A if len(A) else None, b_ub=b if len(A) else None,
                  A_eq=A_eq if len(A_eq) else None, b_eq=b_eq if len(A_eq) else None, bounds=(None, None))
    return res.status == 2


def _unit_rows(M: np.ndarray) -> np.ndarray:
    """Rows scaled to max-abs 1, tiny entries snapped to 0, exact duplicates and zero rows dropped."""
    if len(M) == 0:
        return M
    M = M / np.abs(M).max(axis=1, keepdims=True)
    M[np.abs(M) < _SNAP] = 0.0
    M = M[np.abs(M).max(axis=1) > 0]
    return _dedupe(M)


def _dedupe(M: np.ndarray) -> np.ndarray:
    out: list[np.ndarray] = []
    for row in M:
        if not any(np.all(np.abs(row - o) <= _SNAP * (1 + np.abs(o))) for o in out):
            out.append(row)
    return np.array(out).reshape(-1, M.shape[1])


def _push_inside(R: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Make A r <= 0 hold robustly in floating point (whatever the summation order), so that huge ray weights add
    no violation: a ray lying on a row it shares coefficients with (A_i r ~ 0, where round-off can make it
    +1e-17) is moved by ~1e-15 towards the mean ray d, which is inside every row that does not contain the whole
    recession cone (A_i d < 0), until A_i r <= -1e-15 |A_i||r|. Rows containing the whole cone (A_i r = 0 for
    every ray) cannot be fixed this way; their round-off (~1e-16 |A||r|) is covered by the relative tolerance."""
    if len(R) == 0 or len(A) == 0:
        return R
    R, d = R.copy(), R.mean(axis=0)
    ad = A @ d
    inward = ad < -1e-9 * (np.abs(A) @ np.abs(d))
    for j in range(len(R)):
        gap, scale = A @ R[j], np.abs(A) @ np.abs(R[j])
        bad = inward & (scale > 0) & (gap > -1e-15 * scale)
        if bad.any():
            R[j] = R[j] + 2 * np.max((gap[bad] + 1e-15 * scale[bad]) / -ad[bad]) * d
    return R


def _clean(A, b, A_eq, b_eq, V, R, L):
    """Round-off cleaning of the V-representation: directions scaled to max-abs 1, vertices and rays projected
    orthogonally to the lines (no cancellation between large weights), |v| < 1e-12 -> 0, values within 1e-12
    of a single-parameter bound snapped onto it, duplicates removed."""
    L = _unit_rows(L)
    if len(L):
        Q = np.linalg.qr(L.T)[0]                      # orthonormal basis of the lineality space
        V = V - (V @ Q) @ Q.T
        R = R - (R @ Q) @ Q.T
    R = _push_inside(_unit_rows(R), A)
    V = V.copy()
    V[np.abs(V) < _SNAP] = 0.0
    for a, rhs in list(zip(A, b)) + list(zip(A_eq, b_eq)):
        nz = np.flatnonzero(a)
        if len(nz) == 1:                               # a bound a_j x_j <= rhs
            j, target = nz[0], rhs / a[nz[0]]
            close = np.abs(V[:, j] - target) <= _SNAP * (1 + abs(target))
            V[close, j] = target
    return _dedupe(V) + 0.0, R + 0.0, L + 0.0


def _verify(A, b, A_eq, b_eq, V, R, L):
    """Largest relative violation of the V-representation: vertices in C, A r <= 0, A l == 0, A_eq r == 0;
    inf if a vertex is not extreme (fewer than m - n_l independent rows tight at it)."""
    for v in V:
        tight = np.abs(A @ v - b) <= _TIGHT * (np.abs(A) @ np.abs(v) + np.abs(b) + 1)
        if _rank(np.vstack([A_eq, A[tight]])) < A.shape[1] - len(L):
            return math.inf
    worst = 0.0
    if len(A):
        worst = max(worst, relative_violation(A, b, V).max(initial=0.0),
                    relative_violation(A, np.zeros(len(A)), R).max(initial=0.0),
                    relative_violation(A, np.zeros(len(A)), L, True).max(initial=0.0))
    if len(A_eq):
        worst = max(worst, relative_violation(A_eq, b_eq, V, True).max(initial=0.0),
                    relative_violation(A_eq, np.zeros(len(A_eq)), np.vstack([R, L]), True).max(initial=0.0))
    return worst


def _rank(M: np.ndarray) -> int:
    """Numerical rank after equilibrating rows and columns (rank is invariant under both scalings)."""
    M = M[np.abs(M).max(axis=1, initial=0.0) > 0]
    if len(M) == 0:
        return 0
    for _ in range(3):
        M = M / np.abs(M).max(axis=1, keepdims=True)
        M = M / np.maximum(np.abs(M).max(axis=0, keepdims=True), 1e-300)
    M = M / np.linalg.norm(M, axis=1, keepdims=True)
    return int(np.linalg.matrix_rank(M, tol=1e-9 * max(1, math.sqrt(len(M)))))


def _unit_rows_pow2(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row a x <= b divided by the power of two nearest its largest |a_j| (exact: the same set), so that the
    tolerances below are relative to the row, whatever its scale (1e-12*A1 <= 1e-13 is A1 <= 0.1)."""
    scale = np.abs(A).max(axis=1, initial=0.0)
    scale = np.where(scale > 0, _pow2(np.where(scale > 0, scale, 1.0)), 1.0)
    return A / scale[:, None], b / scale


def _analyse(c: LinearConstraints) -> dict:
    """V-representation and structure of C: summary fields plus `problem` (the error text, or None)."""
    (A, b), (A_eq, b_eq), names = _unit_rows_pow2(c.A_ub, c.b_ub), _unit_rows_pow2(c.A_eq, c.b_eq), c.names
    out = {"empty": True, "bounded": True, "dimension": -1, "n_vertices": 0, "n_rays": 0, "n_lines": 0,
           "expected_dimension": c.dim - _rank(A_eq[np.abs(A_eq).max(axis=1, initial=0) > 0]), "problem": None}
    import cdd

    why = ""
    for order in (None, cdd.RowOrderType.MAX_INDEX, cdd.RowOrderType.MIN_INDEX, cdd.RowOrderType.LEX_MAX):
        try:
            raw = _generators(A, b, A_eq, b_eq, order)
        except _IllConditioned as err:
            why = str(err)
            continue
        if raw is None:
            if _is_empty_lp(A, b, A_eq, b_eq):
                out["problem"] = "the constraints contradict each other: no parameter values satisfy all of them"
                out["conflict"] = _conflict(c)
                return out
            why = "cdd called a feasible set empty"
            continue
        V, R, L = _clean(A, b, A_eq, b_eq, *raw)
        worst = _verify(A, b, A_eq, b_eq, V, R, L)
        if worst <= _TIGHT:
            break
        why = f"its V-representation is off by {worst:.2g} (relative)"
    else:
        raise ConfigError("constraints", c.rows_text(), f"pycddlib failed ({why}): the constraints are "
                          "numerically ill-conditioned; rescale the parameters or remove nearly parallel rows")
    # Implicit equalities: inequality rows that hold with equality on all of C; aff(C) = {A^= x = b^=}.
    tight = np.ones(len(A), dtype=bool)
    if len(A):
        tight &= np.all(np.abs(V @ A.T - b) <= _TIGHT * (np.abs(V) @ np.abs(A).T + np.abs(b) + 1), axis=0)
        D = np.vstack([R, L])
        tight &= np.all(np.abs(D @ A.T) <= _TIGHT * (np.abs(D) @ np.abs(A).T), axis=0)
    eq_normals = A_eq[np.abs(A_eq).max(axis=1, initial=0) > 0]
    forced = []                                        # implicit rows independent of the explicit equalities
    for i in np.flatnonzero(tight):
        if _rank(np.vstack([eq_normals, A[forced], A[i]])) > _rank(np.vstack([eq_normals, A[forced]])):
            forced.append(i)
    dimension = c.dim - _rank(np.vstack([eq_normals, A[forced]]))
    out.update(empty=False, bounded=not (len(R) or len(L)), dimension=dimension, n_vertices=len(V),
               n_rays=len(R), n_lines=len(L), vertices=V, rays=R, lines=L)
    if dimension < out["expected_dimension"]:
        params = [n for j, n in enumerate(names) if np.any(A[forced, j] != 0)]
        rows = "; ".join(format_linear(A[i] / np.abs(A[i]).max(), names, b[i] / np.abs(A[i]).max(), "==")
                         for i in forced)
        out["forced"] = params
        out["problem"] = (f"the inequalities force {', '.join(params)} onto a flatter set ({rows}): the feasible "
                          f"set is {dimension}-dimensional instead of {out['expected_dimension']}-dimensional; "
                          "write such rows as explicit equalities (==) or relax them")
    return out


def _conflict(c: LinearConstraints) -> list[str]:
    """A small subset of rows that is already contradictory (deletion filter), as text."""
    keep_ub, keep_eq = list(range(len(c.ub_rows))), list(range(len(c.eq_rows)))
    A, b, A_eq, b_eq = c.A_ub, c.b_ub, c.A_eq, c.b_eq
    for kind in ("ub", "eq"):
        keep = keep_ub if kind == "ub" else keep_eq
        for i in list(keep):
            keep.remove(i)
            if not _is_empty_lp(A[keep_ub], b[keep_ub], A_eq[keep_eq], b_eq[keep_eq]):
                keep.append(i)
    return ([format_linear(A[i], c.names, b[i], "<=") for i in sorted(keep_ub)]
            + [format_linear(A_eq[i], c.names, b_eq[i], "==") for i in sorted(keep_eq)])


def inspect_constraints(constraints: LinearConstraints) -> dict:
    """Summary of the feasible set without raising (for the UI's live check).

    Keys: empty, bounded, dimension (-1 when empty), n_vertices, n_rays, n_lines, expected_dimension
    (m - rank A_eq), problem (the message `FeasibleSet` would raise, or None); `conflict` (rows that contradict
    each other) when empty, `forced` (parameters pinned by implicit equalities) when too flat.
    """
    try:
        info = _analyse(constraints)
    except ConfigError as err:
        return {"empty": False, "bounded": False, "dimension": -1, "n_vertices": 0, "n_rays": 0, "n_lines": 0,
                "expected_dimension": constraints.dim, "problem": err.allowed}
    return {k: v for k, v in info.items() if k not in ("vertices", "rays", "lines")}


# ------------------------------------------------------------------------------------------------------------------

class FeasibleSet:
    """V-representation C = conv(V) + cone(R) + lin(L) of the constraints (Eqs. 17-18) and the mapping layer.

    Raises `InfeasibleError` if C is empty, or if it is flatter than m - rank(A_eq) (implicit equalities such as
    `A1 <= A2`, `A2 <= A1`) unless `require_full_dimension=False`.
    """

    def __init__(self, constraints: LinearConstraints, require_full_dimension: bool = True):
        info = _analyse(constraints)
        if info["empty"]:
            raise InfeasibleError("constraints", info["conflict"], info["problem"])
        if info["problem"] and require_full_dimension:
            raise InfeasibleError("constraints", info["forced"], info["problem"])
        self.constraints = constraints
        self.names = constraints.names
        self.dim = constraints.dim
        self.vertices, self.rays, self.lines = info["vertices"], info["rays"], info["lines"]
        self.dimension = info["dimension"]
        self.n_vertices, self.n_rays, self.n_lines = len(self.vertices), len(self.rays), len(self.lines)
        self.latent_dim = self.n_vertices + self.n_rays + self.n_lines
        self.bounded = info["bounded"]
        width = self.vertices.max(axis=0) - self.vertices.min(axis=0)
        open_side = np.abs(np.vstack([self.rays, self.lines])).max(axis=0, initial=0.0) > 0
        self.extent = np.where(open_side | (width <= _SNAP * (1 + np.abs(self.vertices).max(axis=0))), 1.0, width)
        self._A, self._b, self._A_eq, self._b_eq = constraints.A_ub, constraints.b_ub, constraints.A_eq, constraints.b_eq
        self._torch = {}

    def _split(self, z):
        if z.shape[-1] != self.latent_dim:
            raise ValueError(f"latent vector has {z.shape[-1]} entries, the feasible set needs {self.latent_dim}")
        nv, nr = self.n_vertices, self.n_rays
        return z[..., :nv], z[..., nv:nv + nr], z[..., nv + nr:]

    def map(self, z: torch.Tensor) -> torch.Tensor:
        """Latent (..., latent_dim) -> feasible points (..., m), float64 and differentiable (Eqs. 16-18).

        Vertex logits are clamped to +-1e300 so that even infinite logits give a convex combination.
        """
        z = torch.as_tensor(z).to(torch.float64)
        key = z.device
        if key not in self._torch:
            self._torch[key] = tuple(torch.as_tensor(M, dtype=torch.float64, device=key)
                                     for M in (self.vertices, self.rays, self.lines))
        V, R, L = self._torch[key]
        zv, zr, zl = self._split(z)
        weights = torch.softmax(zv.clamp(-1e300, 1e300), dim=-1)
        return weights @ V + zr.abs() @ R + zl @ L

    def latent_of(self, x, floor: float = 1e-12, field: str = "design") -> np.ndarray:
        """A latent vector z with map(z) = x (Eq. 18 read backwards), for a point x of the set: the vertex weights
        of the most interior convex combination (a linear programme: maximise the smallest weight, x = V^T w +
        R^T mu + L^T l, sum w = 1, w, mu >= 0), z = (log w, mu, l). A point on a face has some weights 0, which a
        softmax only approaches: those get log(`floor`), x is then missed by about `floor` of the set's size.
        Raises ConfigError naming `field` when x is outside the set."""
        from scipy.optimize import linprog

        x = np.asarray(x, dtype=float)
        nv, nr, nl = self.n_vertices, self.n_rays, self.n_lines
        n = nv + nr + nl  # unknowns w, mu, l, then t (the smallest weight)
        a_eq = np.zeros((self.dim + 1, n + 1))
        a_eq[:self.dim, :n] = np.vstack([self.vertices, self.rays, self.lines]).T if n else 0.0
        a_eq[self.dim, :nv] = 1.0
        a_ub = np.zeros((nv, n + 1))  # t - w_i <= 0
        a_ub[:, :nv], a_ub[:, n] = -np.eye(nv), 1.0
        bounds = [(0, None)] * (nv + nr) + [(None, None)] * nl + [(None, 1.0)]
        cost = np.zeros(n + 1)
        cost[n] = -1.0
        sol = linprog(cost, A_ub=a_ub, b_ub=np.zeros(nv), A_eq=a_eq, b_eq=np.append(x, 1.0), bounds=bounds,
                      method="highs")
        if sol.status != 0 or sol.x[n] < -floor:
            raise ConfigError(field, [float(v) for v in x], "must lie in the feasible set (no convex combination "
                              "of its vertices and rays gives it)")
        w, mu, lines = sol.x[:nv], sol.x[nv:nv + nr], sol.x[nv + nr:n]
        return np.concatenate([np.log(np.maximum(w, floor)), mu, lines])

    def map_numpy(self, z: np.ndarray) -> np.ndarray:
        """`map` on numpy arrays."""
        z = np.asarray(z, dtype=float)
        zv, zr, zl = self._split(z)
        zv = np.clip(zv, -1e300, 1e300)
        e = np.exp(zv - zv.max(axis=-1, keepdims=True))
        weights = e / e.sum(axis=-1, keepdims=True)
        return weights @ self.vertices + np.abs(zr) @ self.rays + zl @ self.lines

    def _violations(self, x) -> np.ndarray:
        x = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=float)
        if x.shape[-1] != self.dim:
            raise ValueError(f"points have {x.shape[-1]} entries, the feasible set has {self.dim} parameters")
        parts = [relative_violation(self._A, self._b, x), relative_violation(self._A_eq, self._b_eq, x, True)]
        return np.concatenate(parts, axis=-1)

    def contains(self, x, rtol: float = 1e-9) -> np.ndarray:
        """Bool array (...) : x (..., m) satisfies every row to relative tolerance `rtol`."""
        return self._violations(x).max(axis=-1, initial=0.0) <= rtol

    def max_violation(self, x) -> float:
        """Largest relative violation |A x - b|_+ / (|A||x| + |b| + 1) over all points and rows."""
        return float(self._violations(x).max(initial=0.0))

    def spread(self, points: np.ndarray) -> float:
        """Spread of a sample of points (k, m) relative to the set's extent: sqrt(mean_j Var[x_j] / extent_j^2)."""
        points = np.asarray(points, dtype=float)
        return float(np.sqrt(np.mean(points.var(axis=0) / self.extent**2)))

    def interior_point(self) -> np.ndarray:
        """A relative-interior point: the mean of the vertices plus the mean of the rays."""
        point = self.vertices.mean(axis=0)
        return point + self.rays.mean(axis=0) if self.n_rays else point

    def summary(self) -> dict:
        return {"empty": False, "bounded": self.bounded, "dimension": self.dimension,
                "n_vertices": self.n_vertices, "n_rays": self.n_rays, "n_lines": self.n_lines}

    def __repr__(self) -> str:
        return (f"FeasibleSet({', '.join(self.names)}: {self.n_vertices} vertices, {self.n_rays} rays, "
                f"{self.n_lines} lines, dimension {self.dimension})")
