"""Helpers shared by the UI, job and study tests and by docs/screenshots/take.py: a free loopback port, polling, a
process's evaluation workers, a searched testA job, and Debian's headless Chromium (`swimopt.app.browser`)."""
from __future__ import annotations

import io
import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from swimopt.app.browser import CHROMEDRIVER, CHROMIUM, HAVE_BROWSER, chromium  # noqa: F401


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def searched_testA(job_dir: Path, updates: int = 12):
    """testA's efficiency study searched on the surrogate for `updates` updates in `job_dir` (its case shortened to 2
    periods, so that a verification's fluid runs take seconds); the study."""
    from dataclasses import replace

    from swimopt.optim.jobs import JobSpec, run_job
    from swimopt.optim.study import load_preset

    study = load_preset("testA").with_objective("efficiency")
    study = replace(study, case=replace(study.case, cycles=2))
    run_job(JobSpec(study=study, strategy="target", target_grid="surrogate", target_updates=updates,
                    target_patience=30), job_dir)
    return study


def pool_workers(pid: int) -> list[int]:
    """The evaluation workers (spawned multiprocessing children) of process `pid` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"spawn_main" in cmdline:
            out.append(int(stat.parent.name))
    return out


def wait_until(predicate, timeout: float = 10.0, step: float = 0.05) -> bool:
    """Poll `predicate` until it is true or `timeout` seconds pass; its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


class SavingGrpcServer:
    """Rerun's own gRPC server on loopback, saving every message it receives into `path`: a stand-in for the
    viewer's server whose received recording a test can read back (`rerun --serve-grpc --save`)."""

    def __init__(self, path):
        from swimopt.app.recording import _rerun_binary

        self.path, self.port = path, free_port()
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"
        self.grpc_url = self.url  # as `app.recording.RerunViewer` names it
        self._cmd = [_rerun_binary(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(self.port),
                     "--save", str(path)]

    def __enter__(self) -> "SavingGrpcServer":
        import subprocess

        self.proc = subprocess.Popen(self._cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        from swimopt.app.recording import _listening

        assert wait_until(lambda: _listening("127.0.0.1", self.port), timeout=30), "rerun's gRPC server did not start"
        return self

    def received(self, at_least: int = 1, timeout: float = 60.0) -> list:
        """The chunks of the recording received, once the saved file holds at least `at_least` of them (the server
        writes what it receives as it arrives, after the sender's flush has returned); stops the server. The ids of
        the recordings received are then `recording_ids`."""
        import warnings

        from rerun.chunk import RrdReader

        def chunks() -> list:
            with warnings.catch_warnings():  # what the server saves has no footer: read as a stream, as Rerun says
                warnings.filterwarnings("ignore", message="RRD file has no footer")
                try:
                    reader = RrdReader(str(self.path))
                    self.recording_ids = [entry.recording_id for entry in reader.recordings()]
                    return list(reader.stream().collect().stream())
                except Exception:  # not yet created, or its last message still being written
                    return []

        wait_until(lambda: len(chunks()) >= at_least, timeout, step=0.25)
        self.__exit__()
        return chunks()

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)


# ---- finding viser's controls on the page ------------------------------------------------------------------------
def page_text(driver) -> str:
    return driver.execute_script("return document.body ? document.body.innerText : ''") or ""


def wait_text(driver, text: str, timeout: float = 30.0) -> bool:
    return wait_until(lambda: text in page_text(driver), timeout, step=0.25)


def _find(driver, script: str, what: str, timeout: float):
    """The first non-null result of a JavaScript lookup within `timeout` seconds (one round trip per try)."""
    found = [None]
    wait_until(lambda: found.__setitem__(0, driver.execute_script(script)) or found[0] is not None, timeout, 0.25)
    assert found[0] is not None, f"no {what} on the page; it shows: {page_text(driver)[-600:]!r}"
    return found[0]


def tab(driver, label: str, timeout: float = 30.0):
    return _find(driver, "return [...document.querySelectorAll('[role=tab]')].find(t => t.innerText.trim() === "
                 f"{json.dumps(label)}) || null;", f"tab {label!r}", timeout)


def button(driver, label: str, timeout: float = 30.0):
    """The displayed button with this label."""
    return _find(driver, "return [...document.querySelectorAll('button')].find(b => b.offsetParent !== null "
                 f"&& b.innerText.trim() === {json.dumps(label)}) || null;", f"button {label!r}", timeout)


def folder(driver, label: str, timeout: float = 30.0):
    """The clickable title of a viser folder (a click opens or closes it)."""
    return _find(driver, "return [...document.querySelectorAll('.mantine-Paper-root')].find(e => e.style.cursor "
                 f"=== 'pointer' && e.offsetParent !== null && e.textContent.trim() === {json.dumps(label)}) || null;",
                 f"folder {label!r}", timeout)


def field(driver, label: str, timeout: float = 30.0):
    """The input (or textarea) of the displayed viser control labelled `label`."""
    return _find(driver, "const l = [...document.querySelectorAll('label')].find(l => l.offsetParent !== null "
                 f"&& l.innerText.trim() === {json.dumps(label)}); if (!l) return null; "
                 "return document.getElementById(l.htmlFor) "
                 "|| l.closest('.mantine-Flex-root').querySelector('input, textarea');", f"field {label!r}", timeout)


def click(driver, element) -> None:
    """A real mouse click at the element's centre (scrolled into view)."""
    from selenium.webdriver.common.action_chains import ActionChains

    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", element)
    ActionChains(driver).move_to_element(element).click().perform()


def type_over(driver, element, text: str) -> None:
    """Select a field's content and put `text` in its place in one input event, as a paste does (typing key by key
    would send the server one update per key)."""
    from selenium.webdriver.common.keys import Keys

    click(driver, element)
    element.send_keys(Keys.CONTROL, "a")
    driver.execute_cdp_cmd("Input.insertText", {"text": text})
    if element.tag_name != "textarea":
        element.send_keys(Keys.TAB)          # viser's number fields commit on blur


def choose(driver, label: str, option: str) -> None:
    """Pick `option` in the dropdown labelled `label` (a Mantine select: open it, click the option)."""
    click(driver, field(driver, label))
    click(driver, _find(driver, "return [...document.querySelectorAll('[role=option]')].find(o => o.offsetParent "
                        f"!== null && o.innerText.trim() === {json.dumps(option)}) || null;", f"option {option!r}", 10))


# ---- recordings ------------------------------------------------------------------------------------------------
def jpeg_size(blob) -> tuple[int, int]:
    from PIL import Image

    return Image.open(io.BytesIO(bytes(blob))).size          # (width, height) in pixels


def assert_flow_lines_up(rrd, prefix: str, frames: list[dict] | None = None) -> int:
    """Every frame of `prefix`: the vorticity and pressure images cover the finest level's box of that frame (their
    transform maps pixel (0, 0) to the box's corner and the image's size to the box's size), with square pixels, and
    the body's outline (world coordinates) lies inside that box. Returns the number of frames checked."""
    from swimopt.app.recording import entity_rows

    outline = entity_rows(rrd, f"{prefix}flow/world/body/outline")
    assert outline, f"no {prefix} frames in the recording"
    for field in ("vorticity", "pressure"):
        images = entity_rows(rrd, f"{prefix}flow/world/{field}")
        assert set(images) == set(outline)
        for k, row in images.items():
            (x0, y0, _), (dx, dy, _) = row["Transform3D:translation"][0], row["Transform3D:scale"][0]
            width, height = jpeg_size(row["EncodedImage:blob"][0])
            assert dx == pytest.approx(dy, rel=1e-6)                       # square pixels: the level's own cells
            pts = np.concatenate([np.asarray(s) for s in outline[k]["LineStrips2D:strips"]])
            assert (pts[:, 0] > x0).all() and (pts[:, 0] < x0 + width * dx).all()
            assert (pts[:, 1] > y0).all() and (pts[:, 1] < y0 + height * dy).all()
            if frames is not None:                                         # the box is that frame's level box
                box = frames[k]["box"]
                assert (x0, y0) == pytest.approx((box["x"][0], box["y"][0]), abs=1e-5)
                assert (x0 + width * dx, y0 + height * dy) == pytest.approx((box["x"][1], box["y"][1]), abs=1e-5)
    return len(outline)


