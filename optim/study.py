"""An optimisation study: which gait and body parameters are free, their bounds and linear constraints, the
objective, and the base swimmer that the free parameters modify (the presets (docs/cases.md) are data files of this shape).

Parameter names: `A1`..`A{n-1}` (amplitudes, rad), `phi2`..`phi{n-1}` (phases, rad; phi1 = 0 is the reference),
`L1`..`Ln` (major axes 2a_i, in 2a). `derived` defines further names as linear expressions of the free ones
(var3: `L2 = 3 - L1 - L3`); constraint rows may use them (`0.4 <= L2 <= 1.8`). A design vector x lists the free
parameters in `parameters` order; `configs(x)` turns it into the (body, gait) pair an environment evaluates.
"""
from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from swimopt.assets import PRESETS_DIR
from swimopt.optim.constraints import FeasibleSet, LinearConstraints
from swimopt.optim.jsonfile import read_json_file
from swimopt.solver.body import BodyConfig
from swimopt.solver.case import CaseConfig
from swimopt.solver.errors import ConfigError, check_int, check_known_keys
from swimopt.solver.gait import GaitConfig
from swimopt.solver.metrics import OBJECTIVES, ObjectiveConfig

PRESET_SCHEMA = "swimopt/preset@1"
_NAME = re.compile(r"^(A|phi|L)([1-9][0-9]*)$")


@dataclass(frozen=True)
class StudyConfig:
    name: str
    body: BodyConfig
    gait: GaitConfig  # base gait: the values of every parameter that is not free
    parameters: tuple[tuple[str, Any, Any], ...]  # free parameters (name, lower, upper); bounds may be "-2*pi"
    constraints: tuple[str, ...] = ()
    derived: tuple[tuple[str, str], ...] = ()
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    objectives: tuple[str, ...] = OBJECTIVES  # objectives this study is meant for
    case: CaseConfig = field(default_factory=CaseConfig)
    parallel_envs: int = 8
    description: str = ""

    def __post_init__(self) -> None:
        if not self.parameters:
            raise ConfigError("parameters", [], "a study needs at least one free parameter")
        n = self.body.n_links
        self.gait.check_body(self.body)
        seen = set()
        for i, spec in enumerate(self.parameters):
            if not (isinstance(spec, (list, tuple)) and len(spec) == 3):
                raise ConfigError(f"parameters[{i}]", spec, "must be (name, lower, upper)")
            name = spec[0]
            check_parameter_name(f"parameters[{i}]", name, n)
            if name in seen:
                raise ConfigError(f"parameters.{name}", name, "is listed twice")
            seen.add(name)
        for name, _expr in self.derived:
            check_parameter_name(f"derived.{name}", name, n)
            if name in seen:
                raise ConfigError(f"derived.{name}", name, "is a free parameter already; a derived name must differ")
        check_int("parallel_envs", self.parallel_envs, lo=1, hi=1024)
        for kind in self.objectives:
            if not isinstance(kind, str) or kind not in OBJECTIVES:
                raise ConfigError("objectives", list(self.objectives), f"entries must be among {', '.join(OBJECTIVES)}")
        self.linear_constraints  # parse the rows now, so a bad row fails at load time

    # ---- derived views ----------------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p[0] for p in self.parameters)

    @cached_property
    def linear_constraints(self) -> LinearConstraints:
        return LinearConstraints.build(self.names, bounds={p[0]: (p[1], p[2]) for p in self.parameters},
                                       rows=self.constraints, substitutions=dict(self.derived))

    def feasible_set(self) -> FeasibleSet:
        return FeasibleSet(self.linear_constraints)

    def values(self, x: Sequence[float]) -> dict[str, float]:
        """Free and derived parameter values of design x."""
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.names),):
            raise ConfigError("design", list(x), f"must list {len(self.names)} values ({', '.join(self.names)})")
        out = dict(zip(self.names, map(float, x)))
        out.update({k: float(v) for k, v in self.linear_constraints.derived_values(x).items()})
        return out

    def configs(self, x: Sequence[float]) -> tuple[BodyConfig, GaitConfig]:
        """The (body, gait) that design x describes: the base swimmer with the free and derived values applied."""
        return apply_values(self.body, self.gait, self.values(x))

    def design_of(self, body: BodyConfig, gait: GaitConfig) -> np.ndarray:
        """The design vector of a (body, gait) pair: the free parameters read off it."""
        if body.n_links != self.body.n_links:
            raise ConfigError("body", f"{body.n_links} links", f"must have the {self.body.n_links} links of "
                              f"preset {self.name}'s swimmer")
        return np.array([read_value(body, gait, name) for name in self.names])

    def mirror(self, x: Sequence[float]) -> np.ndarray | None:
        """The design of the same swimmer read from its other end: links and joints in reverse order, q_i' =
        -q_{n-i}, so A_i' = A_{n-i} and phi_i' = phi_{n-i} - phi_{n-1} (each phase taken modulo 2 pi into its
        bounds). Its body shape is that of x at every instant; only the phase at which the motion starts from rest
        differs, and it swims the other way (ref3's A2 <= A1 keeps one of each such pair). None when that design is
        not in this study: a parameter that is not free would change, or it leaves the feasible set."""
        body, gait = self.configs(x)
        p = gait.phases
        axes, amps = tuple(reversed(body.major_axes)), tuple(reversed(gait.amplitudes))
        phases = tuple(p[-1 - k] - p[-1] for k in range(len(p)))
        values = {}
        for name in self.names:
            kind, index = _NAME.match(name).groups()  # type: ignore[union-attr]
            values[name] = {"A": amps, "phi": phases, "L": axes}[kind][int(index) - 1]
        turns = [(0.0, -2 * np.pi, 2 * np.pi) if n.startswith("phi") else (0.0,) for n in self.names]
        feasible = self.feasible_set()
        for shift in itertools.product(*turns):  # each phase's representatives modulo 2 pi, unshifted first
            design = np.array([values[n] + s for n, s in zip(self.names, shift)])
            if not bool(feasible.contains(design)):
                continue
            new_body, new_gait = self.configs(design)
            same_phase = np.allclose(np.angle(np.exp(1j * (np.array(new_gait.phases) - phases))), 0.0, atol=1e-12)
            if np.allclose(new_body.major_axes, axes, atol=1e-12) and np.allclose(new_gait.amplitudes, amps,
                                                                                  atol=1e-12) and same_phase:
                return design
            return None  # a parameter that is not free differs from the mirror's: not this study's design
        return None

    def with_objective(self, kind: str | None = None, w_target: float | None = None) -> "StudyConfig":
        obj = self.objective
        obj = replace(obj, **{k: v for k, v in (("kind", kind), ("w_target", w_target)) if v is not None})
        return replace(self, objective=obj)

    # ---- JSON ------------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"schema": PRESET_SCHEMA, "name": self.name, "description": self.description,
                "body": self.body.to_dict(), "gait": self.gait.to_dict(), "case": self.case.to_dict(),
                "objective": self.objective.to_dict(), "objectives": list(self.objectives),
                "parameters": {p[0]: [p[1], p[2]] for p in self.parameters},
                "derived": dict(self.derived), "constraints": list(self.constraints),
                "parallel_envs": self.parallel_envs}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "StudyConfig":
        if not isinstance(data, Mapping):
            raise ConfigError("preset", data, "must be a JSON object")
        if data.get("schema", PRESET_SCHEMA) != PRESET_SCHEMA:
            raise ConfigError("schema", data.get("schema"), f"must be {PRESET_SCHEMA!r}")
        check_known_keys("", data, ("schema", "name", "description", "body", "gait", "case", "objective", "objectives",
                                    "parameters", "derived", "constraints", "parallel_envs"), "preset")
        for key in ("name", "body", "gait", "parameters"):
            if key not in data:
                raise ConfigError(key, None, "is required")
        params = data["parameters"]
        if not isinstance(params, Mapping):
            raise ConfigError("parameters", params, "must map each free parameter to [lower, upper]")
        specs = []
        for name, bounds in params.items():
            if not (isinstance(bounds, (list, tuple)) and len(bounds) == 2):
                raise ConfigError(f"parameters.{name}", bounds, "must be [lower, upper] (null for an open side)")
            specs.append((name, bounds[0], bounds[1]))
        derived = data.get("derived", {})
        if not isinstance(derived, Mapping):
            raise ConfigError("derived", derived, "must map each derived name to a linear expression")
        constraints = data.get("constraints", [])
        if isinstance(constraints, str) or not isinstance(constraints, (list, tuple)):
            raise ConfigError("constraints", constraints, "must be a list of rows such as \"A2 <= A1\"")
        for i, row in enumerate(constraints):
            if not isinstance(row, str):
                raise ConfigError(f"constraints[{i}]", row, "must be a row of text such as \"A2 <= A1\"")
        objectives = data.get("objectives", list(OBJECTIVES))
        if not isinstance(objectives, (list, tuple)) or not objectives:
            raise ConfigError("objectives", objectives, f"must be a non-empty list among {', '.join(OBJECTIVES)}")
        return cls(name=str(data["name"]), description=str(data.get("description", "")),
                   body=BodyConfig.from_dict(data["body"]), gait=GaitConfig.from_dict(data["gait"]),
                   case=CaseConfig.from_dict(data.get("case", {})),
                   objective=ObjectiveConfig.from_dict(data.get("objective", "efficiency")),
                   objectives=tuple(objectives), parameters=tuple(specs),
                   derived=tuple((str(k), str(v)) for k, v in derived.items()), constraints=tuple(constraints),
                   parallel_envs=data.get("parallel_envs", 8))


def check_parameter_name(field: str, name: Any, n_links: int) -> None:
    match = _NAME.match(name) if isinstance(name, str) else None
    allowed = (f"names are A1..A{n_links - 1} (amplitudes), phi2..phi{n_links - 1} (phases), "
               f"L1..L{n_links} (major axes) for a {n_links}-link body")
    if not match:
        raise ConfigError(field, name, allowed)
    kind, index = match.group(1), int(match.group(2))
    top = n_links if kind == "L" else n_links - 1
    low = 2 if kind == "phi" else 1
    if not (low <= index <= top):
        raise ConfigError(field, name, allowed + ("; phi1 = 0 is the reference phase" if name == "phi1" else ""))


def apply_values(body: BodyConfig, gait: GaitConfig, values: Mapping[str, float]) -> tuple[BodyConfig, GaitConfig]:
    axes, amps, phases = list(body.major_axes), list(gait.amplitudes), list(gait.phases)
    for name, value in values.items():
        kind, index = _NAME.match(name).groups()  # type: ignore[union-attr]
        target = {"A": amps, "phi": phases, "L": axes}[kind]
        target[int(index) - 1] = float(value)
    new_body = replace(body, major_axes=tuple(axes)) if axes != list(body.major_axes) else body
    new_gait = replace(gait, amplitudes=tuple(amps), phases=tuple(phases))
    new_gait.check_body(new_body)
    return new_body, new_gait


def read_value(body: BodyConfig, gait: GaitConfig, name: str) -> float:
    kind, index = _NAME.match(name).groups()  # type: ignore[union-attr]
    source = {"A": gait.amplitudes, "phi": gait.phases, "L": body.major_axes}[kind]
    return float(source[int(index) - 1])


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESETS_DIR.glob("*.json"))


def load_preset(name_or_path: str) -> StudyConfig:
    """A preset by name (`ref3`, `var3`, `eq5`, `testA`) or a path to a preset JSON file."""
    if not isinstance(name_or_path, str) or not name_or_path.strip():
        raise ConfigError("preset", name_or_path, f"must be a preset name ({', '.join(preset_names())}) or a file")
    path = Path(name_or_path)
    if not path.suffix and "/" not in name_or_path and name_or_path not in (".", ".."):
        if name_or_path not in preset_names():
            raise ConfigError("preset", name_or_path, f"unknown preset; available: {', '.join(preset_names())}")
        path = PRESETS_DIR / f"{name_or_path}.json"
    return StudyConfig.from_dict(read_json_file("preset", path))
