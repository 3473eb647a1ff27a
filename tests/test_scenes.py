"""The bundled scenes (scenes/*.xml): conventions, listing, and what each one teaches.

Small renders only (16-32 pixels, a few samples): the whole file runs in seconds. The
checks on light transport use image regions and thresholds measured with margin on the
256x256 renders the scenes were tuned on.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import phongkit as pk
from phongkit import cli
from phongkit.scenes import SCENES_DIR

#: The scenes the product promises (README / `phongkit scenes`).
EXPECTED = ("cornell_box", "cornell_box_area", "teapots", "flat_vs_shaded", "spotlight",
            "sun", "scattering", "shininess", "mirror_and_glass", "integrating_sphere")
#: Scenes whose image is one flat colour on purpose (the point light at the centre of a
#: diffuse sphere lights every point of it equally).
UNIFORM_BY_DESIGN = ("integrating_sphere",)
SCENE_FILES = sorted(SCENES_DIR.glob("*.xml"))
NAMES = [path.stem for path in SCENE_FILES]
TECHNIQUES = ("local", "local_shadowed", "direct", "global")

RES, SPP = 16, 2


@pytest.fixture(scope="module")
def small_scenes():
    """Each bundled scene loaded once at RES x RES (loading is the slow part)."""
    cache: dict[str, pk.Scene] = {}

    def get(name: str) -> pk.Scene:
        if name not in cache:
            cache[name] = pk.load_scene(name, res=RES, spp=SPP)
        return cache[name]

    return get


def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


# ----------------------------------------------------------------------
#  The files
# ----------------------------------------------------------------------

def test_every_promised_scene_is_bundled():
    assert set(EXPECTED) <= set(pk.bundled_scenes()), \
        f"missing from {SCENES_DIR}: {set(EXPECTED) - set(pk.bundled_scenes())}"


@pytest.mark.parametrize("path", SCENE_FILES, ids=NAMES)
def test_scene_file_conventions(path):
    text = path.read_text(encoding="utf-8")
    # Opens with the comment that `phongkit scenes` shows (after the XML declaration).
    body = re.sub(r"^<\?xml[^>]*\?>\s*", "", text)
    assert body.startswith("<!--"), f"{path.name} must open with a <!-- what it teaches --> comment"
    first_line = body[4:].strip().splitlines()[0].strip()
    assert len(first_line) > 20

    root = ET.fromstring(text)
    assert root.tag == "scene" and root.get("version") == "3.0.0"
    defaults = {d.get("name"): d.get("value") for d in root.iter("default")}
    assert defaults.get("res") == "256" and defaults.get("spp") == "64"

    film = root.find("sensor/film")
    values = {c.get("name"): c.get("value") for c in film}
    assert values["width"] == "$res" and values["height"] == "$res"
    assert film.find("rfilter") is None, "leave the filter to phongkit (box by default)"
    sampler = root.find("sensor/sampler")
    assert sampler.get("type") == "independent"
    assert {c.get("name"): c.get("value") for c in sampler}["sample_count"] == "$spp"

    integrators = root.findall("integrator")
    assert [i.get("type") for i in integrators] == ["local_phong"]


def test_cli_lists_every_scene_with_its_description(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["scenes"])
    assert exit_info.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    listed = {line.split()[0]: line.split(None, 1)[1] if len(line.split()) > 1 else ""
              for line in lines if line.strip()}
    for name in NAMES:
        assert name in listed, f"`phongkit scenes` does not list {name}"
        assert listed[name].strip(), f"{name} has an empty description"
        assert listed[name].strip() == pk.bundled_scenes()[name]


# ----------------------------------------------------------------------
#  Every scene renders with every technique
# ----------------------------------------------------------------------

@pytest.mark.parametrize("technique", TECHNIQUES)
@pytest.mark.parametrize("name", NAMES)
def test_scene_renders(small_scenes, name, technique):
    scene = small_scenes(name)
    img = pk.render(scene, technique, spp=4 if technique == "global" else SPP, seed=0)
    assert img.rgb.shape == (RES, RES, 3)
    assert np.isfinite(img.rgb).all()
    assert img.rgb.min() >= 0
    y = luminance(img.rgb)
    assert y.mean() > 0.01, f"{name}/{technique} is (nearly) black: mean {y.mean():.4f}"
    # (scattering's direct light reaches one patch of one wall only: ~10 % of the pixels)
    assert (y > 1e-3).mean() > 0.05, f"{name}/{technique}: (nearly) all of it is black"
    if name not in UNIFORM_BY_DESIGN:
        assert y.std() > 1e-3, f"{name}/{technique} is a blank, uniform image"


@pytest.mark.parametrize("name", NAMES)
def test_scene_is_well_exposed(name):
    """The path-traced image is neither dark nor blown out (the 256^2 means are 0.11-0.29)."""
    scene = pk.load_scene(name, res=24, spp=16)
    rgb = pk.render(scene, "global", seed=0).rgb
    assert 0.07 < rgb.mean() < 0.5, f"{name}: mean {rgb.mean():.3f}"
    assert (rgb.max(axis=-1) > 1).mean() < 0.1, f"{name}: too many blown-out pixels"


# ----------------------------------------------------------------------
#  What the scenes teach
# ----------------------------------------------------------------------

def _red_over_green(rgb: np.ndarray, rows: slice, cols: slice) -> float:
    region = rgb[rows, cols].astype(np.float64)
    return float(region[..., 0].sum() / region[..., 1].sum())


def test_cornell_box_colour_bleeding():
    """The white back wall next to the red wall is redder in `global` than in `direct`."""
    scene = pk.load_scene("cornell_box", res=32, spp=4)
    direct = pk.render(scene, "direct", seed=0).rgb
    glob = pk.render(scene, "global", spp=64, seed=0).rgb
    # Back wall, above the tall box: columns 7-25 of 32; the left strip borders the red wall
    # and the right strip the green one. (Measured: R/G 1.07 -> 1.5, G/R 0.94 -> 1.03.)
    rows, near_red, near_green = slice(5, 13), slice(7, 11), slice(21, 25)
    assert _red_over_green(glob, rows, near_red) > 1.25 * _red_over_green(direct, rows, near_red)
    assert (1 / _red_over_green(glob, rows, near_green)
            > 1.03 / _red_over_green(direct, rows, near_green))


def test_cornell_box_boxes_cast_shadows():
    """Without ambient, `local` lights pixels that the boxes shadow in `local_shadowed`."""
    scene = pk.load_scene("cornell_box", res=32, spp=2)
    local = pk.render(scene, "local", seed=0)
    shadowed = pk.render(scene, "local_shadowed", seed=0)
    leak = luminance(local.rgb - local.aovs["ambient"]) - luminance(shadowed.rgb)
    assert leak.min() > -1e-4  # shadow rays only ever remove light
    assert (leak > 0.02).mean() > 0.04, "the boxes should shadow part of the floor and walls"


def test_scattering_interreflection_dominates():
    """Only wall A is lit directly: the path-traced image is several times brighter."""
    scene = pk.load_scene("scattering", res=24, spp=4)
    direct = pk.render(scene, "direct", seed=0).rgb.mean()
    glob = pk.render(scene, "global", spp=32, seed=0).rgb.mean()
    assert glob > 2.5 * direct, f"global {glob:.3f} vs direct {direct:.3f} (measured 3.9x)"


def test_flat_vs_shaded_form_parameter():
    """form=flat paints each sphere one colour; the default form shades it."""
    centre = (slice(14, 18), slice(14, 18))  # the green sphere's middle (32 x 32)
    flat = pk.render(pk.load_scene("flat_vs_shaded", res=32, spp=2, form="flat"), "local")
    shaded = pk.render(pk.load_scene("flat_vs_shaded", res=32, spp=2), "local")
    green = flat.rgb[centre]
    np.testing.assert_allclose(green, np.broadcast_to(green[0, 0], green.shape), atol=1e-6)
    assert green[0, 0, 1] > 2 * green[0, 0, 0]  # and it is the green sphere
    assert np.ptp(luminance(shaded.rgb[centre])) > 0.01


@pytest.mark.parametrize("rho", [0.2, 0.5, 0.8])
def test_integrating_sphere_is_a_furnace(rho):
    """Direct light rho E0/pi everywhere (E0 = I/R^2, R = 1); the path-traced image
    1/(1 - rho) times brighter, within 5 standard errors of its mean."""
    intensity = 0.8
    scene = pk.load_scene("integrating_sphere", res=RES, spp=4, rho=rho, intensity=intensity)
    direct_expected = rho * intensity / np.pi
    for technique in ("local", "local_shadowed", "direct"):
        rgb = pk.render(scene, technique, seed=0).rgb
        np.testing.assert_allclose(rgb, direct_expected, rtol=1e-5, err_msg=technique)
    passes = [pk.render(scene, "global", spp=64, seed=seed).rgb.mean() for seed in range(8)]
    mean, standard_error = np.mean(passes), np.std(passes, ddof=1) / np.sqrt(len(passes))
    expected = direct_expected / (1 - rho)
    assert abs(mean - expected) < 5 * standard_error + 1e-6 * expected, \
        f"global {mean:.6f} +- {standard_error:.2g}, expected {expected:.6f}"


def test_mirror_and_glass_need_ray_tracing():
    """The local model paints the delta spheres black; Whitted ray tracing (the light-path
    channel) shows the room in them, and the glass sends light on as transmission."""
    scene = pk.load_scene("mirror_and_glass", res=32, spp=4)
    local = pk.render(scene, "local", seed=0, options={"aovs": "terms, ka"})
    paths = pk.render(scene, "global", spp=64, seed=0)
    spheres = local.aovs["ka"].sum(axis=2) == 0  # conductor and dielectric: no ka
    assert spheres.mean() > 0.08
    assert luminance(local.rgb)[spheres].max() < 1e-6
    whitted = luminance(paths.aovs["emission"] + paths.aovs["whitted"])
    assert whitted[spheres].mean() > 0.1
    assert luminance(paths.aovs["indirect.transmission"]).sum() > 0.05 * luminance(paths.rgb).sum()
