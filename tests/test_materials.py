"""Any Mitsuba scene, with its own BSDFs or with Phong stand-ins for them."""

from __future__ import annotations

import dataclasses
import json
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT, scene_xml

import phongkit as pk
from phongkit import metrics
from phongkit.cli import main
from phongkit.errors import PhongkitError, PhongkitWarning
from phongkit.exr import write_exr
from phongkit.materials import NO_STAND_IN, Conversion, exponent_from_roughness, replace_materials
from phongkit.raster.context import gl_available
from phongkit.scenes import _resolving_relative_to  # the resolver load_scene uses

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


def test_a_bsdf_without_stand_in_is_kept_with_one_warning(independent_scene, tmp_path, capsys):
    """A scene with one glass object still runs: the glass is glass in both renders."""
    path = independent_scene('<shape type="sphere"><point name="center" value="0, 0.3, 1"/>'
                             '<float name="radius" value="0.3"/>'
                             '<bsdf type="dielectric" id="glass"/></shape>')
    with pytest.raises(SystemExit) as info:
        main(["compare", str(path), "--materials", "phong", "--res", "16x12", "--spp", "1",
              "--global-spp", "4", "-q", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 0, err
    assert len(err.splitlines()) == 1 and "warning" in err
    assert "'glass' (dielectric)" in err and "materials.kept" in err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["materials"]["mode"] == "phong"
    assert metrics["materials"]["kept"] == [
        {"id": "glass", "type": "dielectric", "why": NO_STAND_IN["dielectric"]}]
    with pytest.warns(PhongkitWarning):
        scene = pk.load_scene(path, materials="phong")
    kinds = sorted(type(shape.bsdf()).__name__ for shape in scene.mi_scene.shapes())
    assert kinds == ["BSDF"] + ["PhongBSDF"] * 4  # the glass (Mitsuba's own), the rest phong


# ----------------------------------------------------------------------
#  Wrappers keep themselves around the stand-ins of what they wrap
# ----------------------------------------------------------------------

PLASTIC = '<bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.2, 0.4, 0.6"/></bsdf>'
NORMALMAP = ('<bsdf type="normalmap"><texture name="normalmap" type="bitmap">'
             '<string name="filename" value="flat.exr"/><boolean name="raw" value="true"/>'
             '</texture>{}</bsdf>')


def convert(body: str) -> tuple[ET.Element, Conversion]:
    root = ET.fromstring(f'<scene version="3.0.0">{body}</scene>')
    return root, replace_materials(root, "test.xml")


def shape_of(element: ET.Element) -> object:
    """A BSDF element as (type, [nested ...]): what the conversion made of it."""
    nested = [shape_of(c) for c in element if c.tag == "bsdf"]
    return (element.get("type"), nested) if nested else element.get("type")


@pytest.mark.parametrize(("body", "expected"), [
    (NORMALMAP.format(PLASTIC), ("normalmap", ["phong"])),
    ('<bsdf type="bumpmap"><texture type="checkerboard"/>' + PLASTIC + "</bsdf>",
     ("bumpmap", ["phong"])),
    ('<bsdf type="mask"><float name="opacity" value="0.5"/><bsdf type="diffuse"/></bsdf>',
     ("mask", ["phong"])),
    ('<bsdf type="blendbsdf"><float name="weight" value="0.3"/><bsdf type="diffuse"/>'
     '<bsdf type="roughconductor"/></bsdf>', ("blendbsdf", ["phong", "phong"])),
    ('<bsdf type="twosided"><bsdf type="diffuse"/><bsdf type="roughplastic"/></bsdf>',
     ("twosided", ["phong", "phong"])),
    ('<bsdf type="twosided">' + NORMALMAP.format(PLASTIC) + "</bsdf>",
     ("twosided", [("normalmap", ["phong"])])),
    # two deep, with a BSDF without stand-in inside
    ('<bsdf type="twosided"><bsdf type="blendbsdf"><float name="weight" value="0.5"/>'
     + NORMALMAP.format(PLASTIC) + '<bsdf type="roughdielectric" id="frost"/></bsdf></bsdf>',
     ("twosided", [("blendbsdf", [("normalmap", ["phong"]), "roughdielectric"])])),
])
def test_wrappers_wrap_the_stand_ins(body, expected):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        root, conversion = convert(f'<shape type="sphere">{body}</shape>')
    assert len(caught) == ("frost" in body)  # one line for the kept BSDF
    assert shape_of(root.find("shape/bsdf")) == expected
    assert conversion.kept == ([{"id": "frost", "type": "roughdielectric",
                                 "why": NO_STAND_IN["roughdielectric"]}]
                               if "frost" in body else [])


def test_twosided_around_one_bsdf_is_a_twosided_phong():
    root, _ = convert('<bsdf type="twosided" id="floor">' + PLASTIC + "</bsdf>")
    bsdf = root.find("bsdf")
    assert bsdf.get("type") == "phong" and bsdf.get("id") == "floor"
    assert [c.get("value") for c in bsdf if c.get("name") == "twosided"] == ["true"]


def test_included_bsdfs_are_converted(tmp_path):
    (tmp_path / "materials.xml").write_text(
        '<scene version="3.0.0"><bsdf type="roughplastic" id="shiny"/>'
        '<bsdf type="dielectric" id="glass"/></scene>')
    path = tmp_path / "scene.xml"
    path.write_text(scene_xml(FLOOR_AND_BOX.replace(
        '<bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf>',
        '<ref id="shiny"/>') + '<include filename="$lib"/><default name="lib" '
        'value="materials.xml"/><shape type="sphere"><ref id="glass"/></shape>'
        + POINT.format(id="key", pos="1, 2, 1", I=5), res=8, spp=1))
    with pytest.warns(PhongkitWarning, match="'glass' \\(dielectric\\)"):
        scene = pk.load_scene(path, materials="phong")
    names = sorted(type(shape.bsdf()).__name__ for shape in scene.mi_scene.shapes())
    assert names.count("PhongBSDF") == 2 and len(names) == 3
    assert [k["id"] for k in scene.materials_kept] == ["glass"]
    # the included file is part of the content hash
    before = scene.content_hash
    (tmp_path / "materials.xml").write_text(
        '<scene version="3.0.0"><bsdf type="roughplastic" id="shiny">'
        '<float name="alpha" value="0.3"/></bsdf><bsdf type="dielectric" id="glass"/></scene>')
    with pytest.warns(PhongkitWarning):
        assert pk.load_scene(path, materials="phong").content_hash != before


def test_an_included_file_of_an_older_version_is_refused(tmp_path):
    (tmp_path / "old.xml").write_text('<scene version="2.1.0"><bsdf type="diffuse" '
                                      'id="white"/></scene>')
    root = ET.fromstring('<scene version="3.0.0"><include filename="old.xml"/></scene>')
    with _resolving_relative_to(tmp_path), pytest.raises(PhongkitError, match="old.xml is a Mitsuba "
                                               "2.1.0 file.*--materials original"):
        replace_materials(root, "scene.xml")




# ----------------------------------------------------------------------
#  local_phong through wrappers: the terms of the phong BSDFs inside
# ----------------------------------------------------------------------

def phong(kd: float, ks: float, exponent: float = 20, ka: float | None = None) -> str:
    ambient = "" if ka is None else f'<rgb name="ambient_reflectance" value="{ka}"/>'
    return (f'<bsdf type="phong"><rgb name="diffuse_reflectance" value="{kd}"/>'
            f'<rgb name="specular_reflectance" value="{ks}"/>'
            f'<float name="exponent" value="{exponent}"/>{ambient}</bsdf>')


def floor_scene(tmp_path, bsdf: str, name: str, form: str = "classic") -> pk.Scene:
    """A floor of ``bsdf`` under a point light, seen from above at an angle."""
    write_exr(tmp_path / "flat.exr", np.broadcast_to(np.float32([0.5, 0.5, 1]), (4, 4, 3)))
    body = ('<shape type="rectangle"><transform name="to_world"><scale value="2"/>'
            f'<rotate x="1" angle="-90"/></transform>{bsdf}</shape>'
            + POINT.format(id="key", pos="0.3, 1, -0.4", I=3))
    integrator = ('<integrator type="local_phong"><string name="form" value="' + form
                  + '"/><rgb name="ambient" value="0.1"/></integrator>')
    path = tmp_path / f"{name}.xml"
    path.write_text(scene_xml(body, res=16, spp=1, integrator=integrator,
                              origin="0, 1.5, 1.5", target="0, 0, 0"))
    return pk.load_scene(path)


LOCAL_AOVS = {"aovs": "terms"}


def local_terms(scene: pk.Scene) -> dict[str, np.ndarray]:
    image = pk.render(scene, "local", options=LOCAL_AOVS)
    return {"image": image.rgb, **{k: image.aovs[k] for k in ("ambient", "diffuse",
                                                               "specular")}}


def test_classic_terms_through_a_blend_are_the_blend_of_the_terms(tmp_path):
    a, b, w = phong(0.5, 0.3, 10, ka=0.2), phong(0.1, 0.6, 50, ka=0.9), 0.3
    blend = (f'<bsdf type="blendbsdf"><float name="weight" value="{w}"/>{a}{b}</bsdf>')
    terms_a, terms_b, mixed = (local_terms(floor_scene(tmp_path, bsdf, name)) for bsdf, name
                               in ((a, "a"), (b, "b"), (blend, "blend")))
    assert terms_a["specular"].max() > 0.01 and terms_b["specular"].max() > 0.01
    for key in mixed:
        np.testing.assert_allclose(mixed[key], (1 - w) * terms_a[key] + w * terms_b[key],
                                   rtol=1e-5, atol=1e-7, err_msg=key)


@pytest.mark.parametrize("wrapper", [NORMALMAP, '<bsdf type="twosided">{}</bsdf>',
                                     '<bsdf type="bumpmap"><texture type="bitmap">'
                                     '<string name="filename" value="flat.exr"/></texture>'
                                     '{}</bsdf>'])
@pytest.mark.parametrize("form", ["classic", "physical", "flat"])
def test_a_wrapper_that_changes_nothing_changes_no_term(tmp_path, wrapper, form):
    """A flat normal map, a constant bump map, a twosided seen from the front: the terms of
    the phong inside, its highlight and ambient reflectance included."""
    inner = phong(0.4, 0.5, 30, ka=0.8)
    bare = local_terms(floor_scene(tmp_path, inner, "bare", form))
    wrapped = local_terms(floor_scene(tmp_path, wrapper.format(inner), "wrapped", form))
    if form != "flat":
        assert bare["specular"].max() > 0.01
    for key in bare:
        np.testing.assert_allclose(wrapped[key], bare[key], rtol=1e-5, atol=1e-7,
                                   err_msg=key)


def test_mask_scales_the_terms_by_its_opacity(tmp_path):
    inner = phong(0.4, 0.5, 30)
    bare = local_terms(floor_scene(tmp_path, inner, "bare"))
    masked = local_terms(floor_scene(
        tmp_path, f'<bsdf type="mask"><float name="opacity" value="0.25"/>{inner}</bsdf>',
        "masked"))
    for key in ("diffuse", "specular"):
        np.testing.assert_allclose(masked[key], 0.25 * bare[key], rtol=1e-5, atol=1e-7)


def test_local_shadowed_through_wrappers_is_still_path_at_depth_2(tmp_path):
    """The physical form evaluates the wrapper as Mitsuba does: bitwise path at
    max_depth=2 for one point light, nested two deep."""
    bsdf = ('<bsdf type="twosided"><bsdf type="blendbsdf"><float name="weight" value="0.4"/>'
            + NORMALMAP.format(phong(0.4, 0.5, 30)) + phong(0.7, 0.1) + "</bsdf></bsdf>")
    scene = floor_scene(tmp_path, bsdf, "nested", form="physical")
    shadowed = pk.render(scene, "local_shadowed", spp=2).rgb
    path = pk.render(scene, "path", spp=2, options={"max_depth": 2}).rgb
    assert shadowed.max() > 0.01
    np.testing.assert_array_equal(shadowed, path)


def test_under_a_mask_the_local_check_is_mitsuba_direct_not_path(tmp_path):
    """A floor under a half-opaque mask over one point light. Mitsuba's path at
    max_depth=2 drops the samples whose first bounce passed through the mask (and then
    saw nothing), so it is darker than the direct light on about half the samples; its
    ``direct`` integrator with one emitter sample is the local model sample by sample, and
    the validation of a comparison says it used it."""
    from phongkit.validation import validate_local

    scene = floor_scene(tmp_path, '<bsdf type="mask"><float name="opacity" value="0.5"/>'
                        + phong(0.6, 0.3, 20) + "</bsdf>", "masked", form="physical")
    shadowed = pk.render(scene, "local_shadowed", spp=4, seed=1)
    path = pk.render(scene, "path", spp=4, seed=1, options={"max_depth": 2}).rgb
    direct = pk.render(scene, "mitsuba_direct", spp=4, seed=1).rgb
    lit = shadowed.rgb.max(axis=-1) > 0.01
    assert lit.mean() > 0.5
    assert (path[lit] < shadowed.rgb[lit]).any(axis=-1).mean() > 0.3  # path drops samples
    np.testing.assert_array_equal(shadowed.rgb, direct)
    check = validate_local(scene, "physical", shadowed, shadowed, seed=1)
    assert check["passed"] and "Mitsuba direct" in check["method"]
    assert "mask" in check["method"].lower()


def test_under_a_mask_with_two_lights_the_z_test_holds_local_to_mitsuba_direct():
    """With two lights the local check is a z-test. The reference's direct keeps path's
    rule (a camera path through the mask that then escapes to the sky returns 0), so
    against it the local model fails at 1024 spp; against Mitsuba's direct (independent
    seed, variances from rgb_moments) it passes, and a local model 3 % too bright fails."""
    from phongkit.validation import validate_local

    scene = pk.load_scene(Path(__file__).parent / "corpus" / "wrap_mask_two_lights.xml",
                          res=32)
    comparison = pk.compare(scene, spp=1024, global_spp=1024)
    check = comparison.metrics["validation"]["local_shadowed_vs_direct"]
    assert check["passed"] and "z-test against Mitsuba direct" in check["method"]
    shadowed, direct = comparison.images["local_shadowed"], comparison.images["direct"]
    assert not metrics.z_test(shadowed.rgb, direct.rgb, shadowed.variance, direct.variance,
                              dof=1023).passed
    brighter = dataclasses.replace(shadowed, rgb=shadowed.rgb * np.float32(1.03))
    assert not validate_local(scene, "physical", brighter, direct, seed=0)["passed"]


def test_without_a_null_component_mitsuba_direct_is_path_at_depth_2(tmp_path):
    """Why the switch changes nothing elsewhere: the two Mitsuba integrators agree."""
    scene = floor_scene(tmp_path, phong(0.6, 0.3, 20), "plain", form="physical")
    assert scene.null_bsdfs == []
    path = pk.render(scene, "path", spp=4, seed=1, options={"max_depth": 2}).rgb
    np.testing.assert_array_equal(pk.render(scene, "mitsuba_direct", spp=4, seed=1).rgb,
                                  path)


def test_roughness_mapping():
    assert exponent_from_roughness(0.1) == pytest.approx(198.0)
    assert exponent_from_roughness(1.0) == 1.0
    assert exponent_from_roughness(1e-4) == 10000.0
