"""Presets (docs/cases.md) as data, the design-vector mapping, and the gait JSON format."""
import json
import math

import numpy as np
import pytest

from swimopt.assets import EXAMPLES_DIR
from swimopt.optim.gaitfile import GaitFile, validate_gait_json
from swimopt.optim.study import StudyConfig, load_preset, preset_names
from swimopt.solver.errors import ConfigError


def test_every_case_of_the_paper_is_a_preset():
    assert {"ref3", "var3", "eq5", "testA"} <= set(preset_names())
    expected = {  # links, free parameters, vertices of the feasible set, parallel envs (docs/cases.md)
        "ref3": (3, ("A1", "A2", "phi2"), 6, 8),
        "var3": (3, ("A1", "A2", "phi2", "L1", "L3"), None, 8),
        "eq5": (5, ("A1", "A2", "A3", "A4", "phi2", "phi3", "phi4"), 64, 10),
        "testA": (3, ("A1", "A2"), 3, 6),
    }
    for name, (links, params, n_vertices, envs) in expected.items():
        study = load_preset(name)
        assert study.body.n_links == links and study.names == params and study.parallel_envs == envs
        fs = study.feasible_set()
        if n_vertices:
            assert len(fs.vertices) == n_vertices
        assert sum(study.body.major_axes) == pytest.approx(3.0)
    assert set(load_preset("ref3").objectives) == {"efficiency", "speed"}


def test_testA_fixes_the_phase_and_bounds_the_amplitudes():
    study = load_preset("testA")
    fs = study.feasible_set()
    verts = {tuple(np.round(v, 12)) for v in fs.vertices}
    assert verts == {(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)}
    body, gait = study.configs([0.9, 0.4])
    assert gait.amplitudes == (0.9, 0.4) and gait.phases == (0.0, -math.pi / 2)


def test_var3_derives_the_middle_link_and_keeps_the_total_length():
    study = load_preset("var3")
    fs = study.feasible_set()
    for x in fs.vertices:
        body, _ = study.configs(x)
        assert sum(body.major_axes) == pytest.approx(3.0)
        assert all(0.4 - 1e-12 <= L <= 1.8 + 1e-12 for L in body.major_axes)
    body, gait = study.configs([0.8, 0.5, -1.0, 1.5, 0.6])
    assert body.major_axes == pytest.approx((1.5, 0.9, 0.6))
    np.testing.assert_allclose(study.design_of(body, gait), [0.8, 0.5, -1.0, 1.5, 0.6])


def test_eq5_phase_ordering_is_enforced():
    fs = load_preset("eq5").feasible_set()
    phases = fs.vertices[:, 4:]
    assert np.all(phases[:, 0] >= phases[:, 1] - 1e-12) and np.all(phases[:, 1] >= phases[:, 2] - 1e-12)
    assert phases.min() == pytest.approx(-2 * math.pi) and phases.max() == pytest.approx(0.0)


def test_a_design_and_its_mirror_are_the_same_swimmer_read_from_its_other_end():
    """ref3's A2 <= A1 keeps one of each pair (A1, A2, phi2), (A2, A1, -2 pi - phi2): the mirror of a design beyond
    that bound is the same gait in the set (closed form), var3's end links swap with it, and a study whose fixed
    values the mirror would change (testA's phi2 = -pi/2) has none. The potential-flow surrogate, periodic from the
    start, gives both the same speed and work: the same shapes at every instant, started at another phase."""
    from hypothesis import given, settings, strategies as st

    from swimopt.optim.environments import make_environment

    ref3, var3, test_a = load_preset("ref3"), load_preset("var3"), load_preset("testA")
    env = make_environment("surrogate", ref3.case, ref3.objective)

    @settings(max_examples=25, deadline=None)
    @given(a1=st.floats(0.05, 0.95), gap=st.floats(0.01, 0.5), phi2=st.floats(-2 * math.pi + 1e-3, -1e-3))
    def check(a1, gap, phi2):
        x = np.array([a1, min(a1 + gap, 1.0), phi2])  # A2 > A1: outside ref3's set
        m = ref3.mirror(x)
        assert m == pytest.approx([x[1], x[0], -2 * math.pi - phi2], abs=1e-12)
        assert ref3.feasible_set().contains(m) and ref3.mirror(m) is None  # a feasible design's mirror is not
        here, there = env.evaluate([ref3.configs(x), ref3.configs(m)])
        assert there["speed"] == pytest.approx(here["speed"], rel=1e-9, abs=1e-12)
        assert there["work"] == pytest.approx(here["work"], rel=1e-6)

    check()
    x = np.array([0.6, 0.9, -4.2, 0.8, 1.3])  # A2 > A1; L1 = 0.8, L3 = 1.3 (L2 = 0.9)
    assert var3.mirror(x) == pytest.approx([0.9, 0.6, 4.2 - 2 * math.pi, 1.3, 0.8], abs=1e-12)
    assert test_a.mirror(np.array([0.5, 0.9])) is None


def test_preset_round_trips_and_rejects_bad_fields():
    study = load_preset("var3")
    again = StudyConfig.from_dict(json.loads(json.dumps(study.to_dict())))
    assert again == study
    bad = study.to_dict()
    bad["parameters"]["phi1"] = [0, 1]
    with pytest.raises(ConfigError, match="phi1 = 0 is the reference phase"):
        StudyConfig.from_dict(bad)
    bad = study.to_dict()
    bad["constraints"] = ["A2 <= A1*A1"]
    with pytest.raises(ConfigError, match="A2 <= A1\\*A1"):
        StudyConfig.from_dict(bad)
    with pytest.raises(ConfigError, match="unknown preset; available: .*ref3"):
        load_preset("ref4")


def test_gait_file_round_trip(tmp_path):
    study = load_preset("ref3")
    gf = GaitFile(body=study.body, gait=study.gait, objective=study.objective,
                  metrics={"status": "ok", "speed": 0.4, "efficiency": 0.02, "work": 1.0},
                  provenance={"fidelity": "surrogate", "seed": 3})
    path = gf.write(tmp_path / "g.json")
    back = GaitFile.read(path)
    assert back.body == study.body and back.gait == study.gait and back.objective == study.objective
    assert json.loads(path.read_text())["objective"]["value"] == 0.02


@pytest.mark.parametrize("mutate,where,needle", [
    (lambda d: d["gait"].__setitem__("amplitudes", [0.5, "x"]), "gait.amplitudes[1]", "type number"),
    (lambda d: d["gait"].__setitem__("amplitudes", [0.5, 4.0]), "gait.amplitudes[1]", "<= 3.14159"),
    (lambda d: d["body"].pop("gap"), "body", "'gap' is required"),
    (lambda d: d.__setitem__("schema", "swimopt/gait@9"), "schema", "swimopt/gait@1"),
    (lambda d: d["body"].__setitem__("colour", 1), "body", "colour"),
    (lambda d: d["gait"].__setitem__("phases", [0.2, 0.0]), "gait.phases[0]", "must be 0"),
    (lambda d: d["gait"].__setitem__("amplitudes", [0.5, 0.5, 0.5]), "gait.phases", "one value per joint"),
])
def test_malformed_gait_files_point_at_the_field(mutate, where, needle):
    data = json.loads((EXAMPLES_DIR / "ref3_sample.json").read_text())
    mutate(data)
    with pytest.raises(ConfigError) as err:
        GaitFile.from_dict(data)
    assert str(err.value).startswith(where) and needle in str(err.value)


def test_example_gait_file_is_valid():
    data = json.loads((EXAMPLES_DIR / "ref3_sample.json").read_text())
    validate_gait_json(data)
    GaitFile.from_dict(data)


def test_gait_files_state_the_energy_unit_and_older_files_keep_their_meaning(tmp_path):
    """Energies are in the paper's unit 1/2 rho U_ref^2 (2a)^2 (W_target = 24 as in the paper). A file written
    before that (no `units`, energies in rho U_ref^2 (2a)^2) reads with its energies doubled: the same work."""
    data = json.loads((EXAMPLES_DIR / "ref3_sample.json").read_text())
    assert data["units"]["energy"] == "1/2 rho U_ref^2 (2a)^2"
    current = GaitFile.from_dict({**data, "metrics": {"work": 10.0, "positive_work": 12.0, "speed": 1.0}})
    assert current.metrics["work"] == 10.0 and current.objective.w_target == 24.0
    legacy = {k: v for k, v in data.items() if k != "units"}
    older = GaitFile.from_dict({**legacy, "metrics": {"work": 10.0, "positive_work": 12.0, "speed": 1.0}})
    assert (older.metrics["work"], older.metrics["positive_work"], older.metrics["speed"]) == (20.0, 24.0, 1.0)
    assert older.objective.w_target == 48.0  # the old default budget, twice the paper's
    assert older.objective.penalty == 2.5  # 10 (W - 24)^2 in the old unit = 2.5 (2W - 48)^2
    per_cycle = GaitFile.from_dict({**legacy, "metrics": {"per_cycle": {"net_work": [1.0, None], "speed": [0.5]}}})
    assert per_cycle.metrics["per_cycle"] == {"net_work": [2.0, None], "speed": [0.5]}
    written = json.loads(older.write(tmp_path / "g.json").read_text())
    assert written["units"]["energy"] == "1/2 rho U_ref^2 (2a)^2" and written["metrics"]["work"] == 20.0
    with pytest.raises(ConfigError) as err:
        GaitFile.from_dict({**data, "units": {"energy": "rho U_ref^2 (2a)^2"}})
    assert str(err.value).startswith("units.energy")
