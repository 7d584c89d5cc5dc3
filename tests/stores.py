"""Helpers shared by the tests of study stores: a store's table as arrays, and the
bit-for-bit comparison of two of them."""

from __future__ import annotations

from jaxfc.studies import read_results


def table(folder) -> dict:
    """A study folder's results as ``{column: numpy array}``."""
    t = read_results(folder)
    return {c: t[c].to_numpy(zero_copy_only=False) for c in t.column_names}


def assert_same(a: dict, b: dict) -> None:
    """Two stores' tables are the same: float columns to the bit, the others by value."""
    assert a.keys() == b.keys()
    for k in a:
        if a[k].dtype.kind == "f":
            assert a[k].tobytes() == b[k].tobytes(), k
        else:
            assert list(a[k]) == list(b[k]), k
