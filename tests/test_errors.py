"""``dearllava.errors.echo``: the one helper that caps user text echoed in error messages."""

from __future__ import annotations

import numpy as np

from dearllava.errors import ECHO_LIMIT, echo


def test_short_values_are_their_repr():
    assert echo("injured person") == "'injured person'"
    assert echo([1.0, float("nan")]) == "[1.0, nan]"
    assert echo(None) == "None"


def test_long_text_is_cut_on_one_line():
    query = "find the injured person\n" * 450  # ~10 KB, with newlines
    out = echo(query)
    assert out.startswith("'find the injured person\\n") and out.endswith(f"... ({len(query)} characters)")
    assert "\n" not in out and len(out) < ECHO_LIMIT + 60


def test_long_values_and_multiline_reprs_are_cut_on_one_line():
    out = echo(list(range(5000)))
    assert out.startswith("[0, 1, 2,") and "characters)" in out and len(out) < ECHO_LIMIT + 60
    assert "\n" not in echo(np.zeros((40, 40)))
    assert echo("x" * 10, limit=4) == "'xxxx'... (10 characters)"
