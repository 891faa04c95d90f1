"""``--frames START:STOP:STEP`` (pipeline/data/importers/selection.py)."""

from __future__ import annotations

import pytest

from pipeline.data.importers.selection import FrameSelection, parse_frames
from pipeline.data.importers.source import ImportUsageError


@pytest.mark.parametrize(("text", "count", "expected"), [
    ("0:100:2", 10, range(0, 10, 2)),
    ("::3", 10, range(0, 10, 3)),
    ("4:", 10, range(4, 10)),
    (":4", 10, range(0, 4)),
    ("7", 10, range(7, 8)),
    ("2:5", 10, range(2, 5)),
    ("2:5:", 10, range(2, 5)),
    (" 1:3 ", 10, range(1, 3)),
])
def test_a_selection_is_a_python_slice_of_positions(text: str, count: int, expected: range) -> None:
    assert parse_frames(text).positions(count) == expected


def test_the_default_is_every_frame_and_prints_as_start_stop_step() -> None:
    assert FrameSelection().positions(3) == range(3)
    assert str(parse_frames("::3")) == "0::3" and str(parse_frames("2:9:4")) == "2:9:4"


@pytest.mark.parametrize(("text", "expected"), [
    ("a", "expected START:STOP:STEP"), ("1:2:3:4", "expected START:STOP:STEP"), ("-2:", "non-negative"),
    ("1.5:", "non-negative integers"), ("::0", "STEP must be at least 1"), ("", "expected START:STOP:STEP"),
])
def test_malformed_selections_are_usage_errors(text: str, expected: str) -> None:
    with pytest.raises(ImportUsageError, match=expected) as info:
        parse_frames(text)
    assert info.value.exit_code == 2 and str(info.value).startswith("--frames ")


def test_a_selection_of_no_frame_is_a_usage_error() -> None:
    with pytest.raises(ImportUsageError, match=r"--frames 10:20:1: selects no frame of the source's 10 \(positions 0 "
                                               r"to 9\)"):
        parse_frames("10:20").positions(10)
    with pytest.raises(ImportUsageError, match="the source has no frames"):
        FrameSelection().positions(0)
