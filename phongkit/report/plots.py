"""The report's plots as SVG text, written directly (no plotting library).

matplotlib took 0.25-0.6 s per figure here, most of it laying out tick labels through
FreeType (twice with ``tight_layout``): over half of a report page's time, and a
sweep's for every point. The plots are a handful of primitives (horizontal bars,
histogram outlines, lines with markers, vertical rules, labels), so they are written
as SVG elements, in about a millisecond each. The browser draws the text (sans-serif);
the layout sizes margins from an estimate of each label's width (:data:`CHAR_WIDTH`).

A :class:`Figure` is one row of :class:`Axes` panels. An Axes collects what to draw in
data coordinates (``barh``, ``stairs``, ``plot``, ``axvline``, ``annotate``) with its
labels, limits and scales; :meth:`Figure.svg` lays the panels out and writes the SVG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

import numpy as np

#: Text sizes (SVG user units, which the page scales with the picture).
FONT = 10.0
SMALL = 8.0
#: The estimated advance of one character of sans-serif text, in em (Liberation Sans and
#: DejaVu Sans, the usual ones, average 0.5-0.55 over labels like these).
CHAR_WIDTH = 0.55
TICK = 3.5
PAD = 3.5
#: Ticks of an automatic axis are at least this far apart (x) and (y).
X_TICK_SPACING, Y_TICK_SPACING = 55.0, 28.0
#: Data margins of an automatic axis range, as a share of the data's span (matplotlib's).
MARGIN = 0.05
DASHES = {"-": None, "--": "5.5,2.4", ":": "1.5,2.5"}
INK = "#000000"


def text_width(text: str, size: float = FONT) -> float:
    """The estimated width of ``text`` at ``size``."""
    return CHAR_WIDTH * size * len(text)


# ---------------------------------------------------------------------- ticks

def nice_ticks(low: float, high: float, most: int) -> list[float]:
    """At most ``most`` round values (steps 1, 2, 2.5 or 5 x 10^k) within [low, high]."""
    if not (math.isfinite(low) and math.isfinite(high)) or high <= low:
        return [low] if math.isfinite(low) else []
    for count in range(max(most, 2), 1, -1):
        raw = (high - low) / count
        power = 10.0 ** math.floor(math.log10(raw))
        step = next(m * power for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * power >= raw)
        first = math.ceil(low / step - 1e-9)
        ticks = [k * step for k in range(first, int(math.floor(high / step + 1e-9)) + 1)]
        if 2 <= len(ticks) <= most:
            return [0.0 if abs(t) < step * 1e-9 else t for t in ticks]
    return [low, high]


def log_ticks(low: float, high: float, most: int) -> list[float]:
    """The powers of ten within [low, high]; with 1, 2 and 5 times them where fewer
    than two powers fall inside; round values as on a linear axis where fewer than two
    of those do (a range narrower than a factor of 2.5)."""
    first, last = math.floor(math.log10(low)), math.ceil(math.log10(high))
    decades = [10.0 ** e for e in range(first, last + 1) if low <= 10.0 ** e <= high]
    if len(decades) >= 2:
        return decades
    steps = [m * 10.0 ** e for e in range(first, last + 1) for m in (1.0, 2.0, 5.0)
             if low <= m * 10.0 ** e <= high]
    return steps if len(steps) >= 2 else nice_ticks(low, high, most)


_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075"
                                            "\u2076\u2077\u2078\u2079")


def tick_label(value: float, step: float | None = None, *, log: bool = False) -> str:
    """A tick's text: as many decimals as the step needs; a log axis's powers of ten
    beyond 1000 as 10 with a superscript; a minus sign, not a hyphen."""
    if value == 0:
        return "0"
    if log:
        exponent = math.log10(abs(value))
        if abs(exponent - round(exponent)) < 1e-9 and not -2 <= round(exponent) <= 3:
            return "10" + str(round(exponent)).translate(_SUPERSCRIPT)
        return f"{value:g}".replace("-", "\u2212")
    if step and not 1e-4 <= step < 1e6:  # 1e-09, not 0.000000001
        return f"{value:.3g}".replace("-", "\u2212")
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step else 0
    if step and abs(step * 10 ** decimals - round(step * 10 ** decimals)) > 1e-6:
        decimals += 1  # a step of 2.5 x 10^k
    return f"{value:.{decimals}f}".replace("-", "\u2212")


# ---------------------------------------------------------------------- scales

@dataclass
class Scale:
    """Data -> figure coordinates along one axis: [low, high] onto [start, end]."""

    low: float
    high: float
    log: bool = False
    start: float = 0.0
    end: float = 1.0

    def __call__(self, value: float) -> float:
        low, high, v = self.low, self.high, value
        if self.log:
            low, high, v = math.log10(low), math.log10(high), math.log10(max(value, self.low))
        return self.start + (v - low) / (high - low) * (self.end - self.start)

    def ticks(self, length: float, spacing: float = X_TICK_SPACING) -> list[tuple[float, str]]:
        """(value, label) of the ticks of an axis ``length`` units long, about
        ``spacing`` apart at the most."""
        most = max(3, int(length / spacing))
        if self.log:
            return [(t, tick_label(t, log=True)) for t in log_ticks(self.low, self.high, most)]
        values = nice_ticks(self.low, self.high, most)
        step = values[1] - values[0] if len(values) > 1 else None
        return [(t, tick_label(t, step)) for t in values]


def data_range(values: Sequence[float], *, log: bool = False,
               margin: float = MARGIN) -> tuple[float, float]:
    """The automatic axis range of ``values``: their extent and ``margin`` of it either
    side (in log space on a log axis; non-positive values are not on a log axis)."""
    finite = [v for v in values if math.isfinite(v) and (v > 0 or not log)]
    if not finite:
        return (1.0, 10.0) if log else (0.0, 1.0)
    low, high = min(finite), max(finite)
    if log:
        low, high = math.log10(low), math.log10(high)
    span = high - low
    if span == 0:
        span = abs(low) * 2 * margin or 1.0
        low, high = low - span / 2, high + span / 2
    else:
        low, high = low - margin * span, high + margin * span
    return (10.0 ** low, 10.0 ** high) if log else (low, high)


# ---------------------------------------------------------------------- marks

@dataclass(frozen=True)
class LegendEntry:
    """One legend line: a filled ``patch`` or a ``line`` (with its dash)."""

    label: str
    colour: str
    kind: str = "patch"
    dash: str = "-"


@dataclass(frozen=True)
class Bar:
    """A horizontal bar from 0 to ``value``, ``height`` thick, centred on ``y``."""

    y: float
    value: float
    height: float
    colour: str

    def xs(self) -> list[float]:
        return [0.0, self.value]

    def ys(self) -> list[float]:
        return [self.y - self.height / 2, self.y + self.height / 2]

    def svg(self, sx: Scale, sy: Scale) -> list[str]:
        left, right = sorted((sx(0.0), sx(self.value)))
        top, bottom = sorted((sy(self.y - self.height / 2), sy(self.y + self.height / 2)))
        return [f'<rect x="{left:.2f}" y="{top:.2f}" width="{right - left:.2f}" '
                f'height="{bottom - top:.2f}" fill="{self.colour}"/>']


@dataclass(frozen=True)
class Stairs:
    """A histogram: one filled outline over the bins ``edges`` with ``counts``, down to
    ``baseline`` (a log axis cannot reach 0)."""

    counts: np.ndarray
    edges: np.ndarray
    colour: str
    baseline: float = 0.0

    def xs(self) -> list[float]:
        return [float(self.edges[0]), float(self.edges[-1])]

    def ys(self) -> list[float]:
        return [float(self.counts.max()) if self.counts.size else 1.0, self.baseline]

    def svg(self, sx: Scale, sy: Scale) -> list[str]:
        base = sy(self.baseline)
        points = [(sx(self.edges[0]), base)]
        for i, count in enumerate(self.counts):
            level = sy(max(float(count), self.baseline))
            points += [(sx(self.edges[i]), level), (sx(self.edges[i + 1]), level)]
        points.append((sx(self.edges[-1]), base))
        return [f'<path d="{_path(points)} Z" fill="{self.colour}"/>']


@dataclass(frozen=True)
class Line:
    """A line through the points, broken where it cannot be shown (NaN, or <= 0 on a log
    axis), with round markers of radius ``marker``."""

    x: list[float]
    y: list[float]
    colour: str
    dash: str = "-"
    marker: float = 0.0

    def xs(self) -> list[float]:
        return self.x

    def ys(self) -> list[float]:
        return self.y

    def svg(self, sx: Scale, sy: Scale) -> list[str]:
        elements = []
        for run in _runs(self.x, self.y, sy.log):
            points = [(sx(x), sy(y)) for x, y in run]
            elements.append(f'<path d="{_path(points)}" fill="none" stroke="{self.colour}" '
                            f'stroke-width="1.5"{_dash(self.dash)}/>')
            if self.marker:
                elements += [f'<circle cx="{px:.2f}" cy="{py:.2f}" r="{self.marker}" '
                             f'fill="{self.colour}"/>' for px, py in points]
        return elements


@dataclass(frozen=True)
class Rule:
    """A vertical line across the panel at ``x``."""

    x: float
    colour: str = INK
    width: float = 0.8
    dash: str = "-"

    def xs(self) -> list[float]:
        return [self.x]

    def ys(self) -> list[float]:
        return []

    def svg(self, sx: Scale, sy: Scale) -> list[str]:
        top, bottom = sorted((sy.start, sy.end))
        return [f'<line x1="{sx(self.x):.2f}" y1="{top:.2f}" x2="{sx(self.x):.2f}" '
                f'y2="{bottom:.2f}" stroke="{self.colour}" stroke-width="{self.width}"'
                f'{_dash(self.dash)}/>']


@dataclass(frozen=True)
class Note:
    """``text`` left-aligned ``dx`` units right of the data point (x, y), centred on it
    (a bar's value); drawn over the panel, not clipped to it."""

    text: str
    x: float
    y: float
    dx: float = 3.0
    size: float = SMALL


# ---------------------------------------------------------------------- the panel

@dataclass
class Axes:
    """One panel: its marks in data coordinates, its labels, limits and scales.

    ``yticks``/``xticks`` give (position, label) pairs for a categorical axis;
    ``invert_y`` puts the first position at the top; ``legend`` is ``upper left`` or
    ``upper right`` (inside the panel) or ``above`` (over it), with ``legend_entries``
    instead of the labelled marks' if given.
    """

    xlabel: str = ""
    ylabel: str = ""
    title: str = ""
    xlim: tuple[float | None, float | None] | None = None
    ylim: tuple[float | None, float | None] | None = None
    xlog: bool = False
    ylog: bool = False
    xticks: list[tuple[float, str]] | None = None
    yticks: list[tuple[float, str]] | None = None
    xtick_rotation: float = 0.0
    xtick_size: float = FONT
    invert_y: bool = False
    ytick_labels: bool = True
    legend: str | None = None
    legend_size: float = FONT
    legend_entries: list[LegendEntry] | None = None
    marks: list[Bar | Stairs | Line | Rule] = field(default_factory=list)
    notes: list[Note] = field(default_factory=list)
    keys: list[LegendEntry] = field(default_factory=list)

    # ---------------- marks ----------------

    def barh(self, positions: Sequence[float], values: Sequence[float], *,
             height: float = 0.8, colour: str | Sequence[str] = "#2b6cb0",
             label: str | None = None) -> None:
        """Horizontal bars from 0 to each value, centred on each position."""
        colours = [colour] * len(values) if isinstance(colour, str) else list(colour)
        self.marks += [Bar(float(y), float(v), height, c)
                       for y, v, c in zip(positions, values, colours)]
        if label:
            self.keys.append(LegendEntry(label, colours[0]))

    def stairs(self, counts: np.ndarray, edges: np.ndarray, *, colour: str,
               baseline: float = 0.0) -> None:
        """A histogram (:class:`Stairs`)."""
        self.marks.append(Stairs(np.asarray(counts, float), np.asarray(edges, float), colour,
                                 baseline))

    def plot(self, x: Sequence[float], y: Sequence[float], *, colour: str, dash: str = "-",
             marker: float = 0.0, label: str | None = None) -> None:
        """A line through the points (:class:`Line`)."""
        self.marks.append(Line([float(v) for v in x], [float(v) for v in y], colour, dash,
                               marker))
        if label:
            self.keys.append(LegendEntry(label, colour, "line", dash))

    def axvline(self, x: float, *, colour: str = INK, width: float = 0.8, dash: str = "-",
                label: str | None = None) -> None:
        """A vertical rule across the panel at ``x``."""
        self.marks.append(Rule(float(x), colour, width, dash))
        if label:
            self.keys.append(LegendEntry(label, colour, "line", dash))

    def annotate(self, text: str, x: float, y: float, *, dx: float = 3.0,
                 size: float = SMALL) -> None:
        """A label at a data point (:class:`Note`)."""
        self.notes.append(Note(text, float(x), float(y), dx, size))

    # ---------------- what the layout needs ----------------

    def entries(self) -> list[LegendEntry]:
        return self.legend_entries or self.keys

    def x_range(self) -> tuple[float, float]:
        xs = [x for mark in self.marks for x in mark.xs()] + [p for p, _ in self.xticks or []]
        return _limits(data_range(xs, log=self.xlog), self.xlim)

    def y_range(self) -> tuple[float, float]:
        """low < high; ``invert_y`` says which is at the top."""
        ys = [y for mark in self.marks for y in mark.ys()]
        return _limits(data_range(ys, log=self.ylog), self.ylim)


def _limits(auto: tuple[float, float], given: tuple | None) -> tuple[float, float]:
    """The automatic range with the ends ``given`` (None: automatic) replaced."""
    if given is None:
        return auto
    return (auto[0] if given[0] is None else given[0], auto[1] if given[1] is None else given[1])


# ---------------------------------------------------------------------- the figure

class Figure:
    """A row of panels, ``width`` x ``height`` units, written as SVG by :meth:`svg`.

    ``sharey``: the panels after the first share its y axis and show no y tick labels.
    ``legend_entries``: a legend over all the panels.
    """

    def __init__(self, width: float, height: float, panels: int = 1, *,
                 sharey: bool = False, gap: float = 24.0) -> None:
        self.width, self.height, self.sharey, self.gap = width, height, sharey, gap
        self.axes = [Axes() for _ in range(panels)]
        self.legend_entries: list[LegendEntry] = []
        self.legend_size = SMALL

    def svg(self) -> str:
        """The figure as an SVG document."""
        if self.sharey:
            first = self.axes[0]
            for ax in self.axes[1:]:
                ax.ylim, ax.yticks, ax.invert_y = first.y_range(), first.yticks, first.invert_y
                ax.ytick_labels = False
        out = _Writer(self.width, self.height)
        top = 6.0 + (self.legend_size + 10.0 if self.legend_entries else 0.0)
        if self.legend_entries:
            _legend_row(out, self.legend_entries, self.width / 2, 6.0, self.legend_size,
                        centred=True)
        lefts = [_left_margin(ax) for ax in self.axes]
        rights = [6.0] * len(self.axes)
        for _ in range(3):  # widen the right margins until the value labels fit
            frames = self._frames(lefts, rights)
            rights = [max(right, 6.0 + _label_overflow(ax, x0, x1))
                      for ax, right, (x0, x1) in zip(self.axes, rights, frames)]
        for ax, (x0, x1) in zip(self.axes, self._frames(lefts, rights)):
            _draw_axes(out, ax, x0, x1, top, self.height)
        return out.finish()

    def _frames(self, lefts: Sequence[float], rights: Sequence[float]
                ) -> list[tuple[float, float]]:
        """Each panel's left and right edge, all as wide as each other."""
        inner = (self.width - sum(lefts) - sum(rights) - self.gap * (len(self.axes) - 1))
        inner /= len(self.axes)
        frames, x = [], 0.0
        for left, right in zip(lefts, rights):
            frames.append((x + left, x + left + inner))
            x += left + inner + right + self.gap
        return frames


def _label_overflow(ax: Axes, x0: float, x1: float) -> float:
    """How far the panel's value labels (``annotate``) and its last x tick label (centred
    on its tick) reach right of it."""
    sx = Scale(*ax.x_range(), ax.xlog, x0, x1)
    reach = [sx(n.x) + n.dx + text_width(n.text, n.size) for n in ax.notes]
    ticks = ax.xticks if ax.xticks is not None else sx.ticks(x1 - x0)
    if ticks and not ax.xtick_rotation:
        value, label = max(ticks)
        reach.append(sx(value) + text_width(label, ax.xtick_size) / 2)
    return max([r - x1 for r in reach] + [0.0])


def _left_margin(ax: Axes) -> float:
    """Room for the y label and the y tick labels left of a panel."""
    label = FONT + 6.0 if ax.ylabel else 0.0
    if not ax.ytick_labels:
        return 4.0 + label
    ticks = ax.yticks if ax.yticks is not None else Scale(*ax.y_range(), ax.ylog).ticks(
        150.0, Y_TICK_SPACING)
    widest = max((text_width(t) for _, t in ticks), default=0.0)
    left = 4.0 + label + widest + TICK + PAD
    if ax.xtick_rotation and ax.xticks:  # the first x label, rotated, reaches left of it
        reach = text_width(ax.xticks[0][1], ax.xtick_size) * math.cos(
            math.radians(ax.xtick_rotation))
        left = max(left, reach + 4.0)
    return left


def _bottom_margin(ax: Axes) -> float:
    labels = [t for _, t in ax.xticks or []]
    rotated = math.radians(ax.xtick_rotation)
    widest = max((text_width(t, ax.xtick_size) for t in labels), default=0.0)
    ticks = ax.xtick_size + (widest * math.sin(rotated) if rotated else 0.0)
    return TICK + PAD + ticks + (4.0 + FONT if ax.xlabel else 0.0) + 6.0


def _draw_axes(out: _Writer, ax: Axes, x0: float, x1: float, top: float,
               height: float) -> None:
    """One panel between x0 and x1, from ``top`` to the figure's bottom less its
    margin."""
    y0 = top + (9.5 + 8.0 if ax.title else 0.0)
    if ax.legend == "above" and ax.entries():
        y0 += ax.legend_size + 8.0
    y1 = height - _bottom_margin(ax)
    sx = Scale(*ax.x_range(), ax.xlog, x0, x1)
    low, high = ax.y_range()
    sy = Scale(low, high, ax.ylog, *((y0, y1) if ax.invert_y else (y1, y0)))

    # ---------------- marks, clipped to the panel; then the value labels ----------------
    marks = "".join(element for mark in ax.marks for element in mark.svg(sx, sy))
    out.add(f'<g clip-path="url(#{out.clip(x0, y0, x1, y1)})">{marks}</g>')
    for note in ax.notes:
        out.text(sx(note.x) + note.dx, sy(note.y), note.text, size=note.size,
                 baseline="central")

    # ---------------- spines, ticks, labels, title, legend ----------------
    out.add(f'<path d="M{x0:.2f},{y0:.2f} V{y1:.2f} H{x1:.2f}" fill="none" '
            f'stroke="{INK}" stroke-width="0.8"/>')
    xticks = ax.xticks if ax.xticks is not None else sx.ticks(x1 - x0)
    for value, label in xticks:
        px = sx(value)
        out.add(f'<line x1="{px:.2f}" y1="{y1:.2f}" x2="{px:.2f}" y2="{y1 + TICK:.2f}" '
                f'stroke="{INK}" stroke-width="0.8"/>')
        if ax.xtick_rotation:
            out.text(px, y1 + TICK + PAD, label, size=ax.xtick_size, anchor="end",
                     baseline="hanging", rotate=-ax.xtick_rotation)
        else:
            out.text(px, y1 + TICK + PAD, label, size=ax.xtick_size, anchor="middle",
                     baseline="hanging")
    yticks = ax.yticks if ax.yticks is not None else sy.ticks(abs(y1 - y0), Y_TICK_SPACING)
    for value, label in yticks:
        py = sy(value)
        out.add(f'<line x1="{x0 - TICK:.2f}" y1="{py:.2f}" x2="{x0:.2f}" y2="{py:.2f}" '
                f'stroke="{INK}" stroke-width="0.8"/>')
        if ax.ytick_labels:
            out.text(x0 - TICK - PAD, py, label, anchor="end", baseline="central")
    if ax.xlabel:
        out.text((x0 + x1) / 2, height - 6.0, ax.xlabel, anchor="middle")
    if ax.ylabel:
        out.text(x0 - _left_margin(ax) + 4.0 + FONT / 2, (y0 + y1) / 2, ax.ylabel,
                 anchor="middle", baseline="central", rotate=-90)
    if ax.title:
        out.text((x0 + x1) / 2, top + 9.5, ax.title, size=9.5, anchor="middle")
    entries = ax.entries()
    if ax.legend == "above" and entries:
        _legend_row(out, entries, x0, y0 - ax.legend_size - 6.0, ax.legend_size)
    elif ax.legend and entries:
        _legend_column(out, entries, x0, x1, y0, ax.legend, ax.legend_size)


def _runs(xs: Sequence[float], ys: Sequence[float], log: bool) -> list[list[tuple]]:
    """The stretches of a line between points it cannot show (NaN, or <= 0 on a log
    axis)."""
    runs: list[list[tuple]] = [[]]
    for x, y in zip(xs, ys):
        if math.isfinite(x) and math.isfinite(y) and (y > 0 or not log):
            runs[-1].append((x, y))
        elif runs[-1]:
            runs.append([])
    return [run for run in runs if run]


def _swatch(out: _Writer, entry: LegendEntry, x: float, y: float, size: float) -> None:
    """A legend's key, 2 em wide, centred vertically on y."""
    if entry.kind == "patch":
        out.add(f'<rect x="{x:.2f}" y="{y - size * 0.35:.2f}" width="{2 * size:.2f}" '
                f'height="{size * 0.7:.2f}" fill="{entry.colour}"/>')
    else:
        out.add(f'<line x1="{x:.2f}" y1="{y:.2f}" x2="{x + 2 * size:.2f}" y2="{y:.2f}" '
                f'stroke="{entry.colour}" stroke-width="1.5"{_dash(entry.dash)}/>')


def _legend_column(out: _Writer, entries: Sequence[LegendEntry], x0: float, x1: float,
                   y0: float, where: str, size: float) -> None:
    widest = max(text_width(e.label, size) for e in entries)
    x = x0 + 8.0 if where == "upper left" else x1 - 8.0 - widest - 2.8 * size
    for i, entry in enumerate(entries):
        y = y0 + 8.0 + size * (0.6 + 1.4 * i)
        _swatch(out, entry, x, y, size)
        out.text(x + 2.8 * size, y, entry.label, size=size, baseline="central")


def _legend_row(out: _Writer, entries: Sequence[LegendEntry], x: float, y: float,
                size: float, *, centred: bool = False) -> None:
    """Entries side by side from x (or centred on it), their middle at y + size / 2."""
    widths = [2.8 * size + text_width(e.label, size) + 1.6 * size for e in entries]
    x -= sum(widths) / 2 if centred else 0.0
    for entry, width in zip(entries, widths):
        _swatch(out, entry, x, y + size / 2, size)
        out.text(x + 2.8 * size, y + size / 2, entry.label, size=size, baseline="central")
        x += width


def _path(points: Sequence[tuple[float, float]]) -> str:
    return "M" + " L".join(f"{x:.2f},{y:.2f}" for x, y in points)


def _dash(style: str) -> str:
    pattern = DASHES.get(style)
    return f' stroke-dasharray="{pattern}"' if pattern else ""


class _Writer:
    """The SVG document's elements, in drawing order."""

    def __init__(self, width: float, height: float) -> None:
        self.width, self.height = width, height
        self.defs: list[str] = []
        self.body: list[str] = []

    def clip(self, x0: float, y0: float, x1: float, y1: float) -> str:
        name = f"panel{len(self.defs)}"
        self.defs.append(f'<clipPath id="{name}"><rect x="{x0:.2f}" y="{y0 - 1:.2f}" '
                         f'width="{x1 - x0 + 1:.2f}" height="{y1 - y0 + 2:.2f}"/></clipPath>')
        return name

    def add(self, element: str) -> None:
        self.body.append(element)

    def text(self, x: float, y: float, text: str, *, size: float = FONT,
             anchor: str = "start", baseline: str = "auto", rotate: float = 0.0) -> None:
        transform = f' transform="rotate({rotate:g} {x:.2f} {y:.2f})"' if rotate else ""
        self.body.append(f'<text x="{x:.2f}" y="{y:.2f}" font-size="{size:g}" '
                         f'text-anchor="{anchor}" dominant-baseline="{baseline}"{transform}>'
                         f"{escape(text)}</text>")

    def finish(self) -> str:
        return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.width:g}" '
                f'height="{self.height:g}" viewBox="0 0 {self.width:g} {self.height:g}" '
                f'font-family="sans-serif" fill="{INK}">'
                f'<rect width="100%" height="100%" fill="#ffffff"/>'
                f"<defs>{''.join(self.defs)}</defs>{''.join(self.body)}</svg>\n")


__all__ = ["Axes", "Bar", "Figure", "LegendEntry", "Line", "Note", "Rule", "Scale", "Stairs",
           "data_range", "log_ticks", "nice_ticks", "text_width", "tick_label"]
