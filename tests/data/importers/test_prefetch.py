"""Reading ahead in a thread (pipeline/data/importers/prefetch.py): order, bounded look-ahead, errors, early stops."""

from __future__ import annotations

import threading
import time

import pytest

from pipeline.data.importers.prefetch import prefetched


def test_items_come_in_order() -> None:
    assert list(prefetched(range(50), depth=3)) == list(range(50))
    assert list(prefetched([])) == []


def test_the_reader_stays_at_most_depth_ahead() -> None:
    produced: list[int] = []

    def items():
        for i in range(100):
            produced.append(i)
            yield i

    consumed = 0
    for item in prefetched(items(), depth=2):
        time.sleep(0.002)
        consumed += 1
        assert len(produced) <= consumed + 3  # the queue's 2, one being put, and the one just taken
        assert item == consumed - 1


def test_an_error_while_reading_is_raised_where_it_happened() -> None:
    def items():
        yield 1
        yield 2
        raise OSError("unreadable")

    got = []
    with pytest.raises(OSError, match="unreadable"):
        for item in prefetched(items()):
            got.append(item)
    assert got == [1, 2]


def test_stopping_early_stops_the_thread() -> None:
    before = threading.active_count()

    def endless():
        i = 0
        while True:
            yield i
            i += 1

    iterator = prefetched(endless(), depth=2)
    assert next(iterator) == 0
    iterator.close()
    assert threading.active_count() == before
    with pytest.raises(ValueError, match="depth must be >= 1"):
        next(prefetched([1], depth=0))
