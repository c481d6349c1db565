"""The explorer UI's form logic (app.ui_model), without a server: what a user types becomes a StudyConfig, field
errors, a feasible-set inspection and a surrogate preview."""
import math

import numpy as np
import pytest

from swimopt.app.ui_model import (SCRATCH, check_constraints, error_slot, form_with_gait, parameter_names, parse_bounds,
                          preset_form, preview, resize_form, scratch_form, slider_range, source_options, study_dict,
                          validate_form)
from swimopt.optim.constraints import inspect_constraints
from swimopt.optim.paper_studies import STUDIES_DIR
from swimopt.optim.study import StudyConfig, load_preset, preset_names
from swimopt.solver.body import BodyConfig
from swimopt.solver.gait import GaitConfig
from swimopt.solver.surrogate import SurrogateEnvironment


@pytest.mark.parametrize("name", preset_names())
def test_preset_form_rebuilds_the_preset(name):
    """A preset loaded into the form and built back is the same study (same H-representation and base swimmer)."""
    study = load_preset(name)
    v = validate_form(preset_form(name))
    assert v.ok, v.errors
    assert v.study.names == study.names
    assert v.study.linear_constraints == study.linear_constraints
    assert v.study.body == study.body and v.study.gait == study.gait
    assert v.study.objective == study.objective


def test_sources_are_the_presets_the_shipped_optima_and_scratch():
    options, presets = source_options(), preset_names()
    assert options[:len(presets)] == presets and options[-1] == SCRATCH
    assert sorted(options[len(presets):-1]) == sorted(f"optimum: {path.stem}" for path in STUDIES_DIR.glob("*.json"))
    assert set(preset_names()) >= {"ref3", "var3", "eq5", "testA"}


def test_parameter_names_follow_the_study_convention():
    assert parameter_names(3) == ["A1", "A2", "phi2", "L1", "L2", "L3"]
    assert len(parameter_names(10)) == 9 + 8 + 10


def test_scratch_study_equal_lengths_total():
    form = scratch_form(4)
    form.total_length = 2.4
    v = validate_form(form)
    assert v.ok, v.errors
    assert v.study.body.major_axes == pytest.approx((0.6,) * 4)
    assert v.study.names == ("A1", "A2", "A3", "phi2", "phi3")
    assert study_dict(form)["parameters"]["phi2"] == ["-2*pi", 0.0]


def test_bounds_text():
    assert parse_bounds("0, 1", "f") == (0.0, 1.0)
    assert parse_bounds("-2*pi, 0", "f") == ("-2*pi", 0.0)
    assert parse_bounds(", 1", "f") == (None, 1.0)
    with pytest.raises(Exception, match="lower, upper"):
        parse_bounds("0 1", "f")


def test_each_error_lands_next_to_its_field():
    form = preset_form("ref3")
    form.minor_axis = -0.1
    form.params["A1"].bounds = "0, 1, 2"
    form.rows = "A2 <= A1\nA1 * A2 <= 1"
    form.derived = "L2 3 - L1"
    form.objective, form.w_target = "speed", -1.0
    v = validate_form(form)
    assert v.study is None
    assert "body.minor_axis" in v.errors["body"]
    assert "parameters.A1" in v.errors["param:A1"]
    assert "derived[0]" in v.errors["derived"]
    assert "objective.w_target" in v.errors["objective"]
    form.params["A1"].bounds = "0, 1"
    form.derived = ""
    assert "constraints.rows[1]" in validate_form(form).errors["rows"]
    assert "non-linear" in validate_form(form).errors["rows"]


def test_error_slots():
    free = ["A1", "phi2"]
    assert error_slot("body.major_axes[1]", free) == "body"
    assert error_slot("gait.amplitudes[0]", free) == "gait"
    assert error_slot("constraints.bounds.phi2[0]", free) == "param:phi2"
    assert error_slot("constraints.rows[3]", free) == "rows"
    assert error_slot("constraints.substitutions.L2", free) == "derived"
    assert error_slot("objective.kind", free) == "objective"


def test_no_free_parameter_is_an_error():
    form = preset_form("testA")
    for choice in form.params.values():
        choice.free = False
    assert "at least one free parameter" in validate_form(form).errors["params"]


def test_constraint_check_matches_inspect_constraints():
    form = preset_form("eq5")
    check = check_constraints(form)
    info = inspect_constraints(load_preset("eq5").linear_constraints)
    assert check.info == info
    assert "bounded" in check.text and f"{info['n_vertices']} vertices" in check.text
    assert f"dimension {info['dimension']} of 7" in check.text


def test_constraint_check_reports_empty_and_flat_sets():
    form = preset_form("ref3")
    form.rows = "A2 <= A1\nA1 + A2 <= -1"
    check = check_constraints(form)
    assert check.info["empty"] and "empty" in check.text and "contradict" in check.text
    form.rows = "A2 <= A1\nA1 <= A2"
    check = check_constraints(form)
    assert not check.info["empty"] and check.info["problem"] and "flatter" in check.text
    form.rows = "A2 - A1 <= 0\nA1 + A2 >= 0.5"
    check = check_constraints(form)
    assert not check.info["empty"] and check.info["problem"] is None and check.error is None


def test_unbounded_set_and_parse_error():
    form = preset_form("testA")
    form.params["A1"].bounds = "0,"
    form.params["A2"].bounds = "0,"
    check = check_constraints(form)
    assert "unbounded" in check.text and check.info["n_rays"] > 0
    form.rows = "A2 <= A9"
    check = check_constraints(form)
    assert check.info is None and check.slot == "rows" and "unknown name 'A9'" in check.error


def test_big_studies_are_checked_on_demand_only():
    form = scratch_form(7)
    for name in parameter_names(7):
        form.params[name].free = name[0] in "Ap"  # 6 A + 5 phi = 11 > LIVE_CHECK_MAX_PARAMS
    check = check_constraints(form)
    assert check.skipped and check.info is None and "Check constraints now" in check.text


def test_resize_keeps_values_and_drops_rows_that_no_longer_parse():
    form = preset_form("var3")
    grown = resize_form(form, 5)
    assert grown.n_links == 5 and grown.lengths[:3] == [1.0, 1.0, 1.0] and len(grown.amplitudes) == 4
    assert validate_form(grown).ok, validate_form(grown).errors
    shrunk = resize_form(form, 2)
    assert "L2" not in shrunk.rows and shrunk.derived == ""
    assert validate_form(shrunk).ok, validate_form(shrunk).errors
    with pytest.raises(Exception, match="body.links"):
        resize_form(form, 11)


def test_preview_is_the_surrogate_of_the_sliders():
    form = preset_form("ref3")
    form.amplitudes = [0.8, 0.5]
    form.phases = [0.0, -2.0]
    result = preview(form, validate_form(form).study)
    body, gait = BodyConfig(), GaitConfig((0.8, 0.5), (0.0, -2.0))
    expected = SurrogateEnvironment().evaluate([(body, gait)])[0]
    assert result.error is None
    assert result.record["speed"] == pytest.approx(expected["speed"], rel=1e-12)
    assert result.record["objective"]["value"] == pytest.approx(expected["efficiency"], rel=1e-12)
    assert result.sim["poses"].shape[1:] == (3, 3)
    assert np.allclose(result.sim["centroid"][0], 0.0)


def test_preview_applies_free_and_derived_lengths():
    form = preset_form("var3")
    form.preview_lengths = {"L1": 0.8, "L3": 1.2}
    study = validate_form(form).study
    result = preview(form, study, feasible=study.feasible_set())
    assert result.body.major_axes == pytest.approx((0.8, 1.0, 1.2))  # L2 = 3 - L1 - L3
    assert result.inside is True
    form.preview_lengths = {"L1": 1.8, "L3": 1.8}                     # L2 = -0.6: not a body
    result = preview(form, study)
    assert result.sim is None and "body.major_axes[1]" in result.error


def test_preview_outside_constraints_is_flagged():
    form = preset_form("ref3")
    form.amplitudes = [0.3, 0.6]                                      # violates A2 <= A1
    study = validate_form(form).study
    assert preview(form, study, feasible=study.feasible_set()).inside is False


def test_slider_ranges():
    form = preset_form("ref3")
    assert slider_range(form, "A1", None) == (0.0, 1.0)
    assert slider_range(form, "phi2", None) == pytest.approx((-2 * math.pi, 0.0))
    form.params["A1"].free = False
    body = BodyConfig()
    lo, hi = slider_range(form, "A1", body)
    assert hi == pytest.approx(body.max_joint_angles[0]) and lo == -hi


def test_form_with_gait_switches_link_count():
    body = BodyConfig(major_axes=(0.6,) * 5)
    gait = GaitConfig((0.3,) * 4, (0.0, -0.5, -1.0, -1.5))
    form = form_with_gait(preset_form("ref3"), body, gait)
    assert form.n_links == 5 and form.source == SCRATCH and form.amplitudes == [0.3] * 4
    v = validate_form(form)
    assert v.ok and v.study.body == body and v.study.gait == gait
    assert isinstance(StudyConfig.from_dict(study_dict(form)), StudyConfig)
