"""The pipeline model: the scene rasterised with OpenGL shaders (docs/design.md 3.7).

Runs on Mesa's llvmpipe through EGL (no GPU needed); where no EGL context can be made
every test here but the one that checks that refusal is skipped with the reason.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import AREA, FLOOR_AND_BOX, POINT, SPOT, SUN

import phongkit as pk
from phongkit.cli import main
from phongkit.raster.context import gl_available

AVAILABLE, REASON = gl_available()
needs_gl = pytest.mark.skipif(not AVAILABLE, reason=REASON)

SHADERS = Path(pk.__file__).parent / "raster" / "shaders"
LIGHT = POINT.format(id="key", pos="1.5, 3, 2", I="12")
#: One sphere on a floor, lit from the upper left (the lecture's sphere).
SPHERE = """
  <shape type="sphere"><point name="center" value="0, 0.8, 0"/><float name="radius" value="0.8"/>
    <bsdf type="phong"><rgb name="diffuse_reflectance" value="0.7, 0.2, 0.15"/>
      <rgb name="specular_reflectance" value="0.25"/><float name="exponent" value="30"/></bsdf>
  </shape>"""
AMBIENT = """<integrator type="local_phong"><rgb name="ambient" value="0.1"/></integrator>"""
CLASSIC = """<integrator type="local_phong"><string name="form" value="classic"/>
  <rgb name="ambient" value="0.05"/><float name="kc" value="1"/><float name="kq" value="0.2"/>
</integrator>"""


def raster(scene, **options):
    return pk.render(scene, "raster", **options)


# ----------------------------------------------------------------------
#  The camera: GL's fragments are Mitsuba's pixel centres
# ----------------------------------------------------------------------

@needs_gl
@pytest.mark.parametrize("width, height, ortho", [(48, 32, False), (32, 48, False),
                                                  (40, 40, True)])
def test_fragments_sit_at_mitsubas_pixel_centres(make_scene, width, height, ortho):
    import mitsuba as mi

    from phongkit.raster.validation import interior_mask
    from phongkit.rendering import pixel_centre_sensor

    path = make_scene(FLOOR_AND_BOX + LIGHT)
    if ortho:
        text = path.read_text().replace('<sensor type="perspective">\n    <float name="fov" '
                                        'value="45"/>', '<sensor type="orthographic">')
        text = text.replace('<lookat', '<scale value="2.5"/><lookat')
        path.write_text(text)
    scene = pk.load_scene(path, res=(width, height))
    image = raster(scene, validate=False)
    mitsuba = np.asarray(mi.render(scene.mi_scene, sensor=pixel_centre_sensor(scene), spp=1,
                                   integrator=mi.load_dict({"type": "aov",
                                                            "aovs": "p:position"})))[..., -3:]
    gl = image.frame.targets["position"][..., :3]
    inside = interior_mask(image.frame.targets["ids"])
    assert inside.sum() > 0.3 * width * height
    # one pixel's width on the surface: the camera's footprint at that distance
    if ortho:
        pixel = 2 * 2.5 / width * np.ones(inside.shape)
    else:
        eye = np.array([0, 2.5, 4.0])
        pixel = np.linalg.norm(mitsuba - eye, axis=-1) * 2 * math.tan(math.radians(45) / 2) \
            / width
    error = np.linalg.norm(gl - mitsuba, axis=-1) / pixel
    assert error[inside].max() < 2e-3, error[inside].max()


# ----------------------------------------------------------------------
#  Phong shading is local_phong, per fragment
# ----------------------------------------------------------------------

@needs_gl
@pytest.mark.parametrize("scene_name", ["cornell_box", "cornell_box_area", "scattering",
                                        "teapots"])
def test_phong_shading_agrees_with_local_phong_on_mesh_interiors(scene_name):
    image = raster(pk.load_scene(scene_name, res=48))
    report = image.validation
    assert report["passed"] is True, report
    assert report["max_rel_error_meshes"] < 1e-4
    assert report["interior_pixels"] > 500
    assert image.aovs.keys() == {"ambient", "diffuse", "specular", "emission"}
    total = image.aovs["emission"] + image.aovs["ambient"] + image.aovs["diffuse"] + \
        image.aovs["specular"]
    np.testing.assert_allclose(total, image.rgb, rtol=1e-5, atol=1e-6)


@needs_gl
@pytest.mark.parametrize("body, integrator", [
    (FLOOR_AND_BOX + SPOT + LIGHT, CLASSIC),            # the classic form, kc/kq, a spot
    (FLOOR_AND_BOX + SUN + AREA, ""),                   # directional and area lights
])
def test_forms_and_lights_agree(make_scene, body, integrator):
    scene = pk.load_scene(make_scene(body, integrator=integrator, res=48))
    report = raster(scene).validation
    assert report["passed"] is True, report


#: A Blinn-lobed cube and a two-sided phong card seen from its back.
BLINN_AND_TWO_SIDED = """
  <shape type="cube">
    <transform name="to_world"><scale value="0.3"/><translate x="-0.8" y="0.3"/></transform>
    <bsdf type="phong"><rgb name="diffuse_reflectance" value="0.3, 0.5, 0.6"/>
      <rgb name="specular_reflectance" value="0.3"/><float name="exponent" value="25"/>
      <string name="lobe" value="blinn"/></bsdf>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="0.5"/><rotate y="1" angle="180"/>
      <translate x="0.9" y="0.7" z="0.5"/></transform>
    <bsdf type="phong"><rgb name="diffuse_reflectance" value="0.8, 0.3, 0.2"/>
      <rgb name="specular_reflectance" value="0.15"/><boolean name="twosided" value="true"/></bsdf>
  </shape>"""


@needs_gl
@pytest.mark.parametrize("form", ["physical", "classic"])
def test_blinn_two_sided_and_per_light_overrides_agree(make_scene, form):
    integrator = (f'<integrator type="local_phong"><string name="form" value="{form}"/>'
                  '<rgb name="ambient" value="0.03"/>'
                  + ('<rgb name="Is_key" value="30"/><rgb name="Id_key" value="6"/>'
                     if form == "classic" else "") + "</integrator>")
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + BLINN_AND_TWO_SIDED + LIGHT, res=48,
                                     integrator=integrator))
    image = raster(scene)
    assert image.validation["passed"] is True, image.validation
    card = image.frame.targets["ids"][..., 0] == 4  # the card's back faces the camera
    assert card.sum() > 20 and image.aovs["diffuse"][card].mean() > 0.01


@needs_gl
def test_flat_form_is_exactly_kd(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, res=32, integrator=(
        '<integrator type="local_phong"><string name="form" value="flat"/></integrator>')))
    report = raster(scene).validation
    assert report["max_rel_error_meshes"] == 0.0


# ----------------------------------------------------------------------
#  Tessellation: the sphere built from many polygons
# ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def sphere_scene(tmp_path_factory):
    from conftest import scene_xml

    path = tmp_path_factory.mktemp("sphere") / "sphere.xml"
    path.write_text(scene_xml(SPHERE + POINT.format(id="key", pos="-3, 4, 4", I="40"),
                              res=64, origin="0, 1, 4", target="0, 0.8, 0", fov=35,
                              integrator=AMBIENT))
    return pk.load_scene(path)


@needs_gl
def test_sphere_converges_with_tessellation(sphere_scene):
    errors = [raster(sphere_scene, tessellation=n).validation["max_rel_error_tessellated"]
              for n in (16, 32, 64, 128)]
    assert all(e is not None for e in errors)
    assert all(a > 2 * b for a, b in zip(errors, errors[1:])), errors  # ~4x per doubling
    assert errors[-1] < 0.02, errors


@needs_gl
def test_gouraud_and_flat_differences_shrink_with_tessellation(sphere_scene):
    reference = pk.render(sphere_scene, "local", pixel_centre=True,
                          options={"area_lights": "point"}).rgb

    def mean_error(shading, n):
        image = raster(sphere_scene, shading=shading, tessellation=n, validate=False)
        sphere = image.frame.targets["ids"][..., 0] == 1
        return float(np.abs(image.rgb - reference)[sphere].mean())

    for shading in ("gouraud", "flat"):
        errors = [mean_error(shading, n) for n in (8, 16, 32, 64)]
        assert all(a > 1.3 * b for a, b in zip(errors, errors[1:])), (shading, errors)
    # and at each tessellation flat is further off than Gouraud, Gouraud than Phong
    flat, gouraud, phong = (mean_error(s, 16) for s in ("flat", "gouraud", "phong"))
    assert flat > gouraud > phong


@needs_gl
def test_three_shadings_look_different(sphere_scene):
    images = {s: raster(sphere_scene, shading=s, tessellation=16, validate=False).rgb
              for s in ("flat", "gouraud", "phong")}
    sphere = images["phong"].sum(-1) > 0
    for a, b in (("flat", "gouraud"), ("gouraud", "phong")):
        assert np.abs(images[a] - images[b])[sphere].mean() > 1e-3


# ----------------------------------------------------------------------
#  Shadow maps against shadow rays
# ----------------------------------------------------------------------

@needs_gl
def test_shadow_map_agrees_with_shadow_rays():
    image = raster(pk.load_scene("cornell_box", res=160), shadows=True)
    shadows = image.validation["shadows"]
    assert shadows["lit_pixel_lights"] >= 10000
    assert shadows["agreement"] >= 0.999 and shadows["passed"] is True, shadows
    assert image.validation["passed"] is True
    # shadows darken: the shadowed frame is the unshadowed one minus the occluded light
    unshadowed = raster(pk.load_scene("cornell_box", res=160), validate=False)
    assert (image.rgb <= unshadowed.rgb + 1e-6).all()
    assert image.rgb.mean() < 0.99 * unshadowed.rgb.mean()


@needs_gl
def test_directional_shadow_map_is_reported(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + SUN, res=64))
    shadows = raster(scene, shadows=True).validation["shadows"]
    assert shadows["checked"] and shadows["agreement"] > 0.99, shadows


# ----------------------------------------------------------------------
#  What the pipeline cannot draw
# ----------------------------------------------------------------------

@needs_gl
@pytest.mark.parametrize("extra, message", [
    ('<emitter type="constant"><rgb name="radiance" value="1"/></emitter>',
     "cannot draw light #1: it is a ConstantBackgroundEmitter"),
    ('<shape type="linearcurve" id="hair"><string name="filename" value="curve.txt"/></shape>',
     "cannot draw shape 'hair': it is a LinearCurve"),
    ('<shape type="sphere" id="copper"><bsdf type="roughconductor"/></shape>',
     "shape 'copper' has a RoughConductor BSDF"),
])
def test_undrawable_scenes_are_refused_by_name(make_scene, tmp_path, extra, message):
    (tmp_path / "curve.txt").write_text("0 0 0 0.05\n0 1 0 0.05\n")
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT + extra))
    with pytest.raises(pk.PhongkitError) as info:
        raster(scene)
    assert message in str(info.value) and "\n" not in str(info.value)


@needs_gl
def test_materials_phong_draws_the_stand_ins(make_scene):
    path = make_scene(FLOOR_AND_BOX + LIGHT + '<shape type="sphere"><point name="center" '
                      'value="1, 0.5, 0"/><float name="radius" value="0.4"/><bsdf '
                      'type="roughconductor"/></shape>')
    assert raster(pk.load_scene(path, materials="phong")).validation["passed"] is True


def test_no_egl_context_is_one_line_with_the_fix(make_scene, capsys, monkeypatch):
    from phongkit.raster import context

    monkeypatch.setattr(context, "_context", None)
    monkeypatch.setattr(context, "_failure", "-t raster cannot create an OpenGL context "
                        "through EGL (test); " + context.INSTALL_HINT)
    with pytest.raises(SystemExit) as info:
        main(["render", str(make_scene(FLOOR_AND_BOX + LIGHT)), "-t", "raster"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1
    assert "apt-get install -y libegl1 libgl1-mesa-dri" in err


def test_import_phongkit_loads_no_gl():
    code = ("import sys, phongkit, phongkit.raster, phongkit.raster.context\n"
            "assert 'moderngl' not in sys.modules and 'mitsuba' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


# ----------------------------------------------------------------------
#  The command line and the EXR
# ----------------------------------------------------------------------

@needs_gl
def test_cli_writes_the_local_layout_with_provenance(make_scene, tmp_path, capsys):
    from phongkit.exr import read_exr

    out = tmp_path / "frame.exr"
    with pytest.raises(SystemExit) as info:
        main(["render", str(make_scene(FLOOR_AND_BOX + LIGHT)), "-t", "raster", "--shading",
              "gouraud", "--shadows", "--tessellation", "24", "--shadow-map", "256", "-o",
              str(out)])
    assert info.value.code == 0
    assert "not judged" in capsys.readouterr().out  # Gouraud's error is reported, not judged
    image = read_exr(out)
    assert set(image.aovs) >= {"ambient", "diffuse", "specular", "emission"}
    attributes = image.attributes
    assert "llvmpipe" in attributes["raster_renderer"] or attributes["raster_renderer"]
    assert (attributes["raster_shading"], attributes["raster_tessellation"],
            attributes["raster_shadow_map"]) == ("gouraud", 24, 256)
    assert '"passed": null' in attributes["raster_validation"]


@needs_gl
@pytest.mark.parametrize("args, message", [
    (["-t", "local", "--shading", "flat"], "options of -t raster only"),
    (["-t", "raster", "--spp", "4"], "takes no --max-depth or --spp"),
    (["-t", "raster", "--tessellation", "2"], "tessellation must be 3 to"),
])
def test_cli_refuses_options_that_do_not_apply(make_scene, tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as info:
        main(["render", str(make_scene(FLOOR_AND_BOX + LIGHT)), *args, "-o",
              str(tmp_path / "x.exr")])
    err = capsys.readouterr().err
    assert info.value.code == 2 and message in err


def test_pixel_centre_render_does_not_depend_on_the_seed(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, res=16))
    a = pk.render(scene, "local", pixel_centre=True, seed=1)
    b = pk.render(scene, "local", pixel_centre=True, seed=2)
    assert a.spp == 1 and np.array_equal(a.rgb, b.rgb)


# ----------------------------------------------------------------------
#  User shaders: the example passes, four classic mistakes fail, each with its hint
# ----------------------------------------------------------------------

EXAMPLE = (SHADERS / "example_phong.frag").read_text()
MISTAKES = {
    "missing_pi": (EXAMPLE.replace("kd / PI", "kd"), "kd / pi"),
    "r_reflected_wrong_way": (EXAMPLE.replace("reflect(-l, n)", "reflect(l, n)"),
                              "r = 2 (n.l) n - l"),
    "max_dropped": (EXAMPLE.replace("if (n_dot_v <= 0.0 || n_dot_l <= 0.0)", "if (false)")
                    .replace("max(dot(r, v), 0.0)", "dot(r, v)"), "max(0, r.v)"),
    "srgb_output": (EXAMPLE.replace("radiance = vec4(L, 1.0);",
                                    "radiance = vec4(pow(L, vec3(1.0 / 2.2)), 1.0);"),
                    "sRGB-encoded"),
}


@pytest.fixture(scope="module")
def cornell():
    return pk.load_scene("cornell_box", res=40)


@needs_gl
def test_example_shader_passes(cornell, phongkit_shader):
    check = phongkit_shader(cornell, SHADERS / "example_phong.frag")
    assert check.passed and check.exit_code == 0 and check.verdict.startswith("PASS")


@needs_gl
@pytest.mark.parametrize("mistake", sorted(MISTAKES))
def test_wrong_shaders_fail_with_a_readable_verdict(cornell, tmp_path, mistake):
    from phongkit.raster.user_shader import check_shader

    source, hint = MISTAKES[mistake]
    assert source != EXAMPLE
    shader = tmp_path / f"{mistake}.frag"
    shader.write_text(source)
    check = check_shader(cornell, shader, output_dir=tmp_path / "diff")
    assert not check.passed and check.exit_code == 2
    assert check.verdict.startswith(f"FAILURE: shader {mistake}.frag")
    assert any(hint in h for h in check.hints), check.verdict
    assert (tmp_path / "diff" / "difference.exr").is_file()


@needs_gl
def test_cli_shader_uses_diffs_exit_codes(tmp_path, capsys):
    shader = tmp_path / "missing_pi.frag"
    shader.write_text(MISTAKES["missing_pi"][0])
    for path, code in ((SHADERS / "example_phong.frag", 0), (shader, 2)):
        with pytest.raises(SystemExit) as info:
            main(["render", "cornell_box", "-t", "raster", "--res", "24", "--shader",
                  str(path), "-o", str(tmp_path / "out.exr")])
        assert info.value.code == code
    assert "hint: about pi times too much diffuse light" in capsys.readouterr().out


@needs_gl
def test_shader_that_does_not_compile_is_one_line(tmp_path, capsys):
    shader = tmp_path / "broken.frag"
    shader.write_text("void main() { radiance = vec4(oops, 1.0); }\n")
    with pytest.raises(SystemExit) as info:
        main(["render", "cornell_box", "-t", "raster", "--res", "16", "--shader", str(shader),
              "-o", str(tmp_path / "out.exr")])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and "oops" in err
