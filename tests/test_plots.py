"""The report's SVG plots (phongkit.report.plots): their ticks, their documents, and their
text laid out in a real browser (no label overlaps another or leaves the picture)."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from phongkit.report import images as im
from phongkit.report import plots
from phongkit.report.sweep_index import MAIN_METRICS, sweep_plot_svg

SVG = "{http://www.w3.org/2000/svg}"


# ---------------------------------------------------------------------- ticks

@pytest.mark.parametrize(("low", "high", "most", "expected"), [
    (0.0, 0.62, 7, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
    (0.0, 0.62, 4, [0.0, 0.2, 0.4, 0.6]),
    (-0.45, 0.45, 5, [-0.4, -0.2, 0.0, 0.2, 0.4]),
    (12.4, 13.6, 3, [12.5, 13.0, 13.5]),
    (-2.4, 52.9, 12, [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0]),
])
def test_nice_ticks_are_round_and_inside_the_range(low, high, most, expected):
    assert plots.nice_ticks(low, high, most) == pytest.approx(expected)


@pytest.mark.parametrize(("low", "high", "expected"), [
    (0.5, 5000.0, [1.0, 10.0, 100.0, 1000.0]),
    (0.15, 2.2, [0.2, 0.5, 1.0, 2.0]),
    (0.118, 0.142, [0.12, 0.13, 0.14]),  # narrower than 2.5x: round values as if linear
])
def test_log_ticks(low, high, expected):
    assert plots.log_ticks(low, high, 3) == pytest.approx(expected)


@pytest.mark.parametrize(("value", "step", "log", "text"), [
    (0.0, 0.1, False, "0"), (-0.2, 0.1, False, "\u22120.2"), (0.25, 0.25, False, "0.25"),
    (40.0, 20.0, False, "40"), (1000.0, None, True, "1000"), (1e4, None, True, "10\u2074"),
    (1e-3, None, True, "10\u207b\u00b3"), (0.5, None, True, "0.5"),
    (2e-10, 2e-10, False, "2e\u221210"), (3e6, 1e6, False, "3e+06"),
])
def test_tick_labels(value, step, log, text):
    assert plots.tick_label(value, step, log=log) == text


def test_a_constant_series_gets_a_range_around_it():
    assert plots.data_range([47.25, 47.25]) == pytest.approx((47.25 * 0.95, 47.25 * 1.05))
    assert plots.data_range([float("nan")]) == (0.0, 1.0)
    assert plots.data_range([-1.0, 0.0, 10.0], log=True) == pytest.approx((10 ** 0.95,
                                                                           10 ** 1.05))


# ---------------------------------------------------------------------- the documents

def _bars(svg: str, colour: str) -> list[ET.Element]:
    return [e for e in ET.fromstring(svg).iter(f"{SVG}rect") if e.get("fill") == colour]


def _ladder_rows(n: int) -> list[dict]:
    return [{"label": f"rung {i}", "relmse": 0.1 * (i + 1),
             "missing_fraction": 0.3 - 0.1 * i} for i in range(n)]


def test_the_ladder_plot_draws_a_bar_per_rung_and_value():
    svg = im.ladder_svg(_ladder_rows(5))
    assert len(_bars(svg, "#2b6cb0")) == 5           # relMSE
    assert len(_bars(svg, "#718096")) == 3           # missing >= 0
    assert len(_bars(svg, "#c05621")) == 2           # too bright
    texts = [t.text for t in ET.fromstring(svg).iter(f"{SVG}text")]
    assert [f"rung {i}" for i in range(5)] == [t for t in texts if t.startswith("rung")]
    assert "\u221210.0 %" not in texts and "-10.0 %" in texts  # the bar's own label
    widths = sorted(float(b.get("width")) for b in _bars(svg, "#2b6cb0"))
    assert widths == pytest.approx(np.linspace(1, 5, 5) * widths[0], rel=1e-3)  # to scale


def test_the_histograms_count_every_pixel():
    rng = np.random.default_rng(3)
    signed, de = rng.normal(0, 0.1, 4096), np.abs(rng.normal(2, 1, 4096))
    svg = im.error_histogram_svg(signed, de, de_mean=float(de.mean()), de_p95=3.5)
    paths = [p for p in ET.fromstring(svg).iter(f"{SVG}path") if p.get("fill") == "#7a5195"]
    assert len(paths) == 1 and paths[0].get("d").endswith("Z")
    # 80 bins: two corners each, and the two feet
    assert paths[0].get("d").count("L") == 2 * 80 + 1
    texts = {t.text for t in ET.fromstring(svg).iter(f"{SVG}text")}
    assert {f"mean {de.mean():.3g}", "p95 3.5", "pixels", "CIEDE2000 per pixel"} <= texts


def _sweep_points(values: list) -> list[dict]:
    points = []
    for i, v in enumerate(values):
        for scene in ("cornell_box", "teapots"):
            metrics = {"decomposition": {"indirect_fraction": 0.47, "shadow_leak_fraction":
                                         0.015 * i, "ambient_fraction": 0.1 * i},
                       "local_vs_global": {"relmse": 0.1 * (1 + i * i) if i != 2 else None},
                       "best_ambient": [0.3, 0.2 + 0.01 * i, 0.1]}
            points.append({"scene": scene, "params": {"p": v}, "metrics": metrics})
    return points


def test_the_sweep_plot_breaks_its_lines_where_a_point_has_no_value():
    svg = sweep_plot_svg("p", _sweep_points([0.0, 0.1, 0.2, 0.3]))
    root = ET.fromstring(svg)
    titles = [t.text for t in root.iter(f"{SVG}text") if t.get("font-size") == "9.5"]
    assert titles == [label + (" (%)" if fmt == "pct" else "") for _, label, fmt in MAIN_METRICS]
    lines = [p for p in root.iter(f"{SVG}path") if p.get("stroke") not in (None, "#000000")]
    # 2 scenes x (3 metrics + relMSE in two pieces (its third value is missing) + 3 channels)
    assert len(lines) == 2 * (3 + 2 + 3)
    assert re.search(r"\b(nan|inf)\b", svg) is None


# ---------------------------------------------------------------------- in a browser

#: Each text element's box in the picture's units, after its rotation.
TEXT_BOXES = """() => {
  const svg = document.documentElement, frame = svg.getBoundingClientRect();
  const scale = frame.width / svg.viewBox.baseVal.width;
  return { width: svg.viewBox.baseVal.width, height: svg.viewBox.baseVal.height,
           boxes: [...svg.querySelectorAll("text")].map(t => {
             const r = t.getBoundingClientRect();
             return { text: t.textContent, x0: (r.left - frame.left) / scale,
                      y0: (r.top - frame.top) / scale, x1: (r.right - frame.left) / scale,
                      y1: (r.bottom - frame.top) / scale };
           }) };
}"""


def _degenerate_plots() -> list[str]:
    """Plots of a comparison whose local render equals the global one, and of one rung."""
    zero = np.zeros(4096)
    return [im.error_histogram_svg(zero, zero, de_mean=0.0, de_p95=0.0),
            im.ladder_svg([{"label": "global", "relmse": 0.0, "missing_fraction": 0.0}]),
            im.fractions_svg(["empty"], [{}])]


def _plots() -> dict[str, str]:
    rng = np.random.default_rng(5)
    long_labels = [{**row, "label": "pipeline: Gouraud shading (colours per vertex)" + "!" * i}
                   for i, row in enumerate(_ladder_rows(14))]
    decompositions = [{"indirect_fraction": 0.47, "shadow_leak_fraction": -0.02,
                       "ambient_fraction": 0.13}] * 3
    return {
        "ladder": im.ladder_svg(long_labels),
        "histogram": im.error_histogram_svg(rng.normal(0, 0.1, 9000),
                                            np.abs(rng.normal(9, 4, 9000)), de_mean=9.65,
                                            de_p95=17.1),
        "fractions": im.fractions_svg(["cornell_box", "teapots", "a scene with a long name"],
                                      decompositions),
        "sweep": sweep_plot_svg("p", _sweep_points([0.0, 0.05, 0.1, 0.15, 0.2])),
        "sweep_names": sweep_plot_svg("p", _sweep_points(["0.1,0.2,0.3", "red",
                                                          "0.5,0.5,0.5"])),
        **{f"degenerate_{i}": svg for i, svg in enumerate(_degenerate_plots())},
    }


@pytest.mark.browser
@pytest.mark.parametrize("name", ["ladder", "histogram", "fractions", "sweep", "sweep_names",
                                  "degenerate_0", "degenerate_1", "degenerate_2"])
def test_no_plot_label_overlaps_another_or_leaves_the_picture(browser, tmp_path, name):
    path = tmp_path / f"{name}.svg"
    path.write_text(_plots()[name])
    page = browser.new_page()
    try:
        page.goto(path.as_uri())
        found = page.evaluate(TEXT_BOXES)
    finally:
        page.close()
    boxes = found["boxes"]
    assert len(boxes) > 10
    outside = [b["text"] for b in boxes if b["x0"] < -0.5 or b["y0"] < -0.5
               or b["x1"] > found["width"] + 0.5 or b["y1"] > found["height"] + 0.5]
    assert outside == []
    overlaps = [(a["text"], b["text"]) for i, a in enumerate(boxes) for b in boxes[i + 1:]
                if min(a["x1"], b["x1"]) - max(a["x0"], b["x0"]) > 1
                and min(a["y1"], b["y1"]) - max(a["y0"], b["y0"]) > 1]
    assert overlaps == []


def test_every_number_in_the_plots_is_finite():
    for svg in [*_plots().values(), *_degenerate_plots()]:
        numbers = [float(v) for e in ET.fromstring(svg).iter() for k, v in e.attrib.items()
                   if k in ("x", "y", "width", "height", "x1", "x2", "y1", "y2", "cx", "cy")
                   and not v.endswith("%")]
        assert numbers and all(math.isfinite(v) for v in numbers)
