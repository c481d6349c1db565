"""The paper's performance metrics and objectives, shared by every environment (surrogate and LBM).

- input power P_tot = sum_i tau_i dq_i/dt over the active hinges; W_tot = integral of P_tot over the last period;
- mean translational speed U_t = |x_c(t0 + T) - x_c(t0)| / T of the body's centroid over the last period;
- efficiency objective (Eq. 21): F_eta = E_k / W_tot, E_k = 0.5 m U_t^2, m the body (solid) mass, E_k and W_tot in
  the same unit (so F_eta does not depend on it);
- speed objective (Eq. 22, minus sign restored): F_U = U_t - 10 H(W_tot - W_target) (W_tot - W_target)^2.

Every environment returns one *metric record*, a dict with the same keys everywhere (CLI `--json`, store, UI,
export): `status` ("ok" or a failure kind), `reason`, `speed`, `work`, `positive_work`, `negative_work`, `net_work`,
`efficiency`, `speed_score`, `rotation`, `displacement`, `fidelity`, `wall_s` (the fluid solver adds `per_cycle`:
`speed`, `net_work`, `efficiency`, `speed_score` of every period from rest; `cycles` run of `max_cycles`, the early
stop `until_periodic` or None, `last_change` of the objective over the last period; `mach_max`, the highest
lattice Mach number |u| / c_s of the fluid on any level at the run's checks, in a failed run's record too).
Units (docs/cases.md): speed in U_ref, energies in the paper's unit 1/2 rho U_ref^2 (2a)^2
(`solver.case.ENERGY_UNIT`; W_target = 24 in it), lengths in 2a, angles in rad. A failure is a record, not an exception.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from swimopt.solver.case import ENERGY_UNIT_FACTOR
from swimopt.solver.errors import ConfigError, check_known_keys, check_number

OBJECTIVES = ("efficiency", "speed")
STATUS_OK = "ok"
FAILURE_KINDS = ("diverged", "invalid", "timeout", "error")
METRIC_KEYS = ("speed", "work", "positive_work", "negative_work", "net_work", "efficiency", "speed_score",
               "rotation", "displacement")


@dataclass(frozen=True)
class ObjectiveConfig:
    """Which objective is the reward, and the speed objective's work limit (Eq. 22)."""

    kind: str = "efficiency"
    w_target: float = 24.0  # W_target in ENERGY_UNIT, 1/2 rho U_ref^2 (2a)^2 (the paper's value and unit)
    penalty: float = 10.0  # weight of the squared excess work

    def __post_init__(self) -> None:
        if self.kind not in OBJECTIVES:
            raise ConfigError("objective.kind", self.kind, f"must be one of {', '.join(OBJECTIVES)}")
        check_number("objective.w_target", self.w_target, lo=0.0, lo_open=True)
        check_number("objective.penalty", self.penalty, lo=0.0)

    def value(self, record: Mapping[str, Any]) -> float | None:
        """The reward of a metric record (None for a failed one)."""
        if record.get("status") != STATUS_OK:
            return None
        return record[self.metric]

    def per_cycle(self, record: Mapping[str, Any]) -> list[float | None] | None:
        """The objective of every period from rest (fluid records, `per_cycle`); None when the record has none."""
        if record.get("status") != STATUS_OK or "per_cycle" not in record:
            return None
        return list(record["per_cycle"][self.metric])

    @property
    def metric(self) -> str:
        """The record key of this objective (`efficiency` or `speed_score`)."""
        return "efficiency" if self.kind == "efficiency" else "speed_score"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "w_target": self.w_target, "penalty": self.penalty}

    @classmethod
    def from_dict(cls, data: Any, field: str = "objective") -> "ObjectiveConfig":
        if isinstance(data, str):
            return cls(kind=data)
        if not isinstance(data, Mapping):
            raise ConfigError(field, data, f"must be one of {', '.join(OBJECTIVES)} or an object with kind, w_target")
        check_known_keys(field, data, ("kind", "w_target", "penalty"), "objective")
        return cls(**dict(data))


def kinetic_energy(mass: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """E_k = 0.5 m U_t^2 in ENERGY_UNIT, for m in rho (2a)^2 and U_t in U_ref."""
    return 0.5 * np.asarray(mass, dtype=float) * np.asarray(speed, dtype=float) ** 2 / ENERGY_UNIT_FACTOR


def efficiency(mass: np.ndarray, speed: np.ndarray, work: np.ndarray) -> np.ndarray:
    """F_eta = E_k / W_tot (Eq. 21), both in ENERGY_UNIT; nan where W_tot <= 0 (no input work: undefined)."""
    e_k, work = np.broadcast_arrays(kinetic_energy(mass, speed), np.asarray(work, dtype=float))
    out = np.full(work.shape, np.nan)
    ok = work > 0
    out[ok] = e_k[ok] / work[ok]
    return out


def speed_score(speed: np.ndarray, work: np.ndarray, objective: ObjectiveConfig) -> np.ndarray:
    """F_U = U_t - penalty H(W_tot - W_target) (W_tot - W_target)^2 (Eq. 22), W in ENERGY_UNIT."""
    excess = np.maximum(np.asarray(work, dtype=float) - objective.w_target, 0.0)
    return np.asarray(speed, dtype=float) - objective.penalty * excess**2


def power_integrals(power: np.ndarray, dt: float | np.ndarray, periodic: bool) -> dict[str, np.ndarray]:
    """Net, positive and negative work of power samples over the last axis.

    `periodic`: samples t_0..t_{N-1} of one period (trapezoid rule on the periodic grid = the sum times dt, spectrally
    accurate for the net work); otherwise samples t_0..t_N including both ends (trapezoid rule).
    """
    power = np.asarray(power, dtype=float)
    dt = np.asarray(dt, dtype=float)

    def integrate(p: np.ndarray) -> np.ndarray:
        if periodic:
            return p.sum(axis=-1) * dt
        return (p.sum(axis=-1) - 0.5 * (p[..., 0] + p[..., -1])) * dt

    return {"net_work": integrate(power), "positive_work": integrate(np.maximum(power, 0.0)),
            "negative_work": integrate(np.minimum(power, 0.0))}


def last_period_change(per_period: Sequence[float | None] | None) -> float | None:
    """Relative change of a metric over the last period of a run from rest (e.g. `ObjectiveConfig.per_cycle`): how
    far the run is from periodic. None without per-period values (the surrogate, a single period); inf when it
    cannot be formed (a missing or zero last value)."""
    if not per_period or len(per_period) < 2:
        return None
    a, b = per_period[-2:]
    return abs(b - a) / abs(b) if a is not None and b else float("inf")


def ok_record(fidelity: str, **values: Any) -> dict[str, Any]:
    """The record of a successful evaluation, or an "invalid" failed one naming the metric when a metric is not
    finite (inputs beyond what floating point represents, e.g. a frequency of 1e308): a non-finite result is never
    "ok". The efficiency alone may be undefined, where the work is not positive (Eq. 21)."""
    for key in METRIC_KEYS:
        value = np.asarray(values[key], dtype=float)
        undefined_efficiency = key == "efficiency" and not np.isfinite(value).all() and float(values["work"]) <= 0
        if not np.isfinite(value).all() and not undefined_efficiency:
            extra = {k: v for k, v in values.items() if k not in METRIC_KEYS and k != "per_cycle"}
            return failed_record(fidelity, "invalid", f"{key} is not finite ({value.tolist()}): the body or gait is "
                                 "outside what the solver can represent", **extra)
    record: dict[str, Any] = {"status": STATUS_OK, "reason": "", "fidelity": fidelity}
    for key in METRIC_KEYS:
        record[key] = _plain(values.pop(key))
    record.update({k: _plain(v) for k, v in values.items()})
    return record


def failed_record(fidelity: str, kind: str, reason: str, **extra: Any) -> dict[str, Any]:
    if kind not in FAILURE_KINDS:
        raise ValueError(f"unknown failure kind {kind!r}")
    record: dict[str, Any] = {"status": kind, "reason": reason, "fidelity": fidelity}
    record.update({key: None for key in METRIC_KEYS})
    record.update({k: _plain(v) for k, v in extra.items()})
    return record


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars and arrays to Python numbers and lists, non-finite floats to None."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
