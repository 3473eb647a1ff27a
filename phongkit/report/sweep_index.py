"""The index page of a sweep: ``write_sweep_index(out_dir, points, params=...)``.

``out_dir/index.html`` shows the main metrics of every finished point against each swept
parameter (SVG plots in ``out_dir/plots/``, one line per scene and combination of
the other parameters) and a table of the points linking each point's metrics.json and, if
the sweep wrote one, its report page (``<folder>/index.html``, written by
:func:`phongkit.report.write_page`), and saying whether its reference was rendered or came
from the cache. Static and self-contained like the other pages: nothing is fetched from
the network.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from .. import __version__
from . import _metric_function, _render, _staging, _validation, _write_text, lookup
from . import images as im
from .plots import SMALL, Figure, LegendEntry

__all__ = ["write_sweep_index", "sweep_plot_svg", "MAIN_METRICS"]

#: (metrics.json key, axis label, format in the table): what the plots and the table show.
MAIN_METRICS = (
    ("decomposition.indirect_fraction", "indirect fraction", "pct"),
    ("decomposition.shadow_leak_fraction", "shadow leak fraction", "pct"),
    ("decomposition.ambient_fraction", "ambient fraction", "pct"),
    ("local_vs_global.relmse", "relMSE local vs global", "sig4"),
    ("best_ambient", "best ambient Ia* (R, G, B)", "fix3"),
)
#: best_ambient's channels: one line style each.
CHANNEL_STYLES = (("R", "-"), ("G", "--"), ("B", ":"))


def write_sweep_index(out_dir: str | os.PathLike, points: Sequence[Mapping], *,
                      params: Sequence[str], total: int | None = None,
                      command: str = "", run: str | None = None) -> Path:
    """Write ``out_dir/index.html`` for the finished ``points`` of a sweep.

    Each point is ``{"folder", "scene", "params": {NAME: value}, "metrics": dict | None,
    "error": str | None, "page": bool}`` (``page``: it has a report page; default True);
    ``params`` are the swept names in order, ``total`` the number of points in the grid
    (more than ``len(points)`` while a sweep is unfinished), ``run`` the sweep's run id:
    a reference that this run rendered ahead of its points reads "this sweep", one from
    an earlier run "cached".
    """
    out = Path(out_dir)
    done = [p for p in points if p.get("metrics") is not None]
    rows = [{"folder": p["folder"], "scene": p["scene"],
             "href": f"{p['folder']}/index.html" if p.get("page", True) else None,
             "reference": _reference(p["metrics"], run) if p.get("metrics") else None,
             "params": p["params"], "error": p.get("error"),
             "m": _metric_function(p["metrics"]) if p.get("metrics") else None,
             "best_ambient": p["metrics"]["best_ambient"] if p.get("metrics") else None,
             "validation": _validation(p["metrics"]) if p.get("metrics") else None}
            for p in points]
    with _staging(out) as staging:
        plots = []
        for name in params:
            if len({repr(p["params"][name]) for p in done}) < 2:
                continue  # one value: nothing to plot against
            href = f"plots/{_file_name(name)}.svg"
            _write_text(staging / href, sweep_plot_svg(name, done))
            plots.append({"param": name, "src": href})
        context = {"rows": rows, "params": list(params), "plots": plots,
                   "n_total": total if total is not None else len(points),
                   "n_done": len(done), "n_failed": sum(1 for p in points if p.get("error")),
                   "metrics": MAIN_METRICS, "command": command, "cwd": os.getcwd(),
                   "version": __version__}
        _write_text(staging / "index.html", _render("sweep.html", context))
    return out / "index.html"


def _reference(metrics: Mapping, run: str | None = None) -> dict:
    """Where a point's reference came from: rendered by the point, by this sweep ahead of
    its points (``run``), or cached by an earlier run (and by whom)."""
    ref = metrics.get("reference") or {}
    by = ref.get("made_by") or {}
    made = " ".join(f"{k} {by[k]}" for k in ("run", "host", "time") if by.get(k))
    if not ref:
        return {"state": "unrecorded", "title": ""}
    state = "rendered" if not ref.get("cached") else (
        "this sweep" if run is not None and by.get("run") == run else "cached")
    return {"state": state,
            "title": f"made by {made}: {by.get('command', '')}" if made else ""}


def sweep_plot_svg(param: str, points: Sequence[Mapping]) -> str:
    """The main metrics against ``param``: one panel per metric, one line per scene and
    combination of the other parameters. Numbers are placed on a numeric axis, anything
    else (rgb values, names) in the order swept."""
    values = list(dict.fromkeys(p["params"][param] for p in points))
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    position = {v: (v if numeric else i) for i, v in enumerate(values)}
    lines: dict[str, list[Mapping]] = {}
    for p in points:
        others = [f"{k}={v}" for k, v in p["params"].items() if k != param]
        lines.setdefault(", ".join([p["scene"], *others]), []).append(p)

    fig = Figure(im.PLOT_WIDTH * 14 / 12, 216.0, panels=len(MAIN_METRICS), gap=30.0)
    for ax, (key, label, fmt) in zip(fig.axes, MAIN_METRICS):
        for colour, (line, members) in zip(_colours(len(lines)), lines.items()):
            members = sorted(members, key=lambda p: position[p["params"][param]])
            x = [position[p["params"][param]] for p in members]
            series = [lookup(p["metrics"], key) for p in members]
            if key == "best_ambient":
                for channel, (_, dash) in enumerate(CHANNEL_STYLES):
                    ax.plot(x, [_number(s[channel] if s else None) for s in series],
                            colour=colour, dash=dash, marker=1.5)
                continue
            scale = 100.0 if fmt == "pct" else 1.0
            ax.plot(x, [_number(s) * scale for s in series], colour=colour, marker=2.0,
                    label=line)
        ax.title, ax.xlabel = label + (" (%)" if fmt == "pct" else ""), param
        ax.ylog = key == "local_vs_global.relmse"
        if not numeric:
            ax.xticks = [(i, str(v)) for i, v in enumerate(values)]
            ax.xtick_rotation, ax.xtick_size = 30.0, SMALL
    if 1 < len(lines) <= 12:
        fig.legend_entries = fig.axes[0].entries()
    last = fig.axes[-1]
    last.legend, last.legend_size = "upper left", 7.0
    last.legend_entries = [LegendEntry(name, "#000000", "line", dash)
                           for name, dash in CHANNEL_STYLES]
    return fig.svg()


def _colours(n: int) -> list[str]:
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    cmap = colormaps["tab10" if n <= 10 else "viridis"]
    return [to_hex(cmap(i if n <= 10 else i / max(n - 1, 1))) for i in range(n)]


def _number(value: object) -> float:
    return float("nan") if value is None else float(value)  # type: ignore[arg-type]


def _file_name(param: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in param)
