"""The explorer's Study tab: preset or scratch body, free parameters and bounds, derived names, constraint rows,
objective, and the status line. Widgets only: the form logic is `app.ui_model`."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import viser

from swimopt.app.ui_model import (LIVE_CHECK_MAX_PARAMS, ConstraintCheck, FormState, ParamChoice, Validation, kind_of,
                                  optimum_recording, parameter_names, preset_form, published_study, recording_target,
                                  resize_form, source_options)
from swimopt.app.ui_widgets import error_html, show_error
from swimopt.optim.gaitfile import GaitFile
from swimopt.solver.body import MAX_LINKS, MIN_LINKS
from swimopt.solver.case import ENERGY_UNIT
from swimopt.solver.errors import ConfigError, check_int
from swimopt.solver.metrics import OBJECTIVES

if TYPE_CHECKING:
    from swimopt.app.ui import ExplorerApp

SOURCE_HINT = ("a preset (the paper's cases, docs/cases.md), a published optimum of the paper's studies (its preset, "
               "gait and metrics; docs/studies.md) or a study from scratch")


@dataclass
class ParamHandles:
    """One parameter's row: free or not, its bounds, its error line."""
    free: viser.GuiCheckboxHandle
    bounds: viser.GuiTextHandle
    error: viser.GuiMarkdownHandle

    def remove(self) -> None:
        for handle in (self.free, self.bounds, self.error):
            handle.remove()


@dataclass
class StudyHandles:
    source: viser.GuiDropdownHandle
    description: viser.GuiMarkdownHandle
    recording: viser.GuiButtonHandle        # a published optimum's recording, into the Rerun viewer
    recording_md: viser.GuiMarkdownHandle
    links: viser.GuiNumberHandle
    equal: viser.GuiCheckboxHandle
    total: viser.GuiNumberHandle
    lengths_folder: viser.GuiFolderHandle
    minor: viser.GuiNumberHandle
    gap: viser.GuiNumberHandle
    body_err: viser.GuiMarkdownHandle
    params_folder: viser.GuiFolderHandle
    params_err: viser.GuiMarkdownHandle
    derived: viser.GuiTextHandle
    derived_err: viser.GuiMarkdownHandle
    rows: viser.GuiTextHandle
    rows_err: viser.GuiMarkdownHandle
    check: viser.GuiMarkdownHandle
    check_now: viser.GuiButtonHandle
    objective: viser.GuiDropdownHandle
    w_target: viser.GuiNumberHandle
    objective_err: viser.GuiMarkdownHandle
    status: viser.GuiMarkdownHandle
    lengths: list[viser.GuiNumberHandle] = field(default_factory=list)      # 2a_i, one per link
    params: dict[str, ParamHandles] = field(default_factory=dict)           # by parameter name


class StudyPanel:
    def __init__(self, app: "ExplorerApp"):
        self.app, w = app, app.widgets
        gui, f, cb = w.gui, app.state.form, w.callback
        source = gui.add_dropdown("Start from", source_options(), initial_value=f.source, hint=SOURCE_HINT)
        description = gui.add_markdown("")
        recording = gui.add_button("Open its recording in Rerun", visible=False,
                                   hint="one period of the published optimum at the verification grid: vorticity, "
                                   "pressure, outline, midline and joint powers")
        recording_md = gui.add_markdown("", visible=False)
        with gui.add_folder("Body"):
            links = gui.add_number("Links", f.n_links, min=MIN_LINKS, max=MAX_LINKS, step=1,
                                   hint=f"{MIN_LINKS} to {MAX_LINKS} links")
            equal = gui.add_checkbox("Equal lengths", f.equal_lengths)
            total = gui.add_number("Total length", f.total_length, min=0.0, step=0.05,
                                   hint="sum of the major axes 2a_i (in 2a_ref)")
            lengths_folder = gui.add_folder("Link lengths 2a_i", expand_by_default=False)
            minor = gui.add_number("Minor axis 2b", f.minor_axis, min=0.0, step=0.01)
            gap = gui.add_number("Gap 2e", f.gap, min=0.0, step=0.01)
            body_err = gui.add_markdown("", visible=False)
        with gui.add_folder("Free parameters"):
            params_folder = gui.add_folder("Parameters (free, bounds 'lower, upper')")
            params_err = gui.add_markdown("", visible=False)
            derived = gui.add_text("Derived", f.derived, multiline=True, hint="one per line, e.g. L2 = 3 - L1 - L3")
            derived_err = gui.add_markdown("", visible=False)
        with gui.add_folder("Constraints"):
            rows = gui.add_text("Rows", f.rows, multiline=True,
                                hint="one linear row per line, e.g. A2 - A1 <= 0, 0.4 <= L2 <= 1.8")
            rows_err = gui.add_markdown("", visible=False)
            check = gui.add_markdown("")
            check_now = gui.add_button("Check constraints now", hint="run the feasible-set analysis even for more "
                                       f"than {LIVE_CHECK_MAX_PARAMS} free parameters")
        with gui.add_folder("Objective"):
            objective = gui.add_dropdown("Objective", list(OBJECTIVES), initial_value=f.objective)
            w_target = gui.add_number("W_target", f.w_target, min=0.0, step=1.0,
                                      hint=f"work limit of the speed objective (Eq. 22), in {ENERGY_UNIT}")
            objective_err = gui.add_markdown("", visible=False)
        status = gui.add_markdown("")
        self.h = h = StudyHandles(source, description, recording, recording_md, links, equal, total, lengths_folder,
                                  minor, gap, body_err, params_folder, params_err, derived, derived_err, rows, rows_err,
                                  check, check_now, objective, w_target, objective_err, status)
        h.source.on_update(cb(lambda e: self.load_source(h.source.value)))
        h.links.on_update(cb(lambda e: self._on_links()))
        h.equal.on_update(cb(lambda e: self._on_equal()))
        for handle, attr in ((h.total, "total_length"), (h.minor, "minor_axis"), (h.gap, "gap"),
                             (h.w_target, "w_target")):
            handle.on_update(cb(lambda e, attr=attr, handle=handle: self._set_form(attr, handle.value)))
        for handle, attr in ((h.derived, "derived"), (h.rows, "rows"), (h.objective, "objective")):
            handle.on_update(cb(lambda e, attr=attr, handle=handle: self._set_form(attr, handle.value)))
        h.check_now.on_click(lambda e: app.submit_check(force=True))
        h.recording.on_click(cb(lambda e: self.open_recording()))

    # ---- events -----------------------------------------------------------------------------------------------
    def load_source(self, source: str) -> None:
        """Start from a preset, a published optimum or scratch: the whole form is replaced. A published optimum is
        its study's preset with the optimum's gait in the preview, and the shipped file shown as an imported gait
        (its metrics at the search and verification grids; "Re-evaluate" replays it)."""
        study = published_study(source)
        with self.app.widgets.lock:
            self.app.state.form = preset_form(study.preset if study else source)
            self.app.state.form.source = source
            self.app.sync_widgets()
            self.app.form_changed()
        self.h.recording.visible = study is not None
        self.h.recording_md.content, self.h.recording_md.visible = "", False
        if study is not None:
            gf = GaitFile.read(study.shipped_path)
            self.app.gait.show_imported(gf, study.shipped_path.name)
            self.app.load_gait(gf)

    def open_recording(self) -> str:
        """The published optimum's recording into the Rerun viewer, or what to do when there is none (or no viewer);
        returns what the panel shows."""
        from swimopt.app.recording import replay_recording

        study, app = published_study(self.app.state.form.source), self.app
        if study is None:
            return ""
        path = optimum_recording(study, app.workspace)
        if path is None:
            command = study.recording_command(recording_target(study, app.workspace))
            text = (f"No recording of this optimum yet: `{command}` makes it (30 periods from rest at "
                    f"`{study.verify_grid}`, about 70 core-minutes at `paper`); then press again.")
        elif app.viewer is None:
            text = f"The Rerun viewer is off (`swimopt serve --no-rerun`): `rerun {path}` opens the recording."
        else:
            try:
                replay_recording(path, f"optimum-{study.name}", stream_url=app.viewer.grpc_url)
                text = (f"In the [Rerun viewer]({app.rerun_url}): `{path.name}`, one period of the optimum at "
                        f"`{study.verify_grid}` (recording `optimum-{study.name}`).")
            except ConfigError as err:
                text = error_html(str(err))
        self.h.recording_md.content, self.h.recording_md.visible = text, True
        return text

    def _on_links(self) -> None:
        try:
            n = check_int("body.links", self.h.links.value, lo=MIN_LINKS, hi=MAX_LINKS)
        except ConfigError as err:
            show_error(self.h.body_err, str(err))
            return
        if n != self.app.state.form.n_links:
            self.app.state.form = resize_form(self.app.state.form, n)
            self.app.sync_widgets()
        self.app.form_changed()

    def _on_equal(self) -> None:
        f = self.app.state.form
        if self.h.equal.value and not f.equal_lengths:
            f.total_length = float(sum(f.lengths))
        elif not self.h.equal.value and f.equal_lengths:
            f.lengths = f.body_lengths()
        f.equal_lengths = bool(self.h.equal.value)
        self.app.sync_widgets()
        self.app.form_changed()

    def _set_form(self, attr: str, value) -> None:
        setattr(self.app.state.form, attr, value)
        self.app.form_changed()

    def _on_length(self, i: int, value: float) -> None:
        f = self.app.state.form
        f.lengths[i] = value
        self.app.widgets.set(self.h.total, float(sum(f.lengths)))     # the total follows the links
        self.app.form_changed()

    def _on_param(self, name: str) -> None:
        f, row = self.app.state.form, self.h.params[name]
        was_free = f.params[name].free
        f.params[name] = ParamChoice(bool(row.free.value), str(row.bounds.value))
        if name.startswith("L") and f.params[name].free and not was_free:
            f.preview_lengths[name] = f.body_lengths()[kind_of(name)[1] - 1]
        self.app.gait.rebuild_sliders()
        self.app.form_changed()

    # ---- form -> widgets --------------------------------------------------------------------------------------
    def sync(self, f: FormState) -> None:
        """Write the form into the widgets (muted) and rebuild the per-link and per-parameter rows if needed."""
        h, w = self.h, self.app.widgets
        with w.mute():
            if f.source not in h.source.options:  # an optimum shipped since the page was built
                h.source.options = source_options()
            h.source.value = f.source
            h.links.value = f.n_links
            h.equal.value = f.equal_lengths
            h.total.value = float(sum(f.body_lengths()))
            h.total.disabled = not f.equal_lengths
            h.minor.value = float(f.minor_axis)
            h.gap.value = float(f.gap)
            h.derived.value = f.derived
            h.rows.value = f.rows
            h.objective.value = f.objective if f.objective in OBJECTIVES else OBJECTIVES[0]
            h.w_target.value = float(f.w_target)
            self._rebuild_lengths(f)
            self._rebuild_params(f)

    def _rebuild_lengths(self, f: FormState) -> None:
        h, w = self.h, self.app.widgets
        if len(h.lengths) != f.n_links:
            for handle in h.lengths:
                handle.remove()
            h.lengths = []
            with h.lengths_folder:
                for i in range(f.n_links):
                    hd = w.gui.add_number(f"2a_{i + 1}", float(f.lengths[i]), min=0.0, step=0.05)
                    hd.on_update(w.callback(lambda e, i=i, hd=hd: self._on_length(i, hd.value)))
                    h.lengths.append(hd)
        for handle, value in zip(h.lengths, f.body_lengths()):
            handle.value = float(value)
            handle.disabled = f.equal_lengths

    def _rebuild_params(self, f: FormState) -> None:
        h, w = self.h, self.app.widgets
        names = parameter_names(f.n_links)
        if list(h.params) != names:
            for row in h.params.values():
                row.remove()
            h.params = {}
            with h.params_folder:
                for name in names:
                    c = f.params.get(name, ParamChoice())
                    row = ParamHandles(w.gui.add_checkbox(f"{name} free", c.free),
                                       w.gui.add_text(f"{name} bounds", c.bounds, hint="lower, upper (numbers or "
                                                      "expressions such as -2*pi; blank = open)"),
                                       w.gui.add_markdown("", visible=False))
                    for handle in (row.free, row.bounds):
                        handle.on_update(w.callback(lambda e, name=name: self._on_param(name)))
                    h.params[name] = row
        for name, row in h.params.items():
            c = f.params.get(name, ParamChoice())
            row.free.value, row.bounds.value = c.free, c.bounds

    # ---- what the form is -------------------------------------------------------------------------------------
    def show(self, f: FormState, v: Validation, check: ConstraintCheck | None, checking: bool) -> None:
        """Every field's error, the description and the status line (which follows the feasibility check)."""
        h = self.h
        show_error(h.body_err, v.errors.get("body"))
        show_error(h.derived_err, v.errors.get("derived"))
        show_error(h.objective_err, v.errors.get("objective"))
        show_error(h.params_err, v.errors.get("params"))
        show_error(h.rows_err, v.errors.get("rows") or (check.error if check and check.slot == "rows" else None))
        for name, row in h.params.items():
            show_error(row.error, v.errors.get(f"param:{name}"))
        h.w_target.visible = f.objective == "speed"
        h.description.content = f"*{f.description}*" if f.description else ""
        h.status.content = status_markdown(v, None if checking else check)


def status_markdown(v: Validation, check: ConstraintCheck | None) -> str:
    """The study's status line: valid (and whether its feasible set is known to be non-empty) or what is wrong."""
    if not v.ok:
        where = ", ".join(sorted(v.errors)) or "the form"
        return f"**Study not valid** ✗ — see the messages at: {where}"
    s = v.study
    if check is not None and check.info is not None and check.info["empty"]:
        return f"**Study `{s.name}` has no feasible design** ✗ — its feasible set is empty (see Constraints)"
    what = (f"{len(s.names)} free parameters ({', '.join(s.names)}); objective {s.objective.kind}")
    if check is None or check.info is None:
        return f"**Study `{s.name}` is valid** — {what}; feasible set not checked yet"
    return f"**Study `{s.name}` is valid** ✓ — {what}"
