"""A sweep's figure, the metric against what was swept, built on ``matplotlib.figure.Figure``
(no pyplot: nothing global, nothing left open).

- one numeric setting swept (a grid): a line of the metric against it per controller;
- two (a grid): the stability/performance map, a panel per controller, colour = the metric;
- a Monte-Carlo sweep, or a grid of more: a panel per swept setting, every run a dot of the
  metric against that setting (no setting is left out).

A run that lost the ball (or failed) is a ✕ on the axis where its setting lies: its metric is not
a performance.  Every axis is labelled with its unit (``labels.axis_label``); titles wrap to the
figure's width.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence

from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import blended_transform_factory

from maglev.figures import new_figure
from maglev.sweep.labels import axis_label
from maglev.sweep.summary import group_of, is_number, metric_keys, row_ok

#: the metric a sweep's figure shows, in order of preference (else the rows' first metric)
MAP_METRICS = ("tracking_rms_error_mm", "peak_deviation_mm", "max_abs_error_mm")
#: where the ✕ of a lost run sits, as a fraction of the axes' height
LOST_AT = 0.03
TITLE_POINTS = 11
#: a character of the title is about this fraction of its font size wide
CHARACTER_WIDTH = 0.6


def chosen_metric(rows: Sequence[dict], swept: Sequence[str]) -> str | None:
    found = metric_keys(rows, swept)
    return next((m for m in MAP_METRICS if m in found), found[0] if found else None)


def numeric_keys(rows: Sequence[dict], swept: Sequence[str]) -> list[str]:
    """The swept settings that are numbers in some row (not the controller, not a choice)."""
    return [k for k in swept if k != "controller" and any(is_number(r.get(k)) for r in rows)]


def _controllers(rows: Sequence[dict]) -> tuple[str, ...]:
    return tuple(sorted({str(r["controller"]) for r in rows if r.get("controller")}))


def _groups(rows: Sequence[dict], swept: Sequence[str]) -> dict[str, list[dict]]:
    """Rows by controller, and by the value of each swept setting that is not a number."""
    choices = [k for k in swept if k != "controller" and k not in numeric_keys(rows, swept)]
    out: dict[str, list[dict]] = {}
    for row in rows:
        name = ", ".join([group_of(row)] + [f"{k}={row.get(k)}" for k in choices])
        out.setdefault(name, []).append(row)
    return dict(sorted(out.items()))


def _title(fig: Figure, text: str) -> None:
    width_pt = fig.get_figwidth() * 72
    fig.suptitle(textwrap.fill(text, int(width_pt / (TITLE_POINTS * CHARACTER_WIDTH))), fontsize=TITLE_POINTS)


def _lost(ax, x: list[float], colour: str, row: int = 0) -> None:
    """✕ marks at the foot of ``ax`` for runs at ``x`` that lost the ball, a row per controller."""
    if x:
        at_foot = blended_transform_factory(ax.transData, ax.transAxes)
        height = LOST_AT * (1 + 1.5 * row)
        ax.scatter(x, [height] * len(x), marker="x", color=colour, s=60, transform=at_foot, zorder=3)


def _x_range(ax, rows: Sequence[dict], key: str) -> None:
    """The x axis over every run's value of ``key``, lost ones included (their ✕ is not data)."""
    xs = [r[key] for r in rows if is_number(r.get(key))]
    if xs and max(xs) > min(xs):
        pad = 0.05 * (max(xs) - min(xs))
        ax.set_xlim(min(xs) - pad, max(xs) + pad)


def _legend(ax, any_lost: bool) -> None:
    handles, _ = ax.get_legend_handles_labels()
    if any_lost:
        handles.append(Line2D([], [], marker="x", color="k", ls="", label="ball lost or run failed (at the foot)"))
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="best")


def _split(rows: list[dict], key: str, metric: str) -> tuple[list[tuple[float, float]], list[float]]:
    """((x, metric) of the kept runs sorted by x, x of the lost runs) for the rows that have ``key``."""
    kept = sorted((r[key], r[metric]) for r in rows if is_number(r.get(key)) and row_ok(r)
                  and is_number(r.get(metric)))  # fmt: skip
    lost = [r[key] for r in rows if is_number(r.get(key)) and (not row_ok(r) or not is_number(r.get(metric)))]
    return kept, lost


def line_figure(rows: Sequence[dict], key: str, swept: Sequence[str], title: str) -> Figure:
    """The metric against one swept setting: a line per controller, ✕ where the ball was lost.
    A controller the setting means nothing to (λ for PIV) is a dashed level line."""
    metric = chosen_metric(rows, swept)
    controllers = _controllers(rows)
    fig = new_figure(figsize=(8.0, 4.8), layout="constrained")
    ax = fig.subplots()
    any_lost = False
    for i, (group, mine) in enumerate(_groups(rows, swept).items()):
        colour = f"C{i}"
        if metric is None:
            continue
        kept, lost = _split(mine, key, metric)
        if kept:
            ax.plot([x for x, _ in kept], [y for _, y in kept], "o-", color=colour, label=group)
        _lost(ax, lost, colour, i)
        any_lost |= bool(lost)
        level = [r[metric] for r in mine if key not in r and row_ok(r) and is_number(r.get(metric))]
        if level and not kept:
            ax.axhline(level[0], color=colour, ls="--", label=f"{group} (no {key})")
    _x_range(ax, rows, key)
    ax.set_xlabel(axis_label(key, controllers))
    ax.set_ylabel(axis_label(metric, controllers) if metric else "no metric")
    ax.grid(True, alpha=0.3)
    _legend(ax, any_lost)
    _title(fig, title)
    return fig


def _at(rows: list[dict], key: str, has: bool) -> list[float]:
    """Each row's ``key``, or 0 for a controller that does not take it."""
    return [r[key] if has else 0.0 for r in rows]


def map_figure(rows: Sequence[dict], swept: Sequence[str], title: str) -> Figure:
    """The stability/performance map of a sweep of two numeric settings: one on each axis, a
    panel per controller, colour = the metric, ✕ where the ball was lost."""
    keys = numeric_keys(rows, swept)
    if len(keys) != 2:
        raise ValueError(f"map_figure: needs exactly two numeric swept settings, not {keys}")
    metric = chosen_metric(rows, swept)
    controllers = _controllers(rows)
    groups = _groups(rows, swept)
    fig = new_figure(figsize=(5.5 * len(groups) + 1.5, 4.8), layout="constrained")
    axes = fig.subplots(1, len(groups), squeeze=False)[0]
    values = [r[metric] for r in rows if metric and is_number(r.get(metric)) and row_ok(r)]
    vmin, vmax = (min(values), max(values)) if values else (0.0, 1.0)
    shown = None
    for ax, (group, mine) in zip(axes, groups.items()):
        # a setting this controller does not take (λ for PIV) is no axis of its panel: its runs sit at 0
        has = [any(is_number(r.get(k)) for r in mine) for k in keys]
        placed = [r for r in mine if all(is_number(r.get(k)) or not h for k, h in zip(keys, has))]

        good = [r for r in placed if row_ok(r) and metric and is_number(r.get(metric))]
        bad = [r for r in placed if r not in good]
        shown = ax.scatter(
            _at(good, keys[0], has[0]),
            _at(good, keys[1], has[1]),
            c=[r[metric] for r in good] if metric else None,
            cmap="viridis",
            vmin=vmin,
            vmax=vmax,
            s=120,
            marker="s",
            edgecolors="k",
        )
        ax.scatter(_at(bad, keys[0], has[0]), _at(bad, keys[1], has[1]), marker="x", color="r", s=90)
        ax.set_title(group, fontsize=10)
        for n, (set_label, ticks) in enumerate(((ax.set_xlabel, ax.set_xticks), (ax.set_ylabel, ax.set_yticks))):
            set_label(axis_label(keys[n], controllers) + ("" if has[n] else f" (not a setting of {group})"))
            if not has[n]:
                ticks([])
        ax.grid(True, alpha=0.3)
        ax.margins(0.12)
    if shown is not None and metric:
        fig.colorbar(shown, ax=list(axes), label=axis_label(metric, controllers) + " (squares: ball kept)")
    _title(fig, title + " — ✕: ball lost or run failed")
    return fig


def projection_figure(rows: Sequence[dict], keys: Sequence[str], swept: Sequence[str], title: str) -> Figure:
    """A panel per swept setting: every run's metric against that setting, a colour per
    controller, ✕ at the foot where the ball was lost."""
    metric = chosen_metric(rows, swept)
    controllers = _controllers(rows)
    columns = min(3, len(keys))
    lines = math.ceil(len(keys) / columns)
    fig = new_figure(figsize=(4.6 * columns + 0.6, 3.8 * lines + 0.6), layout="constrained")
    axes = fig.subplots(lines, columns, squeeze=False).ravel()
    groups = _groups(rows, swept)
    any_lost = False
    for n, (ax, key) in enumerate(zip(axes, keys)):
        for i, (group, mine) in enumerate(groups.items()):
            kept, lost = _split(mine, key, metric) if metric else ([], [r[key] for r in mine if is_number(r.get(key))])
            ax.scatter([x for x, _ in kept], [y for _, y in kept], s=14, color=f"C{i}", alpha=0.7,
                       label=group if n == 0 else None)  # fmt: skip
            _lost(ax, lost, f"C{i}", i)
            any_lost |= bool(lost)
        _x_range(ax, rows, key)
        ax.set_xlabel(axis_label(key, controllers))
        ax.set_ylabel(axis_label(metric, controllers) if metric else "no metric")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(keys) :]:
        ax.set_visible(False)
    _legend(axes[0], any_lost)
    _title(fig, title)
    return fig


def sweep_figure(rows: Sequence[dict], swept: Sequence[str], title: str, monte_carlo: bool = False) -> Figure:
    """The figure that shows this sweep (see the module's docstring)."""
    keys = numeric_keys(rows, swept)
    if not monte_carlo and len(keys) == 1:
        return line_figure(rows, keys[0], swept, title)
    if not monte_carlo and len(keys) == 2:
        return map_figure(rows, swept, title)
    if keys:
        return projection_figure(rows, keys, swept, title)
    return _choices_figure(rows, swept, title)


def _choices_figure(rows: Sequence[dict], swept: Sequence[str], title: str) -> Figure:
    """A sweep of choices only (controllers, a reference): the metric per choice."""
    metric = chosen_metric(rows, swept)
    controllers = _controllers(rows)
    fig = new_figure(figsize=(8.0, 4.8), layout="constrained")
    ax = fig.subplots()
    groups = _groups(rows, swept)
    for i, mine in enumerate(groups.values()):
        good = [r[metric] for r in mine if metric and row_ok(r) and is_number(r.get(metric))]
        ax.plot([i] * len(good), good, "o", color=f"C{i}")
        _lost(ax, [i] * (len(mine) - len(good)), "r")
    ax.set_xticks(range(len(groups)), list(groups), rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(axis_label(metric, controllers) if metric else "no metric")
    ax.grid(True, alpha=0.3)
    _title(fig, title + " — ✕: ball lost or run failed")
    return fig
