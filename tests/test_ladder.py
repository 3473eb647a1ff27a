"""The ladder: rungs from the local model to the global render, and ambient occlusion."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT

import phongkit as pk
from phongkit.cli import main
from phongkit.raster.context import gl_available

RAY_CAST_RUNG_IDS = ["local", "shadows", "ambient_occlusion", "best_ambient",
                     "best_ambient_occlusion", "whitted", "bounce_1", "bounce_2", "bounce_3",
                     "global"]
# The pipeline's rungs (an OpenGL frame each, with its time) where an EGL context works.
RUNG_IDS = (["raster_flat", "raster_gouraud", "raster_phong", "local", "raster_shadow_map",
             *RAY_CAST_RUNG_IDS[1:]] if gl_available()[0] else RAY_CAST_RUNG_IDS)
LIGHT = POINT.format(id="key", pos="1, 3, 1", I="10")


@pytest.fixture(scope="module", params=["cornell_box", "scattering"])
def bundled(request):
    return pk.compare(pk.load_scene(request.param, res=16), spp=8, global_spp=128)


def test_rungs_in_order_from_local_to_global(bundled):
    ladder = bundled.metrics["ladder"]
    assert [row["rung"] for row in ladder] == RUNG_IDS
    for row in ladder:
        timed = {"time_ms"} if row["rung"].startswith("raster_") else set()
        assert set(row) == {"rung", "label", "image", "relmse", "flip", "mae",
                            "missing_fraction"} | timed
        assert row["image"] == f"ladder/{row['rung']}.exr"
    top = ladder[-1]
    assert top["relmse"] == top["flip"] == top["mae"] == top["missing_fraction"] == 0.0
    np.testing.assert_array_equal(bundled.ladder[-1].image, bundled.images["global"].rgb)


def test_bounce_rungs_close_the_gap_monotonically(bundled):
    rows = {row["rung"]: row for row in bundled.metrics["ladder"]}
    missing = [rows[f"bounce_{k}"]["missing_fraction"] for k in (1, 2, 3)] + [0.0]
    assert all(a > b for a, b in zip(missing, missing[1:])), missing
    # the first bounce rung misses exactly the interreflection
    assert missing[0] == pytest.approx(bundled.metrics["decomposition"]["indirect_fraction"],
                                       abs=1e-6)


def test_rung_images_are_what_they_say(bundled):
    images, rungs = bundled.images, {r.id: r.image for r in bundled.ladder}
    shadowed, ambient = images["local_shadowed"].rgb, images["local"].aovs["ambient"]
    np.testing.assert_allclose(rungs["shadows"], shadowed + ambient.astype(np.float64))
    np.testing.assert_array_equal(rungs["ambient_occlusion"], images["local_ao"].rgb)
    channels = images["global"].aovs
    np.testing.assert_allclose(rungs["bounce_2"], channels["emission"].astype(np.float64)
                               + channels["bounce.1"] + channels["bounce.2"])
    fits = bundled.metrics["ladder_fits"]
    ka = images["local"].aovs["ka"].astype(np.float64)
    np.testing.assert_allclose(rungs["best_ambient"], shadowed + ka * fits["best_ambient"]["Ia"])
    assert fits["best_ambient"]["rmse_after"] <= fits["best_ambient"]["rmse_before"]


def test_ladder_is_saved_and_printed(tmp_path, capsys):
    out = tmp_path / "out"
    code = None
    try:
        main(["compare", "cornell_box", "--res", "16", "--spp", "4", "--global-spp", "32",
              "-o", str(out), "--no-cache"])
    except SystemExit as e:
        code = e.code
    assert code == 0
    printed = capsys.readouterr().out
    assert "ladder:" in printed and "ray tracing (Whitted)" in printed and "missing" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    for row in metrics["ladder"]:
        assert (out / row["image"]).is_file()
    try:
        main(["compare", "cornell_box", "--res", "16", "--spp", "4", "--global-spp", "32",
              "-o", str(out), "--no-cache", "--json"])
    except SystemExit:
        pass
    assert [r["rung"] for r in json.loads(capsys.readouterr().out)["ladder"]] == RUNG_IDS


# ----------------------------------------------------------------------
#  Whitted ray tracing
# ----------------------------------------------------------------------

DIFFUSE_FLOOR_AND_BOX = """
  <shape type="rectangle">
    <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.5, 0.4"/></bsdf>
  </shape>
  <shape type="cube">
    <transform name="to_world"><scale value="0.4"/><translate y="0.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf>
  </shape>"""
MIRROR = """<shape type="rectangle">
    <transform name="to_world"><scale value="1.2"/><translate z="-1.5" y="1.2"/></transform>
    <bsdf type="conductor"/></shape>"""


def test_whitted_of_a_diffuse_scene_is_the_shadowed_local_model(make_scene):
    """No delta surface: Whitted ray tracing is direct light with shadows, and at the same
    seed and spp its numbers are local_shadowed's to the bit (one point light)."""
    scene = pk.load_scene(make_scene(DIFFUSE_FLOOR_AND_BOX + LIGHT, res=32))
    paths = pk.render(scene, "global", spp=8, seed=4)
    shadowed = pk.render(scene, "local_shadowed", spp=8, seed=4)
    np.testing.assert_array_equal(paths.aovs["emission"] + paths.aovs["whitted"], shadowed.rgb)


def test_whitted_sees_lit_surfaces_in_a_mirror(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + MIRROR + LIGHT, res=32))
    comparison = pk.compare(scene, spp=8, global_spp=64)
    rungs = {r.id: r.image for r in comparison.ladder}
    gain = (rungs["whitted"] - comparison.images["local_shadowed"].rgb).sum(axis=2)
    mirror = comparison.images["local"].aovs["ka"].sum(axis=2) == 0  # conductor: no ka
    assert mirror.mean() > 0.05
    assert gain[mirror].mean() > 0.05  # the lit floor and box, seen in the mirror
    assert np.abs(gain[~mirror]).mean() < 1e-3 * max(gain[mirror].mean(), 1.0) + 0.02


# ----------------------------------------------------------------------
#  Ambient occlusion
# ----------------------------------------------------------------------

CREASE = """<scene version="3.0.0">
  <integrator type="local_phong"><rgb name="ambient" value="1"/>
    <float name="ao_distance" value="{distance}"/></integrator>
  <sensor type="orthographic">
    <transform name="to_world"><lookat origin="0, 5, 0" target="0, 0, 0" up="0, 0, -1"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/></film>
    <sampler type="independent"><integer name="sample_count" value="256"/></sampler>
  </sensor>
  <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/></transform>
    <bsdf type="diffuse"/></shape>
  {wall}
  <emitter type="directional"><vector name="direction" value="0, -1, 0"/><rgb name="irradiance" value="1"/></emitter>
</scene>"""
#: A wall standing on the floor along x = 0, facing +x (the camera looks straight down).
WALL = """<shape type="rectangle"><transform name="to_world"><scale value="3"/>
    <rotate y="1" angle="90"/></transform><bsdf type="diffuse"/></shape>"""


def _crease_scene(tmp_path, distance: float, wall: str = "") -> pk.Scene:
    path = tmp_path / "crease.xml"
    path.write_text(CREASE.format(distance=distance, wall=wall))
    return pk.load_scene(path)


def test_ambient_occlusion_is_one_on_an_open_plane(tmp_path):
    image = pk.render(_crease_scene(tmp_path, 1.0), "local_ao", spp=16, seed=0,
                      options={"aovs": "terms, ka"})
    assert image.aovs["ao"].min() == 1.0
    np.testing.assert_allclose(image.aovs["ambient"], image.aovs["ka"])


def test_ambient_occlusion_is_a_half_along_a_crease(tmp_path):
    """Floor points beside a perpendicular wall see half their cosine-weighted hemisphere
    blocked, and less the farther they are from it."""
    scene = _crease_scene(tmp_path, 2.0, WALL)
    image = pk.render(scene, "local_ao", spp=256, seed=0)
    ao = image.aovs["ao"][..., 0].mean(axis=0)  # per column: x from -1 to 1
    x = np.linspace(-1, 1, 32, endpoint=False) + 1 / 32
    beside = (x > 0) & (x < 0.07)  # the column next to the wall, on its lit side
    assert ao[beside].mean() == pytest.approx(0.5, abs=0.04)
    assert np.all(np.diff(ao[x > 0]) > -0.03)  # rising away from the wall (noise aside)
    assert ao[x > 0][-1] > ao[beside].mean() + 0.1
    # the AO ambient never exceeds the constant one
    constant = pk.render(scene, "local", spp=4, seed=0).aovs["ambient"]
    assert (image.aovs["ambient"] <= constant + 1e-7).all()
