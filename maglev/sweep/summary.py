"""A sweep's summary: per controller, each metric's mean, median, 5 % and 95 % over the kept
runs, and the lost runs explained by the swept setting that separates them from the kept.

The separation of a setting is ``|2·AUC − 1|``, with AUC = P(x_lost > x_kept) + ½·P(x_lost = x_kept)
(the Mann–Whitney U statistic over n_lost·n_kept): 0 when the lost draws' values are spread like
the kept ones', 1 when every lost draw lies beyond every kept one.  The setting of the largest
separation explains the losses; its range over the lost and over the kept runs is reported.
Percentiles are NumPy's default (linear between order statistics).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from maglev.sim.status import RunStatus
from maglev.sweep.labels import unit_text

#: row entries that are the sweep's bookkeeping or the wall clock's, not a run's metrics
NOT_METRICS = frozenset({"index", "seed", "t_end_s", "wall_time_s", "realtime_factor"})


def _status(row: dict) -> RunStatus:
    return RunStatus(row.get("status", RunStatus.ERROR))


def row_ok(row: dict) -> bool:
    """A row whose run kept the ball and the controller answering."""
    return _status(row).ok


def lost_row(row: dict) -> bool:
    """A row whose run did not keep the ball (or its controller): neither ok nor a point that failed to run."""
    status = _status(row)
    return not status.ok and status is not RunStatus.ERROR


def group_of(row: dict) -> str:
    """The controller a row belongs to, by its label."""
    return row.get("controller_label") or row.get("controller") or "?"


def is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class MetricStats:
    """One metric over the kept runs (in the metric's own unit)."""

    runs: int
    mean: float
    median: float
    p5: float
    p95: float


@dataclass(frozen=True)
class LostBy:
    """How one swept setting's values over the lost runs compare with those over the kept."""

    key: str
    lost_min: float
    lost_max: float
    kept_min: float | None
    kept_max: float | None
    separation: float  # |2·AUC − 1|, in [0, 1]
    lost_higher: bool  # AUC > ½: the lost runs lie at the larger values


@dataclass(frozen=True)
class GroupSummary:
    """One controller's runs in the sweep."""

    controller: str
    runs: int
    kept: int
    lost: int
    failed: int
    metrics: dict[str, MetricStats]
    lost_by: list[LostBy] = field(default_factory=list)  # every swept setting, the best explanation first

    def as_json(self) -> dict:
        return asdict(self)


def metric_keys(rows: Sequence[dict], swept: Iterable[str]) -> list[str]:
    """The rows' numeric entries that are metrics (not the point's settings, not bookkeeping), in
    the order they first appear."""
    skip = NOT_METRICS | set(swept)
    out: dict[str, None] = {}
    for row in rows:
        for key, value in row.items():
            if key not in skip and is_number(value):
                out.setdefault(key)
    return list(out)


def _auc(lost: np.ndarray, kept: np.ndarray) -> float:
    """P(lost > kept) + ½ P(lost = kept), over every pair: the Mann–Whitney U statistic of
    ``lost`` over n_lost·n_kept, counted on the sorted kept values (no ``scipy.stats``: its
    import was a second of every sweep's summary)."""
    ordered = np.sort(kept)
    below = np.searchsorted(ordered, lost, side="left")
    tied = np.searchsorted(ordered, lost, side="right") - below
    return float((below.sum() + 0.5 * tied.sum()) / (lost.size * kept.size))


def lost_by(rows: Sequence[dict], swept: Iterable[str]) -> list[LostBy]:
    """Each numeric swept setting's range over the lost runs against the kept, best separation first."""
    out = []
    for key in swept:
        lost = np.array([r[key] for r in rows if lost_row(r) and is_number(r.get(key))])
        kept = np.array([r[key] for r in rows if _status(r).ok and is_number(r.get(key))])
        if not lost.size:
            continue
        auc = _auc(lost, kept) if kept.size else 0.5
        out.append(
            LostBy(
                key=key,
                lost_min=float(lost.min()),
                lost_max=float(lost.max()),
                kept_min=float(kept.min()) if kept.size else None,
                kept_max=float(kept.max()) if kept.size else None,
                separation=abs(2 * auc - 1),
                lost_higher=auc > 0.5,
            )
        )
    return sorted(out, key=lambda e: -e.separation)


def summarise(rows: Sequence[dict], swept: Sequence[str]) -> list[GroupSummary]:
    """A summary per controller (in the order of their labels) of a sweep's rows."""
    metrics = metric_keys(rows, swept)
    out = []
    for controller in sorted({group_of(r) for r in rows}):
        mine = [r for r in rows if group_of(r) == controller]
        kept = [r for r in mine if _status(r).ok]
        failed = sum(_status(r) is RunStatus.ERROR for r in mine)
        stats = {}
        for key in metrics:
            values = np.array([r[key] for r in kept if is_number(r.get(key))], dtype=float)
            if values.size:
                p5, median, p95 = np.percentile(values, [5, 50, 95])
                stats[key] = MetricStats(int(values.size), float(values.mean()), float(median), float(p5), float(p95))
        out.append(
            GroupSummary(
                controller=controller,
                runs=len(mine),
                kept=len(kept),
                lost=len(mine) - len(kept) - failed,
                failed=failed,
                metrics=stats,
                lost_by=lost_by(mine, swept),
            )
        )
    return out


def _number(value: float) -> str:
    return f"{value:.4g}"


def _range(low: float, high: float, unit: str) -> str:
    return f"{_number(low)}{unit}" if _number(low) == _number(high) else f"{_number(low)}–{_number(high)}{unit}"


def explain(summary: GroupSummary, controllers: Iterable[str] = ()) -> str:
    """One sentence on the lost runs: the setting that explains them, its range over the lost and the kept."""
    if not summary.lost:
        return f"{summary.controller}: no run lost"
    head = f"{summary.controller}: {summary.lost} of {summary.runs} runs lost"
    if not summary.lost_by:
        return head
    best, others = summary.lost_by[0], summary.lost_by[1:]
    unit = unit_text(best.key, controllers)
    text = f"{head}; {best.key} over the lost {_range(best.lost_min, best.lost_max, unit)}"
    if best.kept_min is None or best.kept_max is None:
        return text + " (none kept)"
    text += f", over the kept {_range(best.kept_min, best.kept_max, unit)}"
    side = "larger" if best.lost_higher else "smaller"
    text += f" (the lost at its {side} values, separation {best.separation:.2f} of 1"
    if others:
        text += "; " + ", ".join(f"{o.key} {o.separation:.2f}" for o in others)
    return text + ")"


def summary_markdown(title: str, summaries: Sequence[GroupSummary], controllers: Iterable[str] = ()) -> str:
    """The summary as a Markdown page: a table per controller, then the lost runs explained."""
    controllers = tuple(controllers)
    lines = [f"# {title}", ""]
    for s in summaries:
        lines += [
            f"## {s.controller}",
            "",
            f"{s.runs} runs: {s.kept} kept, {s.lost} lost the ball or failed their controller, {s.failed} failed.",
            "",
        ]
        if s.metrics:
            lines += ["| metric (kept runs) | runs | mean | median | 5 % | 95 % |", "|---|---:|---:|---:|---:|---:|"]
            for key, m in s.metrics.items():
                unit = unit_text(key, controllers)
                cells = [_number(v) + unit for v in (m.mean, m.median, m.p5, m.p95)]
                lines.append(f"| {key} | {m.runs} | " + " | ".join(cells) + " |")
            lines.append("")
        lines += [explain(s, controllers) + ".", ""]
    return "\n".join(lines)
