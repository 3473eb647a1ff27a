"""Scenes as users bring them (issue 17): any reconstruction filter, ``$parameters``,
participating media, plugins of other variants, several sensors, and a scene's own
``<integrator type="light_paths">``."""

from __future__ import annotations

import importlib
import json

import mitsuba as mi
import numpy as np
import pytest
from conftest import AREA, FLOOR_AND_BOX, POINT, SENSOR, run_cli, scene_xml

import phongkit as pk
from phongkit.errors import PhongkitError
from phongkit.exr import read_exr
from phongkit.validation import validate_light_paths, validate_local

LIGHT = POINT.format(id="key", pos="1, 3, 1", I="10")
FILTERS = ("gaussian", "tent", "lanczos", "mitchell", "catmullrom")
compare_module = importlib.import_module("phongkit.comparison")



def one_line_error(code: int, err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("phongkit: error: ")
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def with_filter(xml: str, name: str) -> str:
    return xml.replace("</film>", f'<rfilter type="{name}"/></film>')


def write(tmp_path, xml: str, name: str = "scene"):
    path = tmp_path / f"{name}.xml"
    path.write_text(xml)
    return path


# ----------------------------------------------------------------------
#  1. The bitwise validations do not depend on the film's filter
# ----------------------------------------------------------------------

@pytest.mark.parametrize("rfilter", FILTERS)
def test_bitwise_validations_pass_whatever_the_films_filter(tmp_path, rfilter):
    """Both identities are about per-sample radiance: on a box-filtered copy of the
    sensor they hold exactly, seed after seed. (Before, with the scene's own film, every
    filter failed one of the two checks at some of these 4 seeds at 64x64 and 2 threads,
    gaussian all 4: overlapping splats are added by atomics in a varying order.)"""
    xml = with_filter(scene_xml(FLOOR_AND_BOX + LIGHT, res=64, spp=4), rfilter)
    scene = pk.load_scene(write(tmp_path, xml))
    assert scene.rfilter == rfilter and scene.box_filtered().rfilter == "box"
    assert scene.box_filtered().mi_sensor.film().rfilter().radius() == pytest.approx(0.5)
    local_options = {"aovs": compare_module.LOCAL_AOVS}
    for seed in range(4):
        shadowed = pk.render(scene, "local_shadowed", spp=4, seed=seed, options=local_options)
        local = validate_local(scene, "physical", shadowed, shadowed, seed, local_options)
        paths = validate_light_paths(scene, seed, compare_module.reference_options(scene))
        for check in (local, paths):
            assert check["passed"] is True, check
            assert f"box-filtered copy of the scene's film (its filter is {rfilter}" \
                in check["method"]


def test_the_scenes_own_filter_still_makes_the_images(tmp_path):
    """Only the validations look through the box copy: the renders keep the gaussian."""
    xml = with_filter(scene_xml(FLOOR_AND_BOX + LIGHT, res=24, spp=4), "gaussian")
    scene = pk.load_scene(write(tmp_path, xml))
    assert "Gaussian" in str(scene.mi_sensor.film().rfilter())
    gaussian = pk.render(scene, "path", spp=4).rgb
    box = pk.render(scene.box_filtered(), "path", spp=4).rgb
    assert not np.allclose(gaussian, box, atol=1e-3)


def test_compare_on_a_gaussian_scene_passes_and_says_how(tmp_path, capsys):
    xml = with_filter(scene_xml(FLOOR_AND_BOX + LIGHT, res=32, spp=4), "gaussian")
    code, _, err = run_cli(["compare", str(write(tmp_path, xml)), "-o", str(tmp_path / "out"),
                            "--spp", "4", "--global-spp", "16", "--no-cache", "-q"], capsys)
    assert code == 0, err
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    for name in ("local_shadowed_vs_direct", "light_paths_vs_path"):
        assert m["validation"][name]["passed"] is True
        assert "box-filtered copy" in m["validation"][name]["method"]
    assert m["rfilter"] == "gaussian"


# ----------------------------------------------------------------------
#  2. Scene parameters, Mitsuba's -D
# ----------------------------------------------------------------------

PARAMETRIC = scene_xml(FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1", I="$power"),
                       res=16).replace('value="4"/></sampler>', 'value="$spp"/></sampler>')


def test_an_undefined_parameter_names_the_fix(tmp_path):
    path = write(tmp_path, PARAMETRIC)
    with pytest.raises(PhongkitError) as info:
        pk.load_scene(path, power=5)
    assert "$spp" in str(info.value) and "-D spp=VALUE" in str(info.value)
    # spp is load_scene's own sample count: the scene's $spp goes in params=
    assert "params={'spp': ...}" in str(info.value)
    with pytest.raises(PhongkitError, match=r"-D power=VALUE \(or load_scene\(\.\.\., power="):
        pk.load_scene(path, params={"spp": 2})


def test_parameters_without_a_default_are_accepted(tmp_path):
    scene = pk.load_scene(write(tmp_path, PARAMETRIC), power=5, params={"spp": 3})
    assert scene.spp == 3 and scene.params == {"power": "5", "spp": "3"}
    power = mi.traverse(scene.mi_scene.emitters()[0])["intensity.value"]
    assert np.allclose(np.asarray(power), 5)


def test_a_parameter_the_scene_does_not_have_is_refused(tmp_path):
    with pytest.raises(PhongkitError, match=r"no parameter 'powr'; its <default> parameters: "
                                            "none; without a <default>: spp, power"):
        pk.load_scene(write(tmp_path, PARAMETRIC), powr=5, params={"spp": 3})
    with pytest.raises(PhongkitError, match="given twice"):
        pk.load_scene(write(tmp_path, PARAMETRIC), power=5, params={"power": 3})


def test_a_parameter_used_in_an_include_is_accepted(tmp_path):
    (tmp_path / "light.xml").write_text(
        '<scene version="3.0.0">' + POINT.format(id="key", pos="1, 3, 1", I="$power") +
        "</scene>")
    xml = scene_xml(FLOOR_AND_BOX + '<include filename="light.xml"/>', res=16)
    scene = pk.load_scene(write(tmp_path, xml), power=2)
    assert len(scene.mi_scene.emitters()) == 1


def test_cli_defines_reach_the_scene_and_metrics_json(tmp_path, capsys):
    path = write(tmp_path, PARAMETRIC)
    code, _, err = run_cli(["render", str(path), "-t", "local", "-D", "power=4", "-D",
                            "spp=2", "-o", str(tmp_path / "a.exr")], capsys)
    assert code == 0, err
    assert read_exr(tmp_path / "a.exr").attributes["spp"] == 2
    code, _, err = run_cli(["render", str(path), "-t", "local", "-D", "spp=2",
                            "-o", str(tmp_path / "b.exr")], capsys)
    one_line_error(code, err, "$power", "-D power=VALUE")
    code, _, err = run_cli(["render", str(path), "-t", "local", "-D", "power",
                            "-o", str(tmp_path / "c.exr")], capsys)
    one_line_error(code, err, "-D power is not NAME=VALUE")
    code, _, err = run_cli(["compare", str(path), "-D", "power=4", "--define", "spp=2",
                            "--global-spp", "8", "--no-cache", "-q",
                            "-o", str(tmp_path / "out")], capsys)
    assert code == 0, err
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["scene_parameters"] == {"power": "4", "spp": "2"}
    assert m["spp"]["local"] == 2


def test_sweep_takes_defines_and_sensor_as_fixed_parameters(tmp_path, capsys, monkeypatch):
    sweep_module = importlib.import_module("phongkit.sweeps")
    seen = {}

    def fake_sweep(scenes, grid, **kwargs):
        seen.update(grid)
        return []

    monkeypatch.setattr(sweep_module, "sweep", fake_sweep)
    code, _, err = run_cli(["sweep", "scene.xml", "--param", "rho=0.2,0.4", "-D", "power=3",
                            "--sensor", "1", "-o", str(tmp_path / "sw"), "-q"], capsys)
    assert code == 0, err
    assert seen == {"rho": [0.2, 0.4], "power": ["3"], "sensor": [1]}
    code, _, err = run_cli(["sweep", "scene.xml", "-D", "spp=3", "-o", str(tmp_path / "sw")],
                           capsys)
    one_line_error(code, err, "-D spp=", "sweep")


# ----------------------------------------------------------------------
#  3. Participating media are refused
# ----------------------------------------------------------------------

GLASS_WITH_FOG = """
  <shape type="sphere"><bsdf type="dielectric"/>
    <medium type="homogeneous" name="interior" id="fog"><rgb name="albedo" value="0.8"/></medium>
  </shape>"""


def test_a_shape_with_a_medium_is_refused(tmp_path, capsys):
    path = write(tmp_path, scene_xml(FLOOR_AND_BOX + GLASS_WITH_FOG + LIGHT, res=16))
    code, _, err = run_cli(["compare", str(path), "-o", str(tmp_path / "out")], capsys)
    one_line_error(code, err, "participating medium (homogeneous 'fog', the interior of a "
                   "sphere)", "ignores media")
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_a_sensor_in_a_medium_is_refused(tmp_path):
    sensor = SENSOR.format(fov=45, origin="0, 2.5, 4", target="0, 0, 0", res=16, spp=4)
    sensor = sensor.replace('<float name="fov"', '<ref name="medium" id="air"/><float name="fov"')
    xml = ('<scene version="3.0.0"><medium type="homogeneous" id="air"/>' + sensor
           + FLOOR_AND_BOX + LIGHT + "</scene>")
    with pytest.raises(PhongkitError, match=r"medium \(homogeneous 'air', the medium of a "
                                            r"perspective\)"):
        pk.load_scene(write(tmp_path, xml))


# ----------------------------------------------------------------------
#  4. Variants
# ----------------------------------------------------------------------

@pytest.mark.parametrize(("swap", "variant"), [
    (('<scene version="3.0.0">', '<scene version="3.0.0"><integrator type="stokes">'
      '<integrator type="path"/></integrator>'), "llvm_ad_spectral_polarized"),
    (('<bsdf type="diffuse">', '<bsdf type="measured_polarized"><string name="filename" '
      'value="none.pbsdf"/></bsdf><bsdf type="diffuse">'), "llvm_ad_spectral_polarized"),
    (('<film type="hdrfilm">', '<film type="specfilm">'), "llvm_ad_spectral"),
])
def test_plugins_of_other_variants_name_the_variant(tmp_path, swap, variant):
    xml = scene_xml(FLOOR_AND_BOX + LIGHT, res=16).replace(*swap)
    with pytest.raises(PhongkitError) as info:
        pk.load_scene(write(tmp_path, xml))
    message = str(info.value)
    assert "\n" not in message and variant in message and "llvm_ad_rgb" in message, message


def test_spectral_variants_are_refused_in_one_line(tmp_path):
    """local_phong, the phong BSDF and light_paths are written for Color3f: phongkit
    refuses llvm_ad_spectral rather than run a half-tested path (the active variant
    stays)."""
    before = mi.variant()
    with pytest.raises(PhongkitError, match="llvm_ad_spectral.*not supported.*llvm_ad_rgb"):
        pk.load_scene(write(tmp_path, scene_xml(FLOOR_AND_BOX + LIGHT, res=16)),
                      variant="llvm_ad_spectral")
    assert mi.variant() == before


# ----------------------------------------------------------------------
#  7. Several sensors
# ----------------------------------------------------------------------

def two_sensors(tmp_path):
    second = SENSOR.format(fov=60, origin="3, 2, 0", target="0, 0.3, 0", res=20, spp=2)
    second = second.replace('name="height" value="20"', 'name="height" value="12"')
    return write(tmp_path, scene_xml(FLOOR_AND_BOX + second + LIGHT, res=16), "two")


def test_the_chosen_sensor_renders(tmp_path):
    path = two_sensors(tmp_path)
    first, second = pk.load_scene(path), pk.load_scene(path, sensor=1)
    assert (first.resolution, first.spp, second.resolution, second.spp) == \
        ((16, 16), 4, (20, 12), 2)
    image = pk.render(second, "path", spp=2, seed=3)
    assert image.rgb.shape == (12, 20, 3)
    # the same pixels as Mitsuba's own render through that sensor
    integrator = mi.load_dict({"type": "path"})
    theirs = np.asarray(mi.render(second.mi_scene, integrator=integrator, sensor=1, spp=2,
                                  seed=3))
    assert np.array_equal(image.rgb, theirs[..., :3])
    # res and spp overrides apply to the chosen sensor, the other keeps its own
    resized = pk.load_scene(path, sensor=1, res=8, spp=5)
    assert (resized.resolution, resized.spp) == ((8, 8), 5)
    assert tuple(resized.mi_scene.sensors()[0].film().size()) == (16, 16)


def test_a_sensor_that_does_not_exist_says_how_many_there_are(tmp_path, capsys):
    path = two_sensors(tmp_path)
    with pytest.raises(PhongkitError, match=r"has 2 sensors \(--sensor 0 to 1\); there is no "
                                            "sensor 2"):
        pk.load_scene(path, sensor=2)
    code, _, err = run_cli(["render", str(path), "-t", "local", "--sensor", "-1",
                            "-o", str(tmp_path / "x.exr")], capsys)
    one_line_error(code, err, "has 2 sensors", "no sensor -1")


def test_a_sensor_nested_in_a_shape_is_not_one_of_the_scenes(tmp_path):
    """Mitsuba lists an irradiancemeter inside a shape after the scene's own sensors,
    wherever it is in the file: --sensor counts the scene's own, as Mitsuba orders them."""
    meter = ('<shape type="rectangle"><sensor type="irradiancemeter"><film type="hdrfilm">'
             '<integer name="width" value="1"/><integer name="height" value="1"/>'
             '<rfilter type="box"/></film></sensor></shape>')
    xml = scene_xml(FLOOR_AND_BOX + LIGHT, res=16).replace(
        '<scene version="3.0.0">', '<scene version="3.0.0">' + meter)
    path = write(tmp_path, xml)
    scene = pk.load_scene(path, res=9)
    assert scene.resolution == (9, 9) and scene.mi_sensor is scene.mi_scene.sensors()[0]
    assert "Perspective" in str(scene.mi_sensor) or "fov" in str(scene.mi_sensor)
    with pytest.raises(PhongkitError, match=r"has 1 sensor \(--sensor 0\)"):
        pk.load_scene(path, sensor=1)


def test_cli_sensor_option_renders_and_compares_that_sensor(tmp_path, capsys):
    path = two_sensors(tmp_path)
    code, _, err = run_cli(["render", str(path), "-t", "local", "--sensor", "1",
                            "-o", str(tmp_path / "a.exr")], capsys)
    assert code == 0, err
    assert read_exr(tmp_path / "a.exr").rgb.shape == (12, 20, 3)
    code, _, err = run_cli(["compare", str(path), "--sensor", "1", "--global-spp", "8",
                            "--no-cache", "-q", "-o", str(tmp_path / "out")], capsys)
    assert code == 0, err
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["sensor"] == 1 and m["resolution"] == [20, 12]
    assert read_exr(tmp_path / "out" / "global.exr").rgb.shape == (12, 20, 3)


# ----------------------------------------------------------------------
#  10. A scene's own light_paths integrator
# ----------------------------------------------------------------------

OWN_LIGHT_PATHS = """<integrator type="light_paths"><integer name="max_depth" value="2"/>
  <string name="channels" value="bounces"/><boolean name="hide_emitters" value="true"/>
</integrator>"""


def test_render_global_honours_the_scenes_light_paths_settings(tmp_path, capsys):
    path = write(tmp_path, scene_xml(FLOOR_AND_BOX + AREA, res=16, integrator=OWN_LIGHT_PATHS))
    scene = pk.load_scene(path)
    assert scene.global_config == {"max_depth": 2, "channels": "bounces",
                                   "hide_emitters": True}
    image = pk.render(scene, "global", spp=2, seed=1)
    path_depth2 = pk.render(scene, "path", spp=2, seed=1,
                            options={"max_depth": 2, "hide_emitters": True})
    assert np.array_equal(image.rgb, path_depth2.rgb)
    assert set(image.aovs) == {"bounce.1", "bounce.2", "bounce.3", "bounce.4"}
    code, _, err = run_cli(["render", str(path), "-t", "global", "--spp", "2",
                            "-o", str(tmp_path / "g.exr")], capsys)
    assert code == 0, err
    assert "m2.image" not in read_exr(tmp_path / "g.exr").aovs


def test_compare_says_which_light_paths_settings_it_overrides(tmp_path, capsys):
    path = write(tmp_path, scene_xml(FLOOR_AND_BOX + LIGHT, res=16, integrator=OWN_LIGHT_PATHS))
    code, _, err = run_cli(["compare", str(path), "--global-spp", "8", "--no-cache", "-q",
                            "-o", str(tmp_path / "out")], capsys)
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "overrides" in line]
    assert len(warnings) == 1 and warnings[0].startswith("phongkit: warning:")
    assert "max_depth=2 -> -1" in warnings[0]
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(m["integrator_overrides"]) == {"max_depth", "channels", "hide_emitters"}
    assert m["integrator_overrides"]["channels"] == {
        "scene": "bounces", "used": "all", "why": "the decomposition needs every channel"}
    assert m["validation"]["light_paths_vs_path"]["passed"] is True


def test_a_thin_lens_cameras_box_copy_keeps_its_lens_samples(tmp_path):
    """The copy is the whole sensor subtree (camera, film, sampler): a thin lens draws its
    aperture samples from the same sampler, so the identities still hold bitwise."""
    xml = with_filter(scene_xml(FLOOR_AND_BOX + LIGHT, res=32, spp=4), "gaussian").replace(
        '<sensor type="perspective">', '<sensor type="thinlens"><float name="aperture_radius" '
        'value="0.1"/><float name="focus_distance" value="4"/>')
    scene = pk.load_scene(write(tmp_path, xml))
    assert "ThinLens" in str(scene.box_filtered().mi_sensor)
    shadowed = pk.render(scene, "local_shadowed", spp=4, seed=2)
    assert validate_local(scene, "physical", shadowed, shadowed, 2)["passed"] is True
    assert validate_light_paths(scene, 2, compare_module.reference_options(scene))["passed"]


def test_the_report_command_repeats_defines_and_the_sensor():
    from phongkit.arguments import command_line

    assert command_line("report", ["s.xml"], {"o": "out", "define": ("a=1", "b=x y"),
                                              "sensor": 1}) == \
        "phongkit report s.xml -o out --define a=1 --define 'b=x y' --sensor 1"
