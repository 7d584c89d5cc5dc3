"""Model selection on held-out cases.

An optimiser that keeps improving its training objective can pass the point where the
tuned controller stops generalising: on a few dozen training cases the adaptation rates
keep rising until cases outside the training set lose the loop. Selection is the
remedy a tuning run applies after it has run, without looking at the validation cases:

1. the run's *improvement points* are its accepted points that lowered the training
   objective below everything before them (the start included);
2. at most ``keep`` of them are kept, spread evenly over the training values they reach
   (so a run that falls fast and then crawls keeps points of its fall), the first and the
   last always kept (:func:`thin_points`);
3. each is scored exactly on the selection cases, drawn with their own seed (neither
   training nor validation cases), and the lowest selection objective is the tuned
   point; among equals the earlier (:func:`select_on_held_out`).

The validation cases stay untouched by every choice, so the validation objective of the
selected point is still an unbiased estimate of how it flies.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def improvement_points(values: Sequence[float], accepted: Sequence[bool] | None = None) -> list:
    """Indices of the points that lowered the running best of ``values`` (finite ones,
    and accepted ones if ``accepted`` is given); the first finite point is one."""
    best, out = np.inf, []
    for i, v in enumerate(values):
        ok = accepted is None or bool(accepted[i])
        if ok and v is not None and np.isfinite(v) and v < best:
            best = float(v)
            out.append(i)
    return out


def thin_points(indices: Sequence[int], keep: int, values: Sequence[float] | None = None) -> list:
    """At most ``keep`` of ``indices``, the first and the last always kept.

    Without ``values``, spread evenly over the indices. With ``values`` (the training
    value at each of ``indices``, falling as improvement points do), half are spread over
    the values (over their logarithm when all are positive: the point nearest each of
    ``keep // 2`` levels evenly between the first value and the last) and the rest over the indices
    (of ``keep`` evenly spaced ones, the farthest from those kept, in turn). A run that
    falls fast and then crawls (a line search) keeps points of its fall, where the point
    that generalises often lies, and of its crawl."""
    if keep < 1:
        raise ValueError(f"keep = {keep}: must be >= 1")
    indices = list(indices)
    if len(indices) <= keep:
        return indices
    if keep == 1:
        return indices[-1:]
    if values is None:
        picks = np.unique(np.round(np.linspace(0, len(indices) - 1, keep)).astype(int))
        return [indices[i] for i in picks]
    v = np.asarray(values, dtype=float)
    if len(v) != len(indices):
        raise ValueError(f"values: {len(v)} given for {len(indices)} indices")
    if np.all(v > 0):
        v = np.log(v)
    picks = {0, len(v) - 1}
    levels = np.linspace(v[0], v[-1], keep // 2 + 2)[1:-1]  # between the first and last
    picks.update(int(np.argmin(np.abs(v - level))) for level in levels)
    # The rest spread over the run: of evenly spaced indices, the farthest from those kept.
    spread = set(np.round(np.linspace(0, len(v) - 1, keep)).astype(int).tolist()) - picks
    while spread and len(picks) < keep:
        far = max(sorted(spread), key=lambda i: min(abs(i - j) for j in picks))
        picks.add(far)
        spread.discard(far)
    return [indices[i] for i in sorted(picks)]


def select_on_held_out(history: Sequence[dict], score: Callable, keep: int = 12):
    """Choose the tuned point of an optimiser's ``history`` (entries with ``value``,
    ``accepted`` and ``z``, as :func:`~jaxfc.tuning.optimise` returns) by
    ``score(z) -> {"exact": J, "diverged": fraction}`` on held-out cases (module
    docstring). Returns ``(index into history, rows)``: one row per scored point, with
    ``index``, ``step``, ``train`` (the run's training value), ``selection`` and
    ``diverged``, and ``chosen`` on the selected one."""
    values = [h["value"] for h in history]
    better = improvement_points(values, [h["accepted"] for h in history])
    points = thin_points(better, keep, [values[i] for i in better])
    if not points:
        raise ValueError("no finite accepted point in the history to select from")
    rows = []
    for i in points:
        e = score(history[i]["z"])
        rows.append(
            {
                "index": i,
                "step": history[i].get("step", i),
                "train": float(values[i]),
                "selection": float(e["exact"]),
                "diverged": float(e["diverged"]),
            }
        )
    chosen = min(range(len(rows)), key=lambda r: (rows[r]["selection"], r))
    for r, row in enumerate(rows):
        row["chosen"] = r == chosen
    return rows[chosen]["index"], rows
