"""Property-based fuzzing of what a user hands swimopt: gait files, preset files, constraint rows and command-line
options. Whatever the input, the command line answers with exit code 2 and one line naming the field, or runs
(exit 0 or 1) with every metric of an "ok" record finite; never a traceback, never a non-finite metric with status
"ok". Budget: a few hundred examples in all, derandomised (the same examples on every run) and without deadlines,
so the suite is bounded and cannot flake (`-p no:randomly` is not needed; raise `max_examples` to hunt locally)."""
import json
import math
import uuid

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from swimopt.app.cli import main
from swimopt.assets import EXAMPLES_DIR, PRESETS_DIR
from swimopt.optim.study import StudyConfig
from swimopt.solver.errors import ConfigError
from swimopt.solver.metrics import METRIC_KEYS

FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
GAIT = json.loads((EXAMPLES_DIR / "ref3_sample.json").read_text())
PRESET = json.loads((PRESETS_DIR / "testA.json").read_text())

numbers = st.one_of(st.integers(min_value=-10**400, max_value=10**400), st.floats(allow_nan=False),
                    st.sampled_from([0, -1, 1e-320, 1e-300, 1e300, 1e308, 5e-324, 2**53 + 1]))
json_values = st.recursive(st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=12)),
                           lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                   st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                           max_leaves=12)


def paths(doc: dict) -> list[tuple]:
    """Every path (tuple of keys and indices) into a JSON document."""
    out = [()]
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for key, value in items:
        out += [(key, *p) for p in paths(value)]
    return out


def mutate(doc, path: tuple, value):
    if not path:
        return value
    copy = json.loads(json.dumps(doc))
    node = copy
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return copy


def check_outcome(code: int, out: str, err: str) -> None:
    assert code in (0, 1, 2), code
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swimopt: error: ") and " = " in lines[0], err
        assert "Traceback" not in err
        return
    record = json.loads(out)
    if record["status"] == "ok":
        assert code == 0
        for key in METRIC_KEYS:
            value = record[key]
            if key == "displacement":
                assert all(math.isfinite(v) for v in value), record
            elif key != "efficiency" or record["work"] > 0:
                assert isinstance(value, (int, float)) and math.isfinite(value), (key, record)
    else:
        assert code == 1 and record["reason"]


def run_cli(capsys, argv) -> None:
    code = main(argv)
    captured = capsys.readouterr()
    check_outcome(code, captured.out, captured.err)


@FUZZ
@given(data=st.data())
def test_any_gait_file(tmp_path, capsys, data):
    path = data.draw(st.sampled_from(paths(GAIT)))
    doc = mutate(GAIT, path, data.draw(json_values))
    encoding = data.draw(st.sampled_from(["utf-8", "utf-8", "utf-8", "utf-16", "latin-1", "bytes"]))
    gait = tmp_path / "gait.json"
    if encoding == "bytes":
        gait.write_bytes(data.draw(st.binary(max_size=64)))
    else:
        gait.write_bytes(json.dumps(doc, ensure_ascii=False).encode(encoding, errors="replace"))
    run_cli(capsys, ["evaluate", "--preset", "ref3", "--gait", str(gait), "--json"])


@FUZZ
@given(data=st.data())
def test_any_preset_file(tmp_path, capsys, data):
    path = data.draw(st.sampled_from(paths(PRESET)))
    doc = mutate(PRESET, path, data.draw(json_values))
    preset = tmp_path / "preset.json"
    preset.write_text(json.dumps(doc))
    run_cli(capsys, ["evaluate", "--preset", str(preset), "--json"])


row_tokens = st.sampled_from(["A1", "A2", "phi2", "L1", "pi", "x", "0", "1", "0.5", "1e-12", "1e308", "1e999",
                              "+", "-", "*", "/", "**", "^", "(", ")", "<=", ">=", "==", "=", "<", "≤", "≥", " ",
                              ",", ";", "__import__", "'", "\\", "\x00", "é"])


@settings(FUZZ, max_examples=80)
@given(rows=st.lists(st.lists(row_tokens, min_size=1, max_size=12).map("".join), min_size=1, max_size=3))
def test_any_constraint_rows(rows):
    """A preset's rows either give a feasible set of gaits inside every row, or one ConfigError naming them."""
    doc = {**PRESET, "constraints": rows}
    try:
        feasible = StudyConfig.from_dict(doc).feasible_set()
    except ConfigError as err:
        assert "\n" not in str(err) and str(err).startswith(("constraint", "preset", "parameters"))
        return
    assert feasible.contains(feasible.vertices).all()


options = st.sampled_from([
    ("--set", st.text(max_size=12)), ("--set", st.tuples(st.sampled_from(["A1", "A2", "phi2", "L1", "f", "A9"]),
                                                         numbers).map(lambda p: f"{p[0]}={p[1]}")),
    ("--cycles", st.integers(-5, 5).map(str)), ("--objective", st.text(max_size=8)),
    ("--w-target", numbers.map(str)), ("--fidelity", st.sampled_from(["surrogate", "", "coarse"])),
    ("--frames-per-cycle", st.integers(-3, 3).map(str)), ("--gait", st.sampled_from(["", ".", "x" * 5000])),
    ("--preset", st.sampled_from(["", ".", "ref3", "nope", "x" * 5000, "/"]))])


@FUZZ
@given(data=st.data())
def test_any_evaluate_options(capsys, data):
    argv = ["evaluate", "--json"]
    chosen = data.draw(st.lists(options, min_size=1, max_size=3))
    if not any(name == "--preset" for name, _ in chosen):
        argv += ["--preset", "testA"]
    for name, values in chosen:
        argv += [name, data.draw(values)]
    if any(name == "--fidelity" for name, _ in chosen) and "coarse" in argv and "--cycles" not in argv:
        return  # a fluid evaluation of 30 periods is no fuzz example
    if "coarse" in argv and "--cycles" in argv:
        cycles = argv[argv.index("--cycles") + 1]
        if int(cycles) >= 1:
            return
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own refusal (a missing value, an unknown choice): usage, error, exit 2
        err = capsys.readouterr().err
        assert exit_.code == 2 and err.strip().splitlines()[-1].startswith("swimopt evaluate: error: ")
        assert "Traceback" not in err
        return
    captured = capsys.readouterr()
    check_outcome(code, captured.out, captured.err)


small = st.integers(-3, 4).map(str)
optimize_options = st.sampled_from([
    ("--strategy", st.sampled_from(["source", "", "nope", "SOURCE"])),  # fluid strategies would run the fluid solver
    ("--target-grid", st.sampled_from(["", "nope", "surrogate", "x" * 5000])), ("--alpha-c", numbers.map(str)),
    ("--seed", st.one_of(small, st.text(max_size=6))), ("--updates", small), ("--target-updates", small),
    ("--population", small), ("--workers", small), ("--timeout", numbers.map(str)),
    ("--until-periodic", numbers.map(str)), ("--periodic-periods", small), ("--periodic-min-cycles", small),
    ("--rerun-url", st.sampled_from(["", "not a url", "http://[::1"])),
    ("--objective", st.text(max_size=8)), ("--w-target", numbers.map(str)),
    ("--fidelity", st.sampled_from(["surrogate", "", "nope"])),
    ("--middle-grid", st.sampled_from(["", "nope", "surrogate", "coarse"])), ("--middle-updates", small),
    ("--target-patience", small), ("--target-min-gain", numbers.map(str)),
    ("--start-at", st.one_of(st.text(max_size=12), numbers.map(lambda v: f"A1={v}"))),
    ("--preset", st.sampled_from(["", ".", "testA", "nope", "x" * 5000]))])


@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_any_optimize_options(tmp_path, capsys, data):
    """A surrogate job with any options either runs to its gait file with finite metrics, or is refused in one line
    naming the field (argparse's own refusals: its usage and one error line)."""
    out = tmp_path / uuid.uuid4().hex / "job"  # a new workspace per example
    argv = ["optimize", "--out", str(out), "--updates", "2"]
    chosen = data.draw(st.lists(optimize_options, min_size=1, max_size=3))
    if not any(name == "--preset" for name, _ in chosen):
        argv += ["--preset", "testA"]
    for name, values in chosen:
        argv += [name, data.draw(values)]
    try:
        code = main(argv)
    except SystemExit as exit_:
        err = capsys.readouterr().err
        assert exit_.code == 2 and err.strip().splitlines()[-1].startswith("swimopt optimize: error: ")
        assert "Traceback" not in err
        return
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if code == 2:
        lines = [line for line in captured.err.strip().splitlines() if line.startswith("swimopt: error: ")]
        assert len(lines) == 1 and " = " in lines[0], captured.err
        assert not (out / "history.jsonl").exists()  # a refused job leaves nothing behind
        return
    assert code == 0, captured.err
    best = json.loads((out / "best_gait.json").read_text())
    assert all(math.isfinite(best["metrics"][key]) for key in ("speed", "work", "efficiency"))


studies_options = st.sampled_from([
    ("--workspace", st.sampled_from(["", ".", "x" * 5000, "ws"])), ("--workers", small),
    ("--step", numbers.map(str)), ("--climb", small), ("--to", st.sampled_from(["", "x" * 5000, "out"])),
    ("--json", None)])


@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_any_studies_command(tmp_path, capsys, monkeypatch, data):
    """`swimopt studies` with any action, study name and options lists, or is refused in one line naming the field;
    a valid `run` would start a fluid search and is not drawn."""
    monkeypatch.chdir(tmp_path)
    action = data.draw(st.sampled_from(["list", "run", "verify", "ship", "results", "", "nope"]))
    name = data.draw(st.sampled_from([None, "ref3-efficiency", "eq5-speed", "", "nope", "x" * 5000]))
    argv = ["studies", action] + ([] if name is None else [name])
    for option, values in data.draw(st.lists(studies_options, max_size=3)):
        argv += [option] if values is None else [option, data.draw(values)]
    if action == "run" and name in ("ref3-efficiency", "eq5-speed"):
        return
    try:
        code = main(argv)
    except SystemExit as exit_:
        err = capsys.readouterr().err
        assert exit_.code == 2 and err.strip().splitlines()[-1].startswith("swimopt studies: error: ")
        return
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if code == 2:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("swimopt: error: ") and " = " in lines[0], captured.err
        return
    listed = ((action == "list" and name is None)
              or (action == "results" and name in (None, "ref3-efficiency", "eq5-speed")))
    assert code == 0 and listed, (argv, captured)
