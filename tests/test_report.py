"""`phongkit report` and `phongkit.report.write_report`: the page, its files, its numbers,
the index of several scenes, bad input, and a real browser."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import struct
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT, scene_xml
from markupsafe import escape

import phongkit as pk
from phongkit.cli import main
from phongkit.report import format_error, lookup, write_report
from phongkit.report import images as report_images

SMALL = ["--res", "24", "--spp", "4", "--global-spp", "8"]
CHROMIUM = "/usr/bin/chromium"
RADIANCE_PNGS = ["local", "global", "local_shadowed", "direct", "phong_ambient", "phong_diffuse",
                 "phong_specular"]


# ---------------------------------------------------------------------- helpers

def run_cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        with pytest.raises(SystemExit) as info:
            main(args)
    return info.value.code, out.getvalue(), err.getvalue()


class Page(HTMLParser):
    """Every src/href of a page, and every element carrying data-metric."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self.links: list[str] = []
        self.metrics: list[dict] = []
        self.ids: list[str] = []
        self.rows: list[dict] = []
        self._open: list[dict] = []
        self.feed(path.read_text(encoding="utf-8"))

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href", "data-src"):
            if a.get(key):
                self.links.append(a[key])
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "tr" and ("data-metrics" in a or "data-failed" in a):
            self.rows.append(a)
        if "data-metric" in a and "data-live" not in a:  # the live panel has its own test
            entry = {**a, "text": "", "metrics_file": next(
                (r["data-metrics"] for r in reversed(self.rows) if "data-metrics" in r), None)}
            self.metrics.append(entry)
            self._open.append(entry)

    def handle_data(self, data):
        for entry in self._open:
            entry["text"] += data

    def handle_endtag(self, tag):
        if tag == "span" and self._open:
            self._open.pop()

    def local_files(self) -> list[Path]:
        files = []
        for link in self.links:
            parsed = urlparse(link)
            assert parsed.scheme in ("", "file"), f"{self.path} references the network: {link}"
            if link.startswith("#"):
                continue
            files.append((self.path.parent / unquote(parsed.path)).resolve())
        return files


def number_in(text: str) -> float:
    match = re.search(r"[\u2212-]?\d+(?:\.\d+)?(?:e[+-]?\d+)?", text.replace("\u2212", "-"))
    assert match, text
    return float(match.group(0).replace("\u2212", "-"))


def check_numbers(page: Page, metrics_for) -> int:  # noqa: ANN001
    """Every data-metric on the page holds exactly the metrics.json value, and shows it."""
    for entry in page.metrics:
        metrics = metrics_for(entry["metrics_file"])
        expected = lookup(metrics, entry["data-metric"])
        assert json.loads(entry["data-value"]) == expected, entry
        if isinstance(expected, float):
            shown = number_in(entry["text"])
            if entry.get("data-unit") == "%":
                shown /= 100
            digits = len(entry["text"].split(".")[-1].rstrip("%\u202f ")) if "." in entry["text"] else 0
            tolerance = 10 ** -digits / (100 if entry.get("data-unit") == "%" else 1)
            assert math.isclose(shown, expected, rel_tol=5e-3, abs_tol=tolerance), entry
    return len(page.metrics)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


# ---------------------------------------------------------------------- one scene

@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def single(tmp_path_factory, cache_dir):
    out = tmp_path_factory.mktemp("single") / "reports"
    code, stdout, stderr = run_cli(["report", "-o", str(out), *SMALL, "--cache-dir", str(cache_dir)])
    return {"code": code, "stdout": stdout, "stderr": stderr, "out": out,
            "page": out / "cornell_box" / "index.html"}


def test_default_scene_report_writes_page_beside_the_comparison(single):
    assert single["code"] == 0, single["stderr"]
    page = single["page"]
    assert page.is_file()
    assert not (single["out"] / "index.html").exists()  # one scene: no index
    # the page's URL is the last thing printed
    assert single["stdout"].strip().splitlines()[-1] == page.resolve().as_uri()
    folder = page.parent
    for name in ["local", "local_shadowed", "direct", "global"]:
        assert (folder / f"{name}.exr").is_file()
    for name in ["ambient", "shadow", "interreflection", "error"]:
        assert (folder / "terms" / f"{name}.exr").is_file()
    assert (folder / "metrics.json").is_file()
    assert not list(folder.glob(".phongkit-*"))  # no staging folder left behind


def test_every_image_and_link_on_the_page_exists(single):
    page = Page(single["page"])
    files = page.local_files()
    assert files, "the page references nothing"
    missing = [str(f) for f in files if not f.is_file()]
    assert not missing, missing
    names = {f.relative_to(single["page"].parent).as_posix() for f in files}
    # every EXR and metrics.json is linked; every picture is there
    metrics = json.loads((single["page"].parent / "metrics.json").read_text())
    assert set(metrics["files"].values()) | {"metrics.json"} <= names
    assert {f"images/{n}.png" for n in RADIANCE_PNGS} - {"images/direct.png",
                                                        "images/local_shadowed.png"} <= names
    assert {"images/term_ambient.png", "images/term_shadow.png", "images/term_interreflection.png",
            "images/term_error.png", "images/diff_abs.png", "images/diff_flip.png",
            "images/diff_de2000.png", "images/histogram.svg"} <= names
    text = single["page"].read_text()
    assert "http://" not in text and "https://" not in text  # nothing from the network
    assert "image-rendering: pixelated" in text


def test_numbers_on_the_page_are_those_in_metrics_json(single):
    page = Page(single["page"])
    metrics = json.loads((single["page"].parent / "metrics.json").read_text())
    assert check_numbers(page, lambda _: metrics) > 40
    keys = {e["data-metric"] for e in page.metrics}
    expected = {
        "decomposition.indirect_fraction", "decomposition.shadow_leak_fraction",
        "decomposition.ambient_fraction", "validation.local_shadowed_vs_direct.relmse",
        "noise.global_mrse", "best_ambient.0", "best_ambient.1", "best_ambient.2",
        "best_ambient_fit.relmse_after", "best_ambient_fit.rmse_after",
        "spp.local", "spp.global", "resolution.0",
        "validation.light_paths_vs_path.max_abs_diff", "decomposition.per_bounce.0",
        "decomposition.per_lobe.indirect.transmission", "decomposition.whitted_fraction", "resolution.1", "seed",
        "variant", "form", "rfilter",
    } | {f"local_vs_global.{k}" for k in metrics["local_vs_global"]} \
      | {f"timings_s.{k}" for k in metrics["timings_s"]} \
      | {f"versions.{k}" for k in metrics["versions"]}
    assert expected <= keys, expected - keys
    # the formulas and their epsilon are stated beside the numbers, from the one table
    from phongkit.metrics import FORMULAS, RELMSE_EPS

    html = single["page"].read_text()
    for name in ("relmse", "mae", "rmse", "psnr_db", "flip", "delta_e2000", "global_mrse",
                 "fraction_se", "relmse_noise_removed", "rmse_noise_removed", "mae_noise_floor"):
        assert str(escape(FORMULAS[name])) in html, name
    assert f"eps = {RELMSE_EPS:g}" in html


def test_the_story_comes_first_and_sections_are_in_order(single):
    html = single["page"].read_text()
    story = re.sub(r"<[^>]+>", "", html[html.index('id="story"'):html.index('id="validation"')])
    story = re.sub(r"[ \t\n]+", " ", story)
    m = json.loads((single["page"].parent / "metrics.json").read_text())
    d = m["decomposition"]
    se = {key: format_error(d[f"{key}_se"], "pct")
          for key in ("indirect_fraction", "shadow_leak_fraction")}
    assert (f"leaves out {100 * d['indirect_fraction']:.1f}\u202f% ± {se['indirect_fraction']} "
            f"of the light as interreflection and leaks "
            f"{100 * d['shadow_leak_fraction']:.1f}\u202f% ± {se['shadow_leak_fraction']} "
            "through shadows") in story
    state = {True: "passed", False: "failed", None: "not applicable"}[
        m["validation"]["local_shadowed_vs_direct"]["passed"]]
    assert f'data-state="{state}"' in html
    order = ["story", "validation", "viewer", "terms", "phong", "metrics", "settings",
             "histogram", "files", "command"]
    ids = Page(single["page"]).ids
    assert [i for i in ids if i in order] == order


def test_one_exposure_per_scene_stated_and_applied(single):
    folder = single["page"].parent
    html = (folder / "index.html").read_text()
    scale = float(re.search(r'data-exposure-scale="([^"]+)"', html).group(1))
    from phongkit.exr import read_exr

    global_ = read_exr(folder / "global.exr").rgb
    level = np.percentile(global_ @ np.array([0.2126, 0.7152, 0.0722]),
                          report_images.EXPOSURE_PERCENTILE)
    assert math.isclose(scale, report_images.EXPOSURE_TARGET / level, rel_tol=1e-6)
    assert "sRGB transfer function" in html and "stops" in html
    # the PNG is that exposure + sRGB, enlarged with nearest-neighbour (24 px -> 11x)
    factor = report_images.display_factor((24, 24))
    for name in RADIANCE_PNGS:
        assert png_size(folder / "images" / f"{name}.png") == (24 * factor, 24 * factor)
    from matplotlib.image import imread

    shown = imread(folder / "images" / "global.png")[::factor, ::factor, :3]
    expected = report_images.srgb8(global_, report_images.exposure_for(global_)) / 255.0
    assert np.abs(shown - expected).max() <= 1 / 255 + 1e-6


def test_the_command_on_the_page_regenerates_it(single):
    html = single["page"].read_text()
    command = re.search(r'<pre class="command" id="command">([^<]*)</pre>', html).group(1)
    assert command.startswith("phongkit report cornell_box -o ")
    for flag in ("--res 24", "--spp 4", "--global-spp 8", "--cache-dir"):
        assert flag in command


# ---------------------------------------------------------------------- several scenes

@pytest.fixture(scope="module")
def floor_scene(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scenes") / "floor.xml"
    path.write_text(scene_xml(FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1", I="10"),
                              res=16, spp=4))
    return path


def test_several_scenes_write_an_index_whose_links_resolve(tmp_path, cache_dir, floor_scene):
    out = tmp_path / "reports"
    code, stdout, stderr = run_cli(["report", "cornell_box", str(floor_scene), "-o", str(out),
                                    *SMALL, "--cache-dir", str(cache_dir)])
    assert code == 0, stderr
    index = out / "index.html"
    assert stdout.strip().splitlines()[-1] == index.resolve().as_uri()
    page = Page(index)
    files = page.local_files()
    assert not [f for f in files if not f.is_file()]
    for name in ("cornell_box", "floor"):
        assert (out / name / "index.html").resolve() in files
        assert (out / name / "metrics.json").resolve() in files
        sub = Page(out / name / "index.html")
        assert not [f for f in sub.local_files() if not f.is_file()]
    assert (out / "fractions.svg").resolve() in files
    # the numbers on the index are each scene's metrics.json
    assert check_numbers(page, lambda f: json.loads((out / f).read_text())) >= 12
    # progress lines name their scene
    assert "floor: global" in stderr and "cornell_box: local" in stderr


def test_a_scene_that_fails_among_several(tmp_path, cache_dir, floor_scene):
    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><shape type='nope'/>")
    out = tmp_path / "reports"
    code, stdout, stderr = run_cli(["report", str(floor_scene), "no_such_scene", str(broken),
                                    "-o", str(out), *SMALL, "--cache-dir", str(cache_dir)])
    assert code == 2
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("phongkit: error: 2 of 3 scenes failed") and "no_such_scene" in last
    assert "Traceback" not in stderr
    assert (out / "floor" / "index.html").is_file()
    index = out / "index.html"
    assert stdout.strip().splitlines()[-1] == index.resolve().as_uri()
    page = Page(index)
    failed = {r["data-failed"] for r in page.rows if "data-failed" in r}
    assert failed == {"no_such_scene", str(broken)}
    html = index.read_text()
    assert "unknown scene &#39;no_such_scene&#39;" in html and "not well-formed XML" in html
    assert not [f for f in page.local_files() if not f.is_file()]
    assert sorted(p.name for p in out.iterdir()) == ["floor", "fractions.svg", "index.html"]


def test_a_single_scene_that_fails_writes_nothing(tmp_path):
    out = tmp_path / "reports"
    code, _, stderr = run_cli(["report", "no_such_scene", "-o", str(out), *SMALL, "--no-cache"])
    assert code == 2
    assert stderr.strip().splitlines() == [stderr.strip()]
    assert stderr.startswith("phongkit: error: unknown scene 'no_such_scene'")
    assert not out.exists()


def test_unwritable_output_folder_is_one_error_and_nothing_is_written(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code, stdout, stderr = run_cli(["report", "-o", str(blocker / "reports"), *SMALL,
                                    "--cache-dir", str(tmp_path / "cache")])
    assert code == 2 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("phongkit: error: cannot write into ")
    assert "-o" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # not even the cache
    assert blocker.read_text() == "not a folder"


# ---------------------------------------------------------------------- the Python API

@pytest.fixture(scope="module")
def comparison(cache_dir):
    from phongkit.cache import ReferenceCache

    scene = pk.load_scene("cornell_box", res=16)
    return pk.compare(scene, spp=4, global_spp=8, cache=ReferenceCache(cache_dir))


def test_write_report_never_renders(comparison, tmp_path, monkeypatch):
    import sys

    import mitsuba as mi

    def no_rendering(*args, **kwargs):
        raise AssertionError("the report must not render")

    render_module, compare_module = sys.modules["phongkit.rendering"], sys.modules["phongkit.comparison"]
    for module, name in ((mi, "render"), (render_module, "render"),
                         (compare_module, "render"), (compare_module, "render_reference"),
                         (compare_module, "compare")):
        monkeypatch.setattr(module, name, no_rendering)
    page = write_report([comparison], tmp_path / "r")
    assert page == tmp_path / "r" / "cornell_box" / "index.html" and page.is_file()
    assert not [f for f in Page(page).local_files() if not f.is_file()]
    # the derived command names the settings the comparison was made with
    spp = comparison.metrics["spp"]
    assert f"--res 16x16 --spp {spp['local']} --global-spp {spp['global']}" in page.read_text()


def test_write_report_with_failures_writes_the_index(comparison, tmp_path):
    page = write_report([comparison], tmp_path / "r", failures={"other": "it broke"})
    assert page == tmp_path / "r" / "index.html"
    rows = Page(page).rows
    assert [r["data-failed"] for r in rows if "data-failed" in r] == ["other"]
    assert "it broke" in page.read_text()


def test_an_interrupted_page_leaves_no_partial_file(comparison, tmp_path, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report_images, "error_histogram_svg", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_report([comparison], tmp_path / "r")
    folder = tmp_path / "r" / "cornell_box"
    assert not (folder / "index.html").exists() and not (folder / "images").exists()
    assert not list(folder.glob(".phongkit-*"))


def test_write_report_needs_something_to_show(tmp_path):
    with pytest.raises(pk.PhongkitError):
        write_report([], tmp_path)


# ---------------------------------------------------------------------- a real browser

@pytest.mark.browser
@pytest.mark.skipif(not os.path.exists(CHROMIUM),
                    reason=f"{CHROMIUM} is not installed (apt-get install chromium; .ci/run does)")
def test_the_page_opens_in_a_headless_browser(single, tmp_path):
    url = single["page"].resolve().as_uri()
    profile = tempfile.mkdtemp(prefix="phongkit-chromium-")
    flags = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={profile}", "--window-size=1280,2400"]
    try:
        shot = tmp_path / "report.png"
        subprocess.run([*flags, f"--screenshot={shot}", url], check=True, timeout=120,
                       capture_output=True)
        assert shot.stat().st_size > 10_000
        assert png_size(shot) == (1280, 2400)
        # the viewer script ran to its end without an error
        dom = subprocess.run([*flags, "--dump-dom", url], check=True, timeout=120,
                             capture_output=True, text=True).stdout
        assert 'data-viewer="ready"' in dom
    finally:
        shutil.rmtree(profile, ignore_errors=True)
