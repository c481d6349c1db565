"""The Taichi runtime of a process: initialised once, on the CPU, quietly.

`ti.init` prints "[Taichi] Starting on arch=..." on stdout unconditionally, which would corrupt machine-readable
output (`swimopt ... --json`); `init_taichi` swallows it. Importing taichi prints a header unless
ENABLE_TAICHI_HEADER_PRINT=False, which the command line sets before any import.

Taichi's compiler formats a source excerpt for every AST node of a kernel it instantiates (its error messages'
"File ..., line ...: <code> / ^^^^"), wrapping each line with `textwrap.TextWrapper(width=80)`: much of the Python
side of instantiating a kernel (docs/benchmarks.md, "What a worker redoes per evaluation"). `fast_source_excerpts`
gives Taichi a wrapper that returns the same lines without the regular-expression machinery when a line fits
(tests/lbm/test_runtime.py checks it against TextWrapper); `init_taichi` installs it.
"""
from __future__ import annotations

import contextlib
import io
import textwrap

import taichi as ti

_STATE: dict[str, int] = {}


class FittingLineWrapper(textwrap.TextWrapper):
    """`TextWrapper` with its default options whose `wrap` skips the chunking for a line of printable ASCII that
    fits in `width`: such a line wraps to itself without trailing spaces (nothing if it is blank)."""

    def wrap(self, text: str) -> list[str]:
        if (len(text) <= self.width and text.isascii() and text.isprintable() and self.drop_whitespace
                and not self.initial_indent):
            line = text.rstrip(" ")
            return [line] if line else []
        return super().wrap(text)


def fast_source_excerpts() -> None:
    """Have Taichi's compiler wrap its source excerpts with `FittingLineWrapper` (idempotent; nothing to do on a
    Taichi whose compiler does not use TextWrapper there)."""
    from taichi.lang.ast import ast_transformer_utils

    if getattr(ast_transformer_utils, "TextWrapper", None) is textwrap.TextWrapper:
        ast_transformer_utils.TextWrapper = FittingLineWrapper


def init_taichi(threads: int | None = None) -> int:
    """Initialise Taichi on the CPU with `threads` threads (default: all cores) unless done already; returns the
    thread count in use."""
    if "threads" in _STATE:
        return _STATE["threads"]
    fast_source_excerpts()
    kwargs = {"cpu_max_num_threads": threads} if threads else {}
    with contextlib.redirect_stdout(io.StringIO()):
        ti.init(arch=ti.cpu, log_level=ti.WARN, default_fp=ti.f32, **kwargs)
    _STATE["threads"] = int(ti.lang.impl.current_cfg().cpu_max_num_threads)
    return _STATE["threads"]
