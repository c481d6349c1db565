"""The process's Taichi runtime: the source-excerpt wrapper handed to Taichi's compiler returns exactly what
`textwrap.TextWrapper(width=80)` returns (the excerpts of compile errors stay as Taichi writes them)."""
import string
import textwrap

from hypothesis import given, settings
from hypothesis import strategies as st

from swimopt.solver.lbm.runtime import FittingLineWrapper, fast_source_excerpts

SOURCE_LIKE = st.text(alphabet=string.printable + "\xa0é\u2003", max_size=130)  # tabs, newlines, unicode spaces


@settings(max_examples=600, deadline=None)
@given(SOURCE_LIKE, st.sampled_from([80, 20]))
def test_the_fitting_line_wrapper_wraps_every_text_as_textwrap_does(text, width):
    assert FittingLineWrapper(width=width).wrap(text) == textwrap.TextWrapper(width=width).wrap(text)


@given(st.text(alphabet=" ^", max_size=100), st.text(alphabet=string.ascii_letters + " ()=+", max_size=100))
def test_the_lines_of_an_excerpt_and_their_caret_hints_wrap_as_textwrap_does(hint, code):
    for text in (code, hint, " " * 8 + code):
        assert FittingLineWrapper(width=80).wrap(text) == textwrap.TextWrapper(width=80).wrap(text)


def test_taichi_formats_its_excerpts_with_the_fitting_line_wrapper_once_installed():
    from taichi.lang.ast import ast_transformer_utils

    fast_source_excerpts()
    fast_source_excerpts()
    assert ast_transformer_utils.TextWrapper is FittingLineWrapper
