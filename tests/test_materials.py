"""Any Mitsuba scene, with its own BSDFs or with Phong stand-ins for them."""

from __future__ import annotations

import numpy as np
import pytest

import phongkit as pk
from phongkit.cli import main
from phongkit.exr import write_exr
from phongkit.materials import exponent_from_roughness
from phongkit.raster.context import gl_available

OBJ_QUAD = """# a unit quad in the xz plane, facing +y
v -1 0 -1
v 1 0 -1
v 1 0 1
v -1 0 1
vn 0 1 0
f 1//1 4//1 3//1
f 1//1 3//1 2//1
"""

#: A scene as a Mitsuba user would write it, knowing nothing of phongkit.
INDEPENDENT = """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="6"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="50"/>
    <transform name="to_world"><lookat origin="0, 2, 4" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/>
      <rfilter type="gaussian"/></film>
    <sampler type="independent"><integer name="sample_count" value="8"/></sampler>
  </sensor>
  <bsdf type="twosided" id="floor_material">
    <bsdf type="diffuse">
      <spectrum name="reflectance" value="400:0.2, 500:0.5, 600:0.7, 700:0.8"/>
    </bsdf>
  </bsdf>
  <shape type="obj">
    <string name="filename" value="meshes/quad.obj"/>
    <transform name="to_world"><scale value="3"/></transform>
    <ref id="floor_material"/>
  </shape>
  <shape type="sphere">
    <point name="center" value="-0.6, 0.5, 0"/><float name="radius" value="0.5"/>
    <bsdf type="roughconductor"><string name="material" value="Cu"/>
      <float name="alpha" value="0.2"/></bsdf>
  </shape>
  <shape type="sphere">
    <point name="center" value="0.7, 0.4, 0.3"/><float name="radius" value="0.4"/>
    <bsdf type="roughplastic"><rgb name="diffuse_reflectance" value="0.1, 0.3, 0.7"/></bsdf>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="0.5"/><rotate x="1" angle="90"/><translate y="2.5"/></transform>
    <emitter type="area"><rgb name="radiance" value="10"/></emitter>
  </shape>
  {extra}
</scene>"""


@pytest.fixture
def independent_scene(tmp_path):
    def make(extra: str = "") -> str:
        (tmp_path / "meshes").mkdir(exist_ok=True)
        (tmp_path / "meshes" / "quad.obj").write_text(OBJ_QUAD)
        path = tmp_path / "independent.xml"
        path.write_text(INDEPENDENT.format(extra=extra))
        return path

    return make


@pytest.mark.parametrize("materials", ["original", "phong"])
def test_independent_scene_renders_with_every_technique(independent_scene, materials):
    scene = pk.load_scene(independent_scene(), materials=materials)
    assert scene.rfilter == "gaussian"  # the file asked for it
    for technique in pk.TECHNIQUES:
        if technique == "raster" and (materials == "original" or not gl_available()[0]):
            continue  # no shader for a conductor (tests/test_raster.py checks the refusal)
        rgb = pk.render(scene, technique, spp=4).rgb
        assert rgb.shape == (24, 32, 3) and np.isfinite(rgb).all() and rgb.mean() > 0.01


def test_phong_stand_ins_look_like_the_originals(independent_scene):
    """Stand-ins keep each object's colour: copper stays reddish, the plastic blue."""
    original = pk.load_scene(independent_scene(), res=(64, 48))
    stand_in = pk.load_scene(independent_scene(), res=(64, 48), materials="phong")
    a = pk.render(original, "global", spp=32).rgb
    b = pk.render(stand_in, "global", spp=32).rgb
    assert 0.5 < b.mean() / a.mean() < 1.5
    # the blue plastic sphere is on the right, the copper one on the left
    for image in (a, b):
        right, left = image[20:32, 40:52].mean((0, 1)), image[20:32, 12:24].mean((0, 1))
        assert right[2] > right[0] and left[0] > left[2]


def test_environment_map_scene(independent_scene, tmp_path):
    sky = np.ones((16, 32, 3), np.float32) * np.array([0.3, 0.4, 0.6], np.float32)
    write_exr(tmp_path / "sky.exr", sky)
    scene = pk.load_scene(independent_scene('<emitter type="envmap"><string name="filename" '
                                            'value="sky.exr"/></emitter>'), materials="phong")
    for technique in ("local", "global"):
        assert pk.render(scene, technique, spp=4).rgb.mean() > 0.1


def test_unmappable_bsdf_is_a_clear_error(independent_scene, capsys):
    path = independent_scene('<shape type="sphere"><bsdf type="dielectric" id="glass"/></shape>')
    pk.load_scene(path)  # fine with its own materials
    with pytest.raises(SystemExit) as info:
        main(["compare", str(path), "--materials", "phong", "--spp", "1", "-q"])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and len(err.splitlines()) == 1
    assert "BSDF 'glass'" in err and "dielectric" in err and "--materials original" in err


def test_roughness_mapping():
    assert exponent_from_roughness(0.1) == pytest.approx(198.0)
    assert exponent_from_roughness(1.0) == 1.0
    assert exponent_from_roughness(1e-4) == 10000.0
