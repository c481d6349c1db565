"""The explorer UI's state and logic, without any GUI: the form a user fills in, and what it turns into.

`app.ui.ExplorerApp` only copies widget values into a `FormState` and shows what the functions here return, so all
of this is testable without a browser or a viser server:

- `FormState`: preset or scratch body (links, lengths, minor axis, gap), the base gait (the preview sliders),
  free parameters with their bounds (text, e.g. "-2*pi, 0"), derived parameters, constraint rows, objective;
- `validate_form(form)`: every problem as a ConfigError message keyed by the UI slot it belongs next to
  (`"body"`, `"gait"`, `"rows"`, `"derived"`, `"objective"`, `"param:A1"`, `"params"`, `"study"`), and the
  `StudyConfig` when there is none;
- `check_constraints(form)`: `optim.constraints.inspect_constraints` on `LinearConstraints.build(...)` and its
  markdown text (empty / bounded / dimension / vertices, or the parse error);
- `preview(form, design, study)`: the (body, gait) of the current sliders, the surrogate metric record and the
  `SurrogateEnvironment.simulate` time series the scene animates.

No physics here: everything goes through the public interfaces of `optim` and `solver`.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from swimopt.optim.constraints import LinearConstraints, inspect_constraints
from swimopt.optim.gaitfile import GaitFile
from swimopt.optim.paper_studies import STUDIES, PaperStudy, get_study
from swimopt.optim.study import StudyConfig, load_preset, preset_names
from swimopt.solver.body import MAX_LINKS, MIN_LINKS, BodyConfig
from swimopt.solver.case import ENERGY_UNIT, CaseConfig
from swimopt.solver.errors import ConfigError, check_int, check_number
from swimopt.solver.gait import GaitConfig
from swimopt.solver.metrics import OBJECTIVES, ObjectiveConfig
from swimopt.solver.surrogate import SurrogateEnvironment

SCRATCH = "scratch"
OPTIMUM_PREFIX = "optimum: "  # "Start from" a published optimum: OPTIMUM_PREFIX + the study's name
SCRATCH_NAME = "scratch"     # the study name (and so the job ids and the export's provenance) of a study from scratch
LIVE_CHECK_MAX_PARAMS = 10   # above this, a box alone has > 1024 vertices and cdd takes seconds: check on demand
PREVIEW_SAMPLES = 96         # samples per period of the preview's time series
DEFAULT_BOUNDS = {"A": "0, 1", "phi": "-2*pi, 0", "L": "0.4, 1.8"}
_NAME = re.compile(r"^(A|phi|L)([1-9][0-9]*)$")


def parameter_names(n_links: int) -> list[str]:
    """Every parameter a study of n links can free: A1..A{n-1}, phi2..phi{n-1}, L1..Ln."""
    return ([f"A{i}" for i in range(1, n_links)] + [f"phi{i}" for i in range(2, n_links)]
            + [f"L{i}" for i in range(1, n_links + 1)])


def kind_of(name: str) -> tuple[str, int]:
    kind, index = _NAME.match(name).groups()  # type: ignore[union-attr]
    return kind, int(index)


@dataclass
class ParamChoice:
    """Whether a parameter is free, and its bounds as the user typed them ("lo, hi"; blank side = open)."""
    free: bool = False
    bounds: str = ""


@dataclass
class FormState:
    """Everything the Study and Gait panels hold. Plain data: the UI writes it, the functions below read it."""
    source: str = "ref3"                       # preset name or SCRATCH
    name: str = "ref3"
    description: str = ""
    n_links: int = 3
    equal_lengths: bool = True
    total_length: float = 3.0                  # sum of the major axes 2a_i when equal_lengths
    lengths: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    minor_axis: float = 0.1
    gap: float = 0.1
    density: float = 1.0
    fluid_density: float = 1.0
    frequency: float = 0.015
    amplitudes: list[float] = field(default_factory=lambda: [0.6, 0.4])       # A_1..A_{n-1} (sliders)
    phases: list[float] = field(default_factory=lambda: [0.0, -math.pi / 2])  # phi_1 = 0, phi_2..phi_{n-1}
    preview_lengths: dict[str, float] = field(default_factory=dict)           # free L_i slider values
    params: dict[str, ParamChoice] = field(default_factory=dict)
    derived: str = ""                          # one "L2 = 3 - L1 - L3" per line
    rows: str = ""                             # one constraint row per line
    objective: str = "efficiency"
    w_target: float = 24.0
    penalty: float = 10.0
    objectives: tuple[str, ...] = OBJECTIVES
    case: dict = field(default_factory=lambda: CaseConfig().to_dict())
    parallel_envs: int = 8

    # ---- derived views ----------------------------------------------------------------------------------------
    @property
    def free_names(self) -> list[str]:
        return [n for n in parameter_names(self.n_links) if self.params.get(n, ParamChoice()).free]

    def body_lengths(self) -> list[float]:
        if self.equal_lengths:
            return [float(self.total_length) / self.n_links] * self.n_links
        return [float(v) for v in self.lengths]

    def derived_map(self) -> dict[str, str]:
        """The derived lines as {name: expression}; ConfigError `derived[i]` on a malformed line."""
        out: dict[str, str] = {}
        for i, line in enumerate(l for l in self.derived.splitlines() if l.strip()):
            name, sep, expr = line.partition("=")
            if not sep or not name.strip() or not expr.strip() or expr.strip().startswith("="):
                raise ConfigError(f"derived[{i}]", line.strip(), "must read NAME = linear expression, e.g. "
                                  "'L2 = 3 - L1 - L3'")
            if name.strip() in out:
                raise ConfigError(f"derived[{i}]", line.strip(), f"{name.strip()} is defined twice")
            out[name.strip()] = expr.strip()
        return out

    def row_list(self) -> list[str]:
        return [line.strip() for line in self.rows.splitlines() if line.strip()]

    def bounds_of(self, name: str) -> tuple[Any, Any]:
        return parse_bounds(self.params.get(name, ParamChoice()).bounds, f"parameters.{name}")


def parse_bounds(text: str, field: str) -> tuple[Any, Any]:
    """'0, 1' -> (0.0, 1.0); '-2*pi, 0' -> ('-2*pi', 0.0); ', 1' -> (None, 1.0). Expressions stay text (parsed by
    LinearConstraints.build, which names the field on error)."""
    if not isinstance(text, str) or text.count(",") != 1:
        raise ConfigError(field, text, "bounds must read 'lower, upper' (e.g. '0, 1' or '-2*pi, 0'; leave a side "
                          "blank for no bound)")
    out = []
    for part in text.split(","):
        part = part.strip()
        if part.lower() in ("", "none", "inf", "+inf", "-inf"):
            out.append(None)
            continue
        try:
            out.append(float(part))
        except ValueError:
            out.append(part)
    return out[0], out[1]


def format_bound(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    return f"{float(value):g}"


# ---- forms from presets, scratch and gait files ----------------------------------------------------------------
def form_from_study(study: StudyConfig, source: str | None = None) -> FormState:
    n = study.body.n_links
    axes = list(study.body.major_axes)
    equal = max(axes) - min(axes) <= 1e-12
    params = {name: ParamChoice(False, DEFAULT_BOUNDS[kind_of(name)[0]]) for name in parameter_names(n)}
    for name, lo, hi in study.parameters:
        params[name] = ParamChoice(True, f"{format_bound(lo)}, {format_bound(hi)}")
    form = FormState(source=source or study.name, name=study.name, description=study.description, n_links=n,
                     equal_lengths=equal, total_length=float(sum(axes)), lengths=axes,
                     minor_axis=study.body.minor_axis, gap=study.body.gap, density=study.body.density,
                     fluid_density=study.body.fluid_density, frequency=study.gait.frequency,
                     amplitudes=list(study.gait.amplitudes), phases=list(study.gait.phases), params=params,
                     derived="\n".join(f"{k} = {v}" for k, v in study.derived), rows="\n".join(study.constraints),
                     objective=study.objective.kind, w_target=study.objective.w_target,
                     penalty=study.objective.penalty, objectives=tuple(study.objectives),
                     case=study.case.to_dict(), parallel_envs=study.parallel_envs)
    form.preview_lengths = {f"L{i + 1}": axes[i] for i in range(n) if params[f"L{i + 1}"].free}
    return form


def preset_form(name: str) -> FormState:
    if name == SCRATCH:
        return scratch_form()
    return form_from_study(load_preset(name), name)


def scratch_form(n_links: int = 3) -> FormState:
    """A new study: n equal links of 2a = 1, all amplitudes and phases free with the presets' bounds."""
    form = FormState(source=SCRATCH, name=SCRATCH_NAME, description="a study from scratch", n_links=n_links, equal_lengths=True,
                     total_length=float(n_links), lengths=[1.0] * n_links, amplitudes=[0.5] * (n_links - 1),
                     phases=[-0.5 * math.pi * i for i in range(n_links - 1)], rows="")
    form.params = {name: ParamChoice(kind_of(name)[0] != "L", DEFAULT_BOUNDS[kind_of(name)[0]])
                   for name in parameter_names(n_links)}
    return form


def resize_form(form: FormState, n_links: int) -> FormState:
    """The same form with n links: values kept where the indices exist, new links copy the last one. Derived lines
    and rows that mention parameters the new body lacks are dropped (they could not parse)."""
    n_links = check_int("body.links", n_links, lo=MIN_LINKS, hi=MAX_LINKS)
    if n_links == form.n_links:
        return form
    old = form.n_links
    grow = lambda seq, k, fill: list(seq[:k]) + [fill] * max(0, k - len(seq))  # noqa: E731
    lengths = grow(form.lengths, n_links, form.lengths[-1])
    amps = grow(form.amplitudes, n_links - 1, form.amplitudes[-1] if form.amplitudes else 0.5)
    phases = grow(form.phases, n_links - 1, form.phases[-1] if len(form.phases) > 1 else -math.pi / 2)
    phases[0] = 0.0
    params = {}
    for name in parameter_names(n_links):
        kind = kind_of(name)[0]
        params[name] = form.params.get(name, ParamChoice(kind != "L", DEFAULT_BOUNDS[kind]))
    valid = set(parameter_names(n_links))

    def fits(text: str, known: set[str]) -> bool:
        return all(t in known or not _NAME.match(t) for t in re.findall(r"[A-Za-z_]\w*", text))

    derived = "\n".join(l for l in form.derived.splitlines() if l.strip() and fits(l, valid))
    usable = {n for n, c in params.items() if c.free} | {l.partition("=")[0].strip() for l in derived.splitlines()}
    rows = "\n".join(l for l in form.rows.splitlines() if l.strip() and fits(l, usable))
    total = form.total_length * n_links / old if form.equal_lengths else float(sum(lengths))
    return replace(form, n_links=n_links, lengths=lengths, amplitudes=amps, phases=phases, params=params,
                   derived=derived, rows=rows, total_length=total, source=SCRATCH, name=SCRATCH_NAME,
                   description="a study from scratch",
                   preview_lengths={k: v for k, v in form.preview_lengths.items() if k in valid})


def form_with_gait(form: FormState, body: BodyConfig, gait: GaitConfig) -> FormState:
    """Load a gait file's body and gait into the form (the free-parameter choices are kept when the link count
    matches; otherwise the form becomes a scratch study of that many links)."""
    base = form if body.n_links == form.n_links else scratch_form(body.n_links)
    axes = list(body.major_axes)
    out = replace(base, equal_lengths=max(axes) - min(axes) <= 1e-12, total_length=float(sum(axes)), lengths=axes,
                  minor_axis=body.minor_axis, gap=body.gap, density=body.density, fluid_density=body.fluid_density,
                  amplitudes=list(gait.amplitudes), phases=list(gait.phases), frequency=gait.frequency)
    out.params = dict(base.params)
    out.preview_lengths = {n: axes[kind_of(n)[1] - 1] for n in out.free_names if n.startswith("L")}
    return out


# ---- validation ------------------------------------------------------------------------------------------------
def error_slot(field: str, free_names: Sequence[str] = ()) -> str:
    """Which UI slot a ConfigError field belongs next to."""
    if field.startswith(("body", "--links")):
        return "body"
    if field.startswith("gait"):
        return "gait"
    m = re.match(r"(?:constraints\.bounds|parameters)\.(\w+)", field)
    if m:
        return f"param:{m.group(1)}" if m.group(1) in free_names else "params"
    if field.startswith("parameters"):
        return "params"
    if field.startswith(("constraints.rows", "constraints")) and not field.startswith("constraints.substitutions"):
        return "rows"
    if field.startswith(("derived", "constraints.substitutions")):
        return "derived"
    if field.startswith("objective"):
        return "objective"
    return "study"


def body_config(form: FormState) -> BodyConfig:
    return BodyConfig.from_dict({"major_axes": form.body_lengths(), "minor_axis": form.minor_axis, "gap": form.gap,
                                 "density": form.density, "fluid_density": form.fluid_density})


def gait_config(form: FormState) -> GaitConfig:
    return GaitConfig.from_dict({"amplitudes": list(form.amplitudes), "phases": list(form.phases),
                                 "frequency": form.frequency})


def study_dict(form: FormState) -> dict[str, Any]:
    """The preset-shaped dict of the form (StudyConfig.from_dict input); ConfigError on malformed bounds/derived."""
    params = {name: list(form.bounds_of(name)) for name in form.free_names}
    return {"name": form.name or SCRATCH_NAME, "description": form.description,
            "body": {"major_axes": form.body_lengths(), "minor_axis": form.minor_axis, "gap": form.gap,
                     "density": form.density, "fluid_density": form.fluid_density},
            "gait": {"amplitudes": list(form.amplitudes), "phases": list(form.phases), "frequency": form.frequency},
            "case": dict(form.case),
            "objective": {"kind": form.objective, "w_target": form.w_target, "penalty": form.penalty},
            "objectives": list(form.objectives) if form.objective in form.objectives else list(OBJECTIVES),
            "parameters": params, "derived": form.derived_map(), "constraints": form.row_list(),
            "parallel_envs": form.parallel_envs}


@dataclass
class Validation:
    study: StudyConfig | None
    errors: dict[str, str]          # slot -> message (ConfigError text)

    @property
    def ok(self) -> bool:
        return self.study is not None and not self.errors


def _attempt(errors: dict[str, str], free: Sequence[str], fn, *args, slot: str | None = None):
    try:
        return fn(*args)
    except ConfigError as err:
        errors.setdefault(slot or error_slot(err.field, free), str(err))
        return None


def validate_form(form: FormState) -> Validation:
    """Check every part of the form on its own (so each field shows its own error), then build the StudyConfig."""
    errors: dict[str, str] = {}
    free = form.free_names
    _attempt(errors, free, check_int, "body.links", form.n_links, slot="body")
    if form.equal_lengths:
        _attempt(errors, free, lambda: check_number("body.total_length", form.total_length, lo=0.0, lo_open=True))
    body = _attempt(errors, free, body_config, form)
    gait = _attempt(errors, free, gait_config, form)
    if body is not None and gait is not None:
        _attempt(errors, free, gait.check_body, body)
    _attempt(errors, free, lambda: ObjectiveConfig(form.objective, form.w_target, form.penalty))
    if form.objective not in form.objectives:
        errors.setdefault("objective", str(ConfigError("objective.kind", form.objective, "this preset is defined for "
                                                       + ", ".join(form.objectives))))
    if not free:
        errors.setdefault("params", "parameters = []: a study needs at least one free parameter")
    for name in free:
        _attempt(errors, free, form.bounds_of, name)
    _attempt(errors, free, form.derived_map)
    _attempt(errors, free, constraints_of, form)
    study = None
    if not errors:
        study = _attempt(errors, free, lambda: StudyConfig.from_dict(study_dict(form)))
    return Validation(study, errors)


def constraints_of(form: FormState) -> LinearConstraints:
    names = form.free_names
    if not names:
        raise ConfigError("parameters", [], "a study needs at least one free parameter")
    return LinearConstraints.build(names, bounds={n: form.bounds_of(n) for n in names}, rows=form.row_list(),
                                   substitutions=form.derived_map())


# ---- the live constraint check ---------------------------------------------------------------------------------
@dataclass
class ConstraintCheck:
    info: dict | None               # inspect_constraints(...) output, None when not built
    error: str | None               # parse error (ConfigError text)
    slot: str                       # where the error belongs
    text: str                       # markdown for the panel
    skipped: bool = False


def check_constraints(form: FormState, force: bool = False) -> ConstraintCheck:
    free = form.free_names
    try:
        constraints = constraints_of(form)
    except ConfigError as err:
        slot = error_slot(err.field, free)
        return ConstraintCheck(None, str(err), slot, f"**Constraints not checked:** {err}")
    if len(free) > LIVE_CHECK_MAX_PARAMS and not force:
        return ConstraintCheck(None, None, "rows", f"{len(free)} free parameters: not checked live (the "
                               f"V-representation of a box alone has 2^{len(free)} vertices). Press "
                               "*Check constraints now*.", skipped=True)
    info = inspect_constraints(constraints)
    return ConstraintCheck(info, None, "rows", inspection_markdown(info, constraints))


def inspection_markdown(info: Mapping[str, Any], constraints: LinearConstraints | None = None) -> str:
    if info["empty"]:
        text = "**Feasible set: empty** ✗"
        if info.get("problem"):
            text += f" — {info['problem']}"
        if info.get("conflict"):
            text += "  \nConflicting rows: " + "; ".join(f"`{r}`" for r in info["conflict"])
        return text
    if info["dimension"] < 0:          # pycddlib failed
        return f"**Feasible set: not analysed** ✗ — {info.get('problem')}"
    m = constraints.dim if constraints is not None else info["expected_dimension"]
    shape = "bounded" if info["bounded"] else "unbounded"
    text = (f"**Feasible set: non-empty, {shape}** {'✓' if not info.get('problem') else '⚠'}  \n"
            f"dimension {info['dimension']} of {m} free parameters; {info['n_vertices']} vertices, "
            f"{info['n_rays']} rays, {info['n_lines']} lines (the actor's latent size is "
            f"{info['n_vertices'] + info['n_rays'] + info['n_lines']})")
    if info.get("problem"):
        text += f"  \n⚠ {info['problem']}"
    return text


# ---- the preview -----------------------------------------------------------------------------------------------
@dataclass
class PreviewResult:
    body: BodyConfig | None = None
    gait: GaitConfig | None = None
    record: dict | None = None
    sim: dict | None = None
    error: str | None = None
    slot: str = "gait"
    inside: bool | None = None      # design inside the study's constraints (None: unknown)
    values: dict[str, float] = field(default_factory=dict)


def preview_values(form: FormState, study: StudyConfig | None) -> dict[str, float]:
    """Parameter values of the sliders: every A_i and phi_i, the free L_i, and the derived names (when the study
    is valid)."""
    values = {f"A{i + 1}": float(a) for i, a in enumerate(form.amplitudes)}
    values.update({f"phi{i + 1}": float(p) for i, p in enumerate(form.phases) if i > 0})
    lengths = form.body_lengths()
    for name in form.free_names:
        if name.startswith("L"):
            values[name] = float(form.preview_lengths.get(name, lengths[kind_of(name)[1] - 1]))
    if study is not None and study.derived:
        x = [values.get(n, np.nan) for n in study.names]
        values.update({k: v for k, v in study.values(x).items() if k not in values})
    return values


def preview(form: FormState, study: StudyConfig | None = None, samples: int = PREVIEW_SAMPLES,
            feasible=None) -> PreviewResult:
    """The swimmer of the sliders, its surrogate metrics and motion over one cycle; never raises ConfigError."""
    out = PreviewResult()
    try:
        out.values = preview_values(form, study)
        axes = form.body_lengths()
        for name, value in out.values.items():
            kind, index = kind_of(name)
            if kind == "L":
                axes[index - 1] = value
        amps = [out.values[f"A{i + 1}"] for i in range(form.n_links - 1)]
        phases = [0.0] + [out.values[f"phi{i + 1}"] for i in range(1, form.n_links - 1)]
        out.body = BodyConfig.from_dict({"major_axes": axes, "minor_axis": form.minor_axis, "gap": form.gap,
                                         "density": form.density, "fluid_density": form.fluid_density})
        out.gait = GaitConfig.from_dict({"amplitudes": amps, "phases": phases, "frequency": form.frequency})
        out.gait.check_body(out.body)
        objective = ObjectiveConfig(form.objective if form.objective in OBJECTIVES else "efficiency",
                                    form.w_target if form.w_target > 0 else 24.0, form.penalty)
        env = SurrogateEnvironment(CaseConfig.from_dict(form.case), objective)
        out.record = env.evaluate([(out.body, out.gait)])[0]
        out.record["objective"] = {"kind": objective.kind, "value": objective.value(out.record)}
        out.sim = env.simulate(out.body, out.gait, samples=samples)
    except ConfigError as err:
        out.error, out.slot = str(err), ("body" if err.field.startswith("body") else "gait")
        out.sim = None
        return out
    if feasible is not None and study is not None:
        x = np.array([out.values[n] for n in study.names])
        out.inside = bool(feasible.contains(x[None, :])[0])
    return out


def metrics_markdown(result: PreviewResult) -> str:
    if result.error:
        return f"**Preview unavailable:** {result.error}"
    r = result.record
    if r is None:
        return "*no preview*"
    if r["status"] != "ok":
        return f"**status: {r['status']}** — {r['reason']}"
    obj = r["objective"]
    lines = ["| surrogate metric | value |", "| --- | --- |",
             f"| speed U_t (U_ref) | {r['speed']:.5g} |", f"| work W (positive, ½ ρ U_ref² (2a)²) | {r['work']:.5g} |",
             f"| efficiency F_η | {r['efficiency']:.5g} |" if r["efficiency"] is not None else "| efficiency F_η | — |",
             f"| speed score F_U | {r['speed_score']:.5g} |", f"| rotation per cycle (rad) | {r['rotation']:.4g} |",
             f"| **objective ({obj['kind']})** | **{obj['value']:.5g}** |" if obj["value"] is not None
             else f"| objective ({obj['kind']}) | — |"]
    if result.inside is not None:
        lines.append("")
        lines.append("design inside the study's constraints: " + ("yes ✓" if result.inside else "**no** ✗"))
    return "\n".join(lines)


def gait_file_markdown(gf: GaitFile, name: str = "") -> str:
    body, gait = gf.body, gf.gait
    prov = dict(gf.provenance)
    lines = [f"**{name or 'gait file'}**: {body.n_links} links, 2a = {list(body.major_axes)}",
             f"A = {[round(a, 4) for a in gait.amplitudes]}, phi = {[round(p, 4) for p in gait.phases]}"]
    if gf.objective is not None and gf.metrics:
        value = gf.objective.value(gf.metrics)
        lines.append(f"stored objective ({gf.objective.kind}) = {value:.5g}" if value is not None
                     else f"stored objective ({gf.objective.kind}): failed evaluation")
    if prov:
        lines.append(f"provenance: fidelity {prov.get('fidelity')}, grid {prov.get('grid')}, preset "
                     f"{prov.get('preset')}, seed {prov.get('seed')}")
    return "  \n".join(lines)


def reevaluate(gf: GaitFile, case: Mapping[str, Any] | None = None) -> dict:
    """The surrogate's metric record of a gait file (objective from the file, default efficiency)."""
    objective = gf.objective or ObjectiveConfig()
    env = SurrogateEnvironment(CaseConfig.from_dict(dict(case or {})), objective)
    record = env.evaluate([(gf.body, gf.gait)])[0]
    record["objective"] = {"kind": objective.kind, "value": objective.value(record)}
    return record


def compare_markdown(new: Mapping[str, Any], stored: Mapping[str, Any]) -> str:
    keys = (("speed", "speed U_t (U_ref)"), ("work", f"work W ({ENERGY_UNIT})"), ("efficiency", "efficiency F_η"),
            ("speed_score", "speed score F_U"))
    lines = ["| metric | surrogate now | stored in file |", "| --- | --- | --- |"]
    fmt = lambda v: "—" if v is None else (f"{v:.5g}" if isinstance(v, (int, float)) else str(v))  # noqa: E731
    for k, label in keys:
        lines.append(f"| {label} | {fmt(new.get(k))} | {fmt(stored.get(k))} |")
    lines.append(f"| fidelity | {new.get('fidelity')} | {stored.get('fidelity', '—')} |")
    return "\n".join(lines)


def slider_range(form: FormState, name: str, body: BodyConfig | None) -> tuple[float, float]:
    """Slider limits: the parameter's numeric bounds when free and finite, else its physical range."""
    kind, index = kind_of(name)
    lo = hi = None
    if name in form.free_names:
        try:
            blo, bhi = form.bounds_of(name)
            lo, hi = (_const(blo), _const(bhi))
        except ConfigError:
            pass
    if kind == "A":
        qmax = math.pi
        if body is not None:
            qmax = min(math.pi, float(body.max_joint_angles[index - 1]))
        lo = -qmax if lo is None else max(lo, -qmax)
        hi = qmax if hi is None else min(hi, qmax)
    elif kind == "phi":
        lo = -2 * math.pi if lo is None else lo
        hi = 2 * math.pi if hi is None else hi
    else:
        lo = max(form.minor_axis * 1.01, 0.05) if lo is None else lo
        hi = 3.0 if hi is None else hi
    if not hi > lo:
        hi = lo + 1e-3
    return float(lo), float(hi)


def _const(value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, str):
        from swimopt.optim.linexpr import parse_expression
        return float(parse_expression(value, ())[1])
    return float(value)


def source_options() -> list[str]:
    """What a study can start from: a preset, a published optimum of the paper's studies (`swimopt studies`; only
    those shipped), or scratch."""
    return preset_names() + [OPTIMUM_PREFIX + s.name for s in STUDIES if s.shipped_path.exists()] + [SCRATCH]


def optimum_recording(study: PaperStudy, workspace: Path) -> Path | None:
    """The Rerun recording of a published optimum: the one shipped beside its gait file, else one made into the
    explorer's workspace (`recording_target`); None if neither exists."""
    for path in (study.recording_path, recording_target(study, workspace)):
        if path.is_file():
            return path
    return None


def recording_target(study: PaperStudy, workspace: Path) -> Path:
    """Where the explorer looks for a recording the user made of a published optimum."""
    return Path(workspace) / "recordings" / f"{study.name}.rrd"


def published_study(source: str) -> PaperStudy | None:
    """The paper study a "Start from" choice names (`optimum: ref3-efficiency`), or None for a preset or scratch."""
    if not source.startswith(OPTIMUM_PREFIX):
        return None
    return get_study(source[len(OPTIMUM_PREFIX):])
