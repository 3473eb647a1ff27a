"""Adding a technique or a ladder rung is one registry entry (issue 19).

A test-only technique and a test-only rung are registered here, and nothing else is
touched: the technique shows up in ``phongkit render --help`` and renders through both
ways a technique can be rendered (a Mitsuba integrator, a Python function); the rung shows
up in a comparison's metrics.json and files, on its page and in the page's live panel,
whose script recomposes it from the embedded metadata and agrees with numpy."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT, run_cli
from test_live_report import (  # noqa: F401 - pytest fixtures
    LivePage,
    check_page_against_model,
    two_lights_scene,
)

import phongkit as pk
from phongkit import ladder, techniques
from phongkit.comparison import output_files
from phongkit.exr import read_exr
from phongkit.metrics import relmse
from phongkit.report import write_report
from phongkit.report.live import LiveModel, LiveSettings

LIGHT = POINT.format(id="key", pos="1, 3, 1", I="10")



# ======================================================================
#  A technique
# ======================================================================

def render_half_local(scene, technique, *, spp, seed, light, options):  # noqa: ANN001, ANN201
    """A technique rendered by a Python function: half the local render."""
    image = pk.render(scene, "local", spp=spp, seed=seed, light=light, options=options)
    image.rgb = image.rgb * 0.5
    image.technique = technique.name
    return image


@pytest.fixture
def test_techniques():
    """Two techniques that exist only in this test: one per way of rendering one."""
    added = [
        techniques.register(techniques.Technique(
            "test_unlit", "TEST ONLY: local_phong with shadow rays and the scene's ambient",
            integrator="local_phong", properties={"shadows": True}, local=True)),
        techniques.register(techniques.Technique(
            "test_half", "TEST ONLY: half the local render, by a Python function",
            renderer=f"{__name__}:render_half_local", local=True)),
    ]
    yield added
    for technique in added:
        techniques.unregister(technique.name)


def test_a_registered_technique_is_in_the_cli_help(test_techniques, capsys):
    code, out, _ = run_cli(["render", "--help"], capsys)
    assert code == 0
    text = " ".join(out.split())
    for technique in test_techniques:
        assert technique.name in text and technique.help in text


def test_a_registered_technique_renders_from_the_cli(test_techniques, make_scene, tmp_path,
                                                     capsys):
    scene = str(make_scene(FLOOR_AND_BOX + LIGHT, res=8))
    images = {}
    for name in ("local", "test_unlit", "test_half"):
        out = tmp_path / f"{name}.exr"
        code, _, err = run_cli(["render", scene, "-t", name, "--spp", "1", "-o", str(out)],
                               capsys)
        assert code == 0, err
        images[name] = read_exr(out)
        assert images[name].attributes["technique"] == name
    np.testing.assert_array_equal(images["test_half"].rgb, 0.5 * images["local"].rgb)
    assert images["test_unlit"].rgb.max() > 0


def test_a_registered_technique_is_gone_when_unregistered(capsys):
    code, _, err = run_cli(["render", "x.xml", "-t", "test_unlit"], capsys)
    assert code == 2 and "unknown technique 'test_unlit'" in err


def test_the_technique_table_needs_no_renderer():
    code = ("import sys, phongkit.techniques as t\n"
            "assert 'local_ao' in t.TECHNIQUES and 'numpy' not in sys.modules\n"
            "assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_validations_of_metrics_json_are_the_tables():
    assert techniques.validations() == ["local_shadowed_vs_direct", "light_paths_vs_path",
                                        "raster_vs_local"]


# ======================================================================
#  A ladder rung
# ======================================================================

#: A test-only rung: the shadowed local model without any ambient, between the shadows
#: rung and ambient occlusion. Its page recipe is the page's shadowed image.
TEST_RUNG = ladder.RungSpec("test_no_ambient", "TEST ONLY: shadows, no ambient",
                            lambda r: np.asarray(r.shadowed, dtype=np.float64),
                            page={"base": "shadowed"})

#: A test-only rung that is a render of its own (as the raster rungs are): the local_ao
#: render as it is, with its time per frame; the page cannot recompose it.
TEST_RENDER_RUNG = ladder.RungSpec("test_ao_render", "TEST ONLY: the local_ao render",
                                   technique="local_ao", follows="fixed")


@pytest.fixture(scope="module")
def with_test_rung(tmp_path_factory):
    """A 32x32 two-light comparison made and shown with the test rungs registered."""
    ladder.register(TEST_RUNG, before="ambient_occlusion")
    ladder.register(TEST_RENDER_RUNG)
    try:
        folder = tmp_path_factory.mktemp("registries")
        comparison = pk.compare(pk.load_scene(two_lights_scene(folder, 32)), spp=4,
                                global_spp=16)
        comparison.save(folder / "saved")
        page = write_report([comparison], folder / "report")
        yield {"comparison": comparison, "saved": folder / "saved", "page": page,
               "model": LiveModel.from_comparison(comparison)}
    finally:
        ladder.unregister(TEST_RUNG.id)
        ladder.unregister(TEST_RENDER_RUNG.id)


def test_a_registered_rung_is_in_metrics_json_and_its_files(with_test_rung):
    saved = with_test_rung["saved"]
    m = json.loads((saved / "metrics.json").read_text())
    ids = [row["rung"] for row in m["ladder"]]
    assert ids.index("test_no_ambient") == ids.index("shadows") + 1
    row = m["ladder"][ids.index("test_no_ambient")]
    shadowed = with_test_rung["comparison"].images["local_shadowed"].rgb
    assert row["relmse"] == pytest.approx(relmse(
        shadowed, with_test_rung["comparison"].images["global"].rgb))
    np.testing.assert_array_equal(read_exr(saved / "ladder" / "test_no_ambient.exr").rgb,
                                  shadowed)
    assert "ladder/test_no_ambient.exr" in output_files()


def test_a_registered_rung_that_is_a_render_has_its_time_per_frame(with_test_rung):
    comparison = with_test_rung["comparison"]
    rows = {row["rung"]: row for row in comparison.metrics["ladder"]}
    row = rows["test_ao_render"]
    assert row["time_ms"] == pytest.approx(1000 * comparison.images["local_ao"].time_s)
    assert row["time_ms"] > 0 and "time_ms" not in rows["ambient_occlusion"]
    assert row["relmse"] == rows["ambient_occlusion"]["relmse"]  # the same image
    assert list(rows)[-2:] == ["test_ao_render", "global"]


def test_a_registered_rung_is_on_the_page_and_in_its_live_panel(with_test_rung):
    html = with_test_rung["page"].read_text(encoding="utf-8")
    assert 'data-rung="test_no_ambient"' in html  # the static ladder and the live table
    assert "canvas data-image=\"rung.test_no_ambient\"" in html
    meta = json.loads(re.search(r'<script type="application/json" id="live-meta">(.*?)'
                                r"</script>", html, re.S).group(1))
    row = next(r for r in meta["ladder"] if r["id"] == "test_no_ambient")
    assert row["page"] == {"base": "shadowed"} and row["lights"] == "each"
    # a rung that is a render of its own is on the static ladder, not in the live panel
    assert 'data-rung="test_ao_render"' in html
    assert "test_ao_render" not in [r["id"] for r in meta["ladder"]]


def test_registering_a_rung_twice_is_refused_and_unregistering_restores_the_table():
    before = ladder.rung_ids(4)
    spec = ladder.RungSpec("test_other", "TEST ONLY", lambda r: r.local)
    ladder.register(spec)
    with pytest.raises(ValueError, match="registered already"):
        ladder.register(spec)
    assert ladder.rung_ids(4)[-2:] == ["test_other", "global"]
    ladder.unregister("test_other")
    assert ladder.rung_ids(4) == before


@pytest.mark.browser
def test_the_page_recomposes_a_registered_rung_from_its_metadata(browser, with_test_rung):  # noqa: F811
    page = LivePage(browser, with_test_rung["page"])
    try:
        model = with_test_rung["model"]
        shown = page.numbers()
        assert shown["ladder.test_no_ambient.relmse"][1]  # it follows the sliders
        page.set("light.key", 2.5)
        page.set("ambient", 0.3)
        settings = check_page_against_model(page, model)
        assert settings != LiveSettings()
        assert page.errors == []
    finally:
        page.close()


def test_the_page_writes_only_files_the_cli_checks_first(with_test_rung):
    from phongkit.comparison import BOUNCES
    from phongkit.report import page_files

    folder = with_test_rung["page"].parent
    written = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
    listed = set(output_files()) | set(page_files(BOUNCES))
    assert written <= listed, written - listed
    assert "images/ladder_test_no_ambient.png" in written


def test_no_module_shadows_a_function_of_the_package():
    """``pk.render``, ``pk.compare`` and ``pk.sweep`` are functions; their modules have other
    names, so importing a module gives the module and leaves the function in place."""
    import importlib
    import types

    import phongkit as pk

    for function, module in (("render", "rendering"), ("compare", "comparison"),
                             ("sweep", "sweeps")):
        loaded = importlib.import_module(f"phongkit.{module}")
        assert isinstance(loaded, types.ModuleType)
        assert getattr(pk, function) is getattr(loaded, function)
        assert callable(getattr(pk, function))
        assert not isinstance(getattr(pk, function), types.ModuleType)


def test_a_rung_registered_twice_or_below_no_rung_is_one_line():
    from phongkit import ladder
    from phongkit.errors import InvalidValueError

    spec = ladder.RUNGS[-1]
    with pytest.raises(InvalidValueError, match="registered already"):
        ladder.register(spec)
    with pytest.raises(InvalidValueError, match="no rung 'nowhere'"):
        ladder.register(dataclasses.replace(spec, id="test_only"), before="nowhere")
