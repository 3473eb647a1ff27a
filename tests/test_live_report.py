"""The live report (docs/design.md 4.1, issue 12): the page relights the comparison and re-tunes
its ambient in the browser, and every number follows.

Two halves: the numpy reference (``phongkit.report.live.LiveModel``) against real renders,
and the page's script in a real browser (Playwright driving the system chromium; skipped
without it) against that reference."""

from __future__ import annotations

import base64
import dataclasses
import gzip
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT, scene_xml

import phongkit as pk
from phongkit.report import write_report
from phongkit.report.live import LIVE_METRICS, LiveModel, LiveSettings, page_layers

#: Half floats carry 11 significant bits: the page agrees with numpy to this.
PAGE_RTOL = 1e-3
#: Below this, a number is compared absolutely (fractions that are 0 or nearly so).
PAGE_ATOL = 1e-6
PAGE_BUDGET_BYTES = 10 * 1024 * 1024

#: A floor, a box and two point lights, "key" and "fill"; the key's intensity and the
#: local model's ambient are parameters, so that a render can double them.
TWO_LIGHTS = FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1", I="$key") \
    + POINT.format(id="fill", pos="-2, 2, 2", I="4")
PARAMETERS = ('<default name="key" value="10"/><default name="ambient" value="0.05"/>'
              '<integrator type="local_phong"><rgb name="ambient" value="$ambient"/></integrator>')


def two_lights_scene(folder: Path, res: int) -> Path:
    path = folder / f"two_lights_{res}.xml"
    path.write_text(scene_xml(TWO_LIGHTS, res=res, spp=4, integrator=PARAMETERS))
    return path


@pytest.fixture(scope="module")
def two_lights(tmp_path_factory):
    """A 32x32 comparison of the two-light scene, its page and its numpy model."""
    folder = tmp_path_factory.mktemp("live")
    scene_path = two_lights_scene(folder, 32)
    comparison = pk.compare(pk.load_scene(scene_path), spp=4, global_spp=16)
    page = write_report([comparison], folder / "report")
    return {"scene": scene_path, "comparison": comparison, "page": page,
            "model": LiveModel.from_comparison(comparison)}


@pytest.fixture(scope="module")
def two_lights_256(tmp_path_factory):
    """The page of a 256x256 comparison with two lights (few samples: only its size and
    speed matter)."""
    folder = tmp_path_factory.mktemp("live256")
    comparison = pk.compare(pk.load_scene(two_lights_scene(folder, 256)), spp=1, global_spp=4)
    return write_report([comparison], folder / "report")


def close(actual: float | None, expected: float | None, rtol: float = PAGE_RTOL) -> bool:
    if expected is None or actual is None:
        return actual is None and expected is None
    return math.isclose(actual, expected, rel_tol=rtol, abs_tol=PAGE_ATOL)


# ====================================================================== the numpy model

def test_the_model_at_the_rendered_settings_is_the_comparison(two_lights):
    comparison, state = two_lights["comparison"], two_lights["model"].evaluate()
    m = comparison.metrics
    assert state.settings.ambient == pytest.approx([0.05] * 3, rel=1e-6)
    np.testing.assert_allclose(state.images["local"], comparison.images["local"].rgb, atol=1e-6)
    np.testing.assert_allclose(state.images["global"], comparison.images["global"].rgb, atol=1e-6)
    expected = {"relmse": m["local_vs_global"]["relmse"], "mae": m["local_vs_global"]["mae"],
                **{k: m["decomposition"][k] for k in LIVE_METRICS[2:]}}
    for name, value in expected.items():
        assert state.metrics[name] == pytest.approx(value, rel=1e-5), name
    assert state.best_ambient == pytest.approx(m["best_ambient"], rel=1e-5)
    # rungs that are renders of their own (the raster frames, with time_ms) the page
    # cannot recompose: it leaves them out
    recomposed = [row for row in m["ladder"] if "time_ms" not in row]
    assert len(state.ladder) == len(recomposed)
    for row, rendered in zip(state.ladder, recomposed):
        assert row["id"] == rendered["rung"] and row["follows"]
        for key in ("relmse", "mae", "missing_fraction"):
            assert row[key] == pytest.approx(rendered[key], rel=1e-5, abs=1e-9), (row["id"], key)
    for key, shares in m["decomposition"]["per_light"].items():
        values = {name: v for name, v in shares.items() if not name.endswith("_se")}
        assert state.per_light[key] == pytest.approx(values, rel=1e-5)
    assert state.paths["per_bounce"] == pytest.approx(m["decomposition"]["per_bounce"], rel=1e-5)


def test_the_model_reads_the_same_layers_from_the_saved_exrs(two_lights):
    settings = LiveSettings({"key": 0.5, "fill": 3.0}, ambient=(0.1, 0.0, 0.2), shadows=True)
    from_files = LiveModel.from_folder(two_lights["page"].parent).evaluate(settings)
    from_arrays = two_lights["model"].evaluate(settings)
    assert from_files.metrics == from_arrays.metrics
    assert from_files.ladder == from_arrays.ladder
    np.testing.assert_array_equal(from_files.images["error"], from_arrays.images["error"])


def test_scaling_a_light_in_the_model_is_rendering_it_brighter(two_lights):
    """The key light at twice its intensity and Ia = 0.1: the model's images are the
    renders of that scene (the path tracer's choices do not depend on intensities, so to
    float rounding), and so are its numbers."""
    scene = pk.load_scene(two_lights["scene"], key="20", ambient="0.1")
    brighter = pk.compare(scene, spp=4, global_spp=16)
    state = two_lights["model"].evaluate(LiveSettings({"key": 2.0}, ambient=(0.1, 0.1, 0.1)))
    for name in ("local", "global"):
        np.testing.assert_allclose(state.images[name], brighter.images[name].rgb, rtol=1e-5,
                                   atol=1e-6)
    m = brighter.metrics
    assert state.metrics["relmse"] == pytest.approx(m["local_vs_global"]["relmse"], rel=1e-5)
    for name in LIVE_METRICS[2:]:
        assert state.metrics[name] == pytest.approx(m["decomposition"][name], rel=1e-5)
    assert state.best_ambient == pytest.approx(m["best_ambient"], rel=1e-5)
    # the ladder's path rungs need one scale for every light: they do not follow here
    follows = {row["id"]: row["follows"] for row in state.ladder}
    assert not follows["whitted"] and not follows["bounce_2"] and follows["bounce_1"]


def test_the_shadows_switch_is_the_shadowed_render_and_leaks_nothing(two_lights):
    comparison, model = two_lights["comparison"], two_lights["model"]
    state = model.evaluate(LiveSettings(shadows=True))
    local = comparison.images["local"]
    np.testing.assert_allclose(state.images["local"],
                               comparison.images["local_shadowed"].rgb + local.aovs["ambient"],
                               atol=1e-6)
    assert not state.images["shadow"].any() and state.metrics["shadow_leak_fraction"] == 0
    shadows_rung = next(r for r in comparison.metrics["ladder"] if r["rung"] == "shadows")
    assert state.metrics["relmse"] == pytest.approx(shadows_rung["relmse"], rel=1e-5)
    # error = shadow + ambient - interreflection + model, in every pixel
    t = state.images
    np.testing.assert_allclose(t["error"], t["shadow"] + t["ambient"] - t["interreflection"]
                               + t["model"], atol=1e-9)


def test_a_comparison_without_per_light_layers_gets_the_static_page(two_lights, tmp_path):
    comparison = two_lights["comparison"]
    local = comparison.images["local"]
    static_only = dataclasses.replace(comparison, images={
        **comparison.images, "local": dataclasses.replace(local, aovs={
            name: layer for name, layer in local.aovs.items() if not name.endswith(".key")})})
    page = write_report([static_only], tmp_path / "report")
    html = page.read_text(encoding="utf-8")
    assert 'id="live"' not in html and 'id="viewer"' in html


def embedded_layers(page: Path) -> dict[str, np.ndarray]:
    """Decode the page's embedded layers as its script does."""
    html = page.read_text(encoding="utf-8")
    meta = json.loads(re.search(r'<script type="application/json" id="live-meta">(.*?)</script>',
                                html, re.S).group(1))
    data = re.search(r'<script type="text/plain" id="live-data">(.*?)</script>', html, re.S)
    raw = gzip.decompress(base64.b64decode(data.group(1)))
    layers, pixels = {}, meta["width"] * meta["height"]
    for layer in meta["layers"]:
        n = pixels * layer["channels"]
        if layer["zero"]:
            layers[layer["name"]] = np.zeros(n, np.float16)
            continue
        planes = np.frombuffer(raw, np.uint8, 2 * n, layer["offset"]).reshape(2, n)
        layers[layer["name"]] = np.ascontiguousarray(planes.T).view(np.float16).ravel()
    return layers


def test_the_page_embeds_every_layer_to_half_precision(two_lights):
    embedded = embedded_layers(two_lights["page"])
    expected = page_layers(two_lights["model"])
    assert set(embedded) == {name for name, _ in expected}
    for name, values in expected:
        np.testing.assert_array_equal(embedded[name], values.astype(np.float16).ravel(), name)


@pytest.mark.slow
def test_the_page_at_256_with_two_lights_is_at_most_10_mb(two_lights_256):
    size = two_lights_256.stat().st_size
    print(f"live page, 256x256, 2 lights: {size / 1e6:.2f} MB")
    assert size <= PAGE_BUDGET_BYTES
    assert "http://" not in two_lights_256.read_text(encoding="utf-8")


# ====================================================================== the page in a browser

# (the browser fixture: conftest.py)


class LivePage:
    """A report opened in the browser, with the console's errors and the live controls."""

    def __init__(self, browser, path: Path, *, javascript: bool = True) -> None:  # noqa: ANN001
        self.context = browser.new_context(java_script_enabled=javascript,
                                           viewport={"width": 1280, "height": 1000})
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(path.resolve().as_uri())
        if javascript:
            self.page.wait_for_selector("#live[data-live='ready']", timeout=30_000)

    def set(self, param: str, value: float) -> None:
        self.page.fill(f"#live [data-param='{param}']", str(value))

    def control(self, param: str) -> float:
        return float(self.page.input_value(f"#live [data-param='{param}']"))

    def settings(self, keys: list[str]) -> LiveSettings:
        """The settings the controls hold now, read back from the page."""
        return LiveSettings({k: self.control(f"light.{k}") for k in keys},
                            ambient=tuple(self.control(f"ambient.{c}") for c in "RGB"),
                            shadows=self.page.is_checked("#live [data-param='shadows']"))

    def numbers(self) -> dict[str, tuple[float | None, bool]]:
        """Every live number: data-metric -> (data-value, whether it follows)."""
        entries = self.page.eval_on_selector_all(
            "[data-live][data-metric]",
            "els => els.map(e => [e.dataset.metric, e.dataset.value, e.dataset.follows])")
        return {name: (json.loads(value), follows != "false") for name, value, follows in entries}

    def picture(self, selector: str) -> np.ndarray:
        from PIL import Image

        return np.asarray(Image.open(io.BytesIO(self.page.locator(selector).screenshot())))

    def close(self) -> None:
        self.context.close()


@pytest.fixture
def live_page(browser, two_lights):
    page = LivePage(browser, two_lights["page"])
    yield page
    assert page.errors == [], page.errors  # no console errors, whatever the test did
    page.close()


def expected_numbers(state) -> dict[str, float | None]:  # noqa: ANN001 - a LiveState
    """The page's live numbers as the numpy model computes them (those that follow)."""
    numbers = {name: state.metrics[name] for name in LIVE_METRICS}
    numbers.update({f"best_ambient.{c}": v for c, v in zip("RGB", state.best_ambient)})
    for key, shares in state.per_light.items():
        numbers.update({f"per_light.{key}.{part}": v for part, v in shares.items()})
    for row in state.ladder:
        if row["follows"]:
            numbers.update({f"ladder.{row['id']}.{k}": row[k]
                            for k in ("relmse", "mae", "missing_fraction")})
    numbers["per_bounce.1"] = state.paths["per_bounce"][0]
    return numbers


def check_page_against_model(page: LivePage, model: LiveModel) -> LiveSettings:
    settings = page.settings(model.keys)
    state = model.evaluate(settings)
    shown = page.numbers()
    expected = expected_numbers(state)
    wrong = {name: (shown[name][0], value) for name, value in expected.items()
             if not (shown[name][1] and close(shown[name][0], value))}
    assert not wrong, f"page vs numpy at {settings}: {wrong}"
    for row in state.ladder:
        assert shown[f"ladder.{row['id']}.relmse"][1] == row["follows"], row["id"]
    return settings


@pytest.mark.browser
def test_every_live_metric_is_one_element_with_a_distinct_name(live_page):
    names = live_page.page.eval_on_selector_all("[data-metric]", "els => els.map(e => "
                                                "[e.dataset.metric, 'live' in e.dataset])")
    live = [name for name, is_live in names if is_live]
    static = {name for name, is_live in names if not is_live}
    assert len(live) == len(set(live))
    assert set(LIVE_METRICS) <= set(live) and not static & set(live)
    for name in LIVE_METRICS:
        assert live_page.page.locator(f"[data-metric='{name}']").count() == 1
    for control in ["ambient", "ambient.R", "ambient.G", "ambient.B", "light.key", "light.fill",
                    "shadows", "exposure"]:
        assert live_page.page.locator(f"[data-param='{control}']").count() == 1


@pytest.mark.browser
def test_at_the_rendered_settings_the_page_shows_the_comparison(live_page, two_lights):
    m = two_lights["comparison"].metrics
    shown = live_page.numbers()
    assert close(shown["relmse"][0], m["local_vs_global"]["relmse"])
    assert close(shown["mae"][0], m["local_vs_global"]["mae"])
    for name in LIVE_METRICS[2:]:
        assert close(shown[name][0], m["decomposition"][name]), name
    check_page_against_model(live_page, two_lights["model"])


@pytest.mark.browser
@pytest.mark.parametrize("changes", [
    {"ambient": 0.2},
    {"light.key": 2.5},
    {"light.key": 2.5, "light.fill": 0.4, "ambient.R": 0.15, "ambient.B": 0.01},
    {"light.key": 0.0, "light.fill": 0.0},
    {"light.key": 3.0, "light.fill": 3.0, "ambient": 0.0},
], ids=["ambient", "key", "both-lights-and-rgb-ambient", "lights-off", "common-scale"])
@pytest.mark.parametrize("shadows", [False, True], ids=["no-shadows", "shadows"])
def test_moving_the_sliders_every_number_follows_python(live_page, two_lights, changes, shadows):
    if shadows:
        live_page.page.check("#live [data-param='shadows']")
    for param, value in changes.items():
        live_page.set(param, value)
    settings = check_page_against_model(live_page, two_lights["model"])
    for param, value in changes.items():
        if param.startswith("light."):
            assert settings.scale(param[len("light."):]) == value
    if changes.get("ambient") is not None:
        assert settings.ambient == (changes["ambient"],) * 3


@pytest.mark.browser
def test_path_channels_follow_only_a_common_light_scale(live_page):
    live_page.set("light.key", 2.0)
    shown = live_page.numbers()
    assert not shown["ladder.whitted.relmse"][1] and not shown["per_lobe.indirect.diffuse"][1]
    assert shown["ladder.bounce_1.relmse"][1] and shown["per_bounce.1"][1]
    live_page.set("light.fill", 2.0)
    shown = live_page.numbers()
    assert shown["ladder.whitted.relmse"][1] and shown["per_lobe.indirect.diffuse"][1]


@pytest.mark.browser
def test_fit_ambient_sets_python_best_ambient(live_page, two_lights):
    model = two_lights["model"]
    live_page.page.click("#live [data-action='fit-ambient']")
    fitted = [live_page.control(f"ambient.{c}") for c in "RGB"]
    assert fitted == pytest.approx(two_lights["comparison"].metrics["best_ambient"], rel=PAGE_RTOL)
    live_page.set("light.key", 3.2)
    live_page.set("light.fill", 0.7)
    live_page.page.click("#live [data-action='fit-ambient']")
    settings = live_page.settings(model.keys)
    best = model.evaluate(settings).best_ambient
    assert list(settings.ambient) == pytest.approx(best, rel=PAGE_RTOL)
    # the fit is a fixed point: refitting at the fitted ambient changes nothing
    assert model.evaluate(settings).best_ambient == pytest.approx(best, rel=1e-9)


@pytest.mark.browser
def test_reset_restores_the_rendered_settings(live_page, two_lights):
    before = live_page.numbers()
    live_page.set("light.key", 4)
    live_page.set("ambient", 0.3)
    live_page.page.check("#live [data-param='shadows']")
    assert live_page.numbers()["relmse"] != before["relmse"]
    live_page.page.click("#live [data-action='reset']")
    assert live_page.numbers() == before
    assert live_page.control("ambient.G") == pytest.approx(0.05, rel=1e-6)


@pytest.mark.browser
def test_screenshots_change_where_the_settings_say(live_page):
    canvases = {"local": "canvas[data-image='local']", "global": "canvas[data-image='global']",
                "bounce_1": "canvas[data-image='rung.bounce_1']",
                "difference": "canvas[data-map='difference']",
                "ambient": "canvas[data-term='ambient']"}

    def pictures() -> dict[str, np.ndarray]:
        return {name: live_page.picture(f"#live {selector}") for name, selector in canvases.items()}

    def changed(a: dict, b: dict) -> dict[str, bool]:
        return {name: bool(np.any(a[name] != b[name])) for name in a}

    start = pictures()
    live_page.set("ambient", 0.3)  # the local model only
    ambient = pictures()
    assert changed(start, ambient) == {"local": True, "global": False, "bounce_1": False,
                                       "difference": True, "ambient": True}
    live_page.set("light.key", 0.2)  # both
    dimmer = pictures()
    assert all(changed(ambient, dimmer).values())
    numbers = live_page.numbers()
    live_page.set("exposure", 1.5)  # what is shown, not what is measured
    brighter = pictures()
    assert changed(dimmer, brighter) == {"local": True, "global": True, "bounce_1": True,
                                         "difference": False, "ambient": False}
    assert brighter["global"].mean() > dimmer["global"].mean()
    assert live_page.numbers() == numbers


@pytest.mark.browser
def test_the_colour_bars_follow_the_settings(live_page, two_lights):
    """The error map's scale is the 99th percentile of mean |local - global| at the current
    settings, the terms' the 99th percentile of |Y| over the row, as the static page's."""
    from phongkit.report import images as im

    live_page.set("light.fill", 2.5)
    live_page.set("ambient", 0.2)
    state = two_lights["model"].evaluate(live_page.settings(two_lights["model"].keys))
    difference = np.abs(state.images["error"]).mean(axis=2)
    terms = [im.luminance(state.images[t]) for t in ("ambient", "shadow", "interreflection",
                                                     "error")]

    def scale(name: str) -> tuple[float, float]:
        bar = live_page.page.locator(f"#live [data-cbar='{name}']").first
        return float(bar.get_attribute("data-vmin")), float(bar.get_attribute("data-vmax"))

    assert scale("difference") == pytest.approx((0, im.magnitude_limit(difference)), rel=PAGE_RTOL)
    limit = im.signed_limit(terms)
    assert scale("terms") == pytest.approx((-limit, limit), rel=PAGE_RTOL)


@pytest.mark.browser
def test_without_javascript_the_page_shows_the_rendered_settings(browser, two_lights):
    page = LivePage(browser, two_lights["page"], javascript=False)
    try:
        assert not page.page.locator("#live").is_visible()
        for image in ("#img-local", "#img-global", "#img-diff"):
            assert page.page.locator(image).is_visible()
            assert page.page.eval_on_selector(image, "img => img.naturalWidth") > 0
        relmse = page.page.locator("#metrics [data-metric='local_vs_global.relmse']")
        assert relmse.is_visible()
        expected = two_lights["comparison"].metrics["local_vs_global"]["relmse"]
        assert json.loads(relmse.get_attribute("data-value")) == expected
        assert page.errors == []
    finally:
        page.close()


@pytest.mark.browser
@pytest.mark.slow
def test_every_update_at_256_is_timed_by_the_page(browser, two_lights_256):
    """Each move of a control recomposes the page and says how long it took (the
    100-ms target is benchmarks/bench_live_update.py's: a speed target is not a test)."""
    page = LivePage(browser, two_lights_256)
    try:
        times = []
        for param, value in (("light.key", 2.0), ("light.key", 0.5), ("ambient", 0.2)):
            before = page.numbers()["relmse"]
            page.set(param, value)
            times.append(float(page.page.get_attribute("#live", "data-update-ms")))
            assert page.numbers()["relmse"] != before, param  # it was recomputed
        print(f"live update at 256x256: {', '.join(f'{t:.1f}' for t in times)} ms")
        assert all(math.isfinite(t) and t > 0 for t in times)
        shown = page.page.text_content("#live [data-show-update-ms]")
        assert shown and shown.strip().endswith("ms")
        assert page.errors == []
    finally:
        page.close()


# ====================================================================== hostile emitter ids

#: Emitter ids that break pages: an object's own names (live.js once indexed plain
#: objects by id), an HTML comment opener inside the embedded JSON, quotes and spaces.
HOSTILE_IDS = ["__proto__", "constructor", "<!--<script>", "it's \"quoted\"", "a b"]


@pytest.fixture(scope="module")
def hostile_lights(tmp_path_factory):
    """A 16x16 comparison with one point light per hostile id, and its page."""
    from xml.sax.saxutils import quoteattr

    folder = tmp_path_factory.mktemp("hostile")
    lights = "".join(
        f'<emitter type="point" id={quoteattr(key)}><point name="position" '
        f'value="{x}, 3, 1"/><rgb name="intensity" value="5"/></emitter>'
        for key, x in zip(HOSTILE_IDS, range(-2, 3)))
    path = folder / "hostile.xml"
    path.write_text(scene_xml(FLOOR_AND_BOX + lights, res=16, spp=2))
    comparison = pk.compare(pk.load_scene(path), spp=2, global_spp=4)
    return {"comparison": comparison, "page": write_report([comparison], folder / "report"),
            "model": LiveModel.from_comparison(comparison)}


def test_the_embedded_json_has_no_less_than_sign(hostile_lights):
    html = hostile_lights["page"].read_text()
    data = html[html.index('id="live-meta"'):]
    data = data[data.index(">") + 1:data.index("</script>")]
    assert "<" not in data and "\\u003c!--\\u003cscript>" in data
    assert "<!--<script>" in json.loads(data)["keys"]


@pytest.mark.browser
def test_hostile_emitter_ids_keep_every_number_and_slider(browser, hostile_lights):
    assert hostile_lights["comparison"].metrics["light_keys"] == HOSTILE_IDS
    page = LivePage(browser, hostile_lights["page"])  # waits for the panel to be ready
    try:
        js_set = """([param, value]) => {
            const input = [...document.querySelectorAll('#live [data-param]')]
                .find((e) => e.dataset.param === param);
            input.value = String(value);
            input.dispatchEvent(new Event('input'));
        }"""
        js_get = """(param) => Number([...document.querySelectorAll('#live [data-param]')]
                .find((e) => e.dataset.param === param).value)"""
        for step, key in enumerate(HOSTILE_IDS):
            page.page.evaluate(js_set, [f"light.{key}", 0.25 + step / 2])
        settings = LiveSettings({k: page.page.evaluate(js_get, f"light.{k}")
                                 for k in HOSTILE_IDS},
                                ambient=tuple(page.control(f"ambient.{c}") for c in "RGB"))
        assert [settings.scale(k) for k in HOSTILE_IDS] == [0.25 + s / 2 for s in range(5)]
        state = hostile_lights["model"].evaluate(settings)
        shown = page.numbers()
        for key in HOSTILE_IDS:
            for part, value in state.per_light[key].items():
                number, follows = shown[f"per_light.{key}.{part}"]
                assert follows and number is not None and close(number, value), (key, part)
        for name in LIVE_METRICS:
            assert close(shown[name][0], state.metrics[name]), name
        assert page.errors == [], page.errors
    finally:
        page.close()
