"""The light_paths integrator: bitwise Mitsuba path, channels that add up, analytic cases."""

from __future__ import annotations

import mitsuba as mi
import numpy as np
import pytest
from conftest import AREA, FLOOR_AND_BOX, POINT, SPOT, SUN

import phongkit as pk
from phongkit import metrics
from phongkit.exr import write_exr

ENVIRONMENT = '<emitter type="constant" id="sky"><rgb name="radiance" value="0.4, 0.5, 0.6"/></emitter>'
LIGHTS = {
    "point": POINT.format(id="key", pos="1, 3, 1", I="10"),
    "spot": SPOT,
    "directional": SUN,
    "area": AREA,
    "environment": ENVIRONMENT,
    "all": POINT.format(id="key", pos="1, 3, 1", I="10") + SPOT + SUN + AREA + ENVIRONMENT,
}
#: Glass and a mirror on the floor: delta lobes, transmission and Whitted paths.
GLASS_AND_MIRROR = """
  <shape type="sphere"><point name="center" value="-0.8, 0.45, 0.6"/><float name="radius" value="0.45"/>
    <bsdf type="dielectric"/></shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="0.8"/><translate x="0.5" y="0.8" z="-1.2"/></transform>
    <bsdf type="conductor"/></shape>"""
DEPTHS = (2, 3, 5, -1)


def channels(image: pk.Image, prefix: str) -> np.ndarray:
    """The sum of the image's layers whose names start with ``prefix`` (float64)."""
    layers = [v for k, v in image.aovs.items() if k.startswith(prefix)]
    assert layers, f"no layer {prefix}*"
    return np.sum(layers, axis=0, dtype=np.float64)


def assert_bitwise_path(scene: pk.Scene, depth: int, spp: int = 4, seed: int = 5) -> pk.Image:
    ours = pk.render(scene, "global", spp=spp, seed=seed, options={"max_depth": depth})
    theirs = pk.render(scene, "path", spp=spp, seed=seed, options={"max_depth": depth})
    assert ours.rgb.max() > 0
    np.testing.assert_array_equal(ours.rgb, theirs.rgb)
    return ours


# ----------------------------------------------------------------------
#  Bitwise Mitsuba path, with every channel on
# ----------------------------------------------------------------------

@pytest.mark.parametrize("scene_name", list(pk.bundled_scenes()))
def test_bundled_scenes_are_bitwise_path(scene_name):
    scene = pk.load_scene(scene_name, res=16)
    for depth in DEPTHS:
        assert_bitwise_path(scene, depth)


@pytest.mark.parametrize("light", list(LIGHTS))
def test_every_light_type_is_bitwise_path(make_scene, light):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + GLASS_AND_MIRROR + LIGHTS[light], res=24))
    for depth in DEPTHS:
        assert_bitwise_path(scene, depth)


def test_environment_map_and_hidden_emitters_are_bitwise_path(make_scene, tmp_path):
    """An importance-sampled envmap (MIS with its own pdf) and hide_emitters=true."""
    sky = np.random.default_rng(1).uniform(0.1, 3.0, (16, 32, 3)).astype(np.float32)
    write_exr(tmp_path / "sky.exr", sky)
    envmap = '<emitter type="envmap"><string name="filename" value="sky.exr"/></emitter>'
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + GLASS_AND_MIRROR + envmap + AREA, res=24))
    assert_bitwise_path(scene, -1, spp=8)
    ours = pk.render(scene, "global", spp=4, seed=2, options={"hide_emitters": True})
    theirs = pk.render(scene, "path", spp=4, seed=2, options={"hide_emitters": True})
    np.testing.assert_array_equal(ours.rgb, theirs.rgb)
    assert ours.aovs["emission"].max() == 0  # the area light seen directly is hidden


def test_an_rgba_film_is_bitwise_path_and_read_by_channel_name(make_scene, tmp_path):
    path = make_scene(FLOOR_AND_BOX + LIGHTS["area"], res=16)
    path.write_text(path.read_text().replace(
        '<film type="hdrfilm">', '<film type="hdrfilm"><string name="pixel_format" value="rgba"/>'))
    scene = pk.load_scene(path)
    image = assert_bitwise_path(scene, -1)
    assert set(image.aovs) >= {"emission", "bounce.1", "m2.image"}
    np.testing.assert_allclose(channels(image, "bounce."), image.rgb - image.aovs["emission"],
                               rtol=0, atol=4e-6)


def test_bounds_of_light_paths_properties():
    for bad in ({"bounces": 0}, {"light_groups": -1}, {"max_depth": -2}, {"rr_depth": 0},
                {"channels": "bounces, colours"}):
        with pytest.raises(Exception, match="light_paths integrator"):
            mi.load_dict({"type": "light_paths", **bad})


# ----------------------------------------------------------------------
#  The channels add up and mean what they say
# ----------------------------------------------------------------------

def test_every_group_sums_to_the_image_minus_emission(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + GLASS_AND_MIRROR + LIGHTS["all"], res=32))
    image = pk.render(scene, "global", spp=16, seed=1)
    rest = image.rgb.astype(np.float64) - image.aovs["emission"]
    # Each channel sums its own samples in float32: a few ulps of the brightest pixel.
    tolerance = 8 * np.spacing(np.float32(image.rgb.max()))
    for prefix in ("direct.", "indirect.", "bounce.", "light."):
        total = channels(image, prefix)
        if prefix in ("direct.", "indirect."):
            total = channels(image, "direct.") + channels(image, "indirect.")
        assert np.abs(total - rest).max() <= tolerance, prefix
    keys = {k.split(".")[1] for k in image.aovs if k.startswith("light.")}
    index = str(next(i for i, e in enumerate(scene.mi_scene.emitters()) if not e.id()))
    assert keys == {"key", "spot", "sun", "sky", index}  # ids, else the emitter's index
    # Light through the glass sphere meets its far side first: only indirect (k >= 2).
    assert image.aovs["indirect.transmission"].max() > 0
    for kind in ("direct", "indirect"):
        assert image.aovs[f"{kind}.glossy"].max() > 0  # phong highlights, the mirror
    assert (image.aovs["whitted"] > image.aovs["bounce.1"] + 1e-3).any()  # via the mirror


def test_all_diffuse_scene_has_no_glossy_or_transmitted_light(make_scene):
    diffuse_floor = FLOOR_AND_BOX.split("<shape", 2)
    diffuse_floor = ("<shape" + diffuse_floor[1].split("<bsdf")[0]
                     + '<bsdf type="diffuse"/></shape>' + "<shape" + diffuse_floor[2])
    scene = pk.load_scene(make_scene(diffuse_floor + LIGHTS["point"], res=24))
    image = pk.render(scene, "global", spp=8, seed=3)
    for kind in ("direct", "indirect"):
        assert not image.aovs[f"{kind}.glossy"].any()
        assert not image.aovs[f"{kind}.transmission"].any()
    assert image.aovs["indirect.diffuse"].max() > 0
    # Whitted ray tracing of a diffuse scene is direct light: the very same numbers.
    np.testing.assert_array_equal(image.aovs["whitted"], image.aovs["bounce.1"])
    np.testing.assert_array_equal(image.aovs["whitted"], image.aovs["direct.diffuse"])
    np.testing.assert_array_equal(image.aovs["whitted"], image.aovs["light.key.direct"])


@pytest.mark.parametrize("light", ["area", "point"])
def test_a_mixed_bsdfs_lobes_are_the_renders_with_that_lobe_alone(make_scene, light):
    """Paths split by the lobe of their first vertex: with the camera seeing only the
    phong floor (diffuse + glossy), its direct.X and indirect.X (max_depth 3: one more
    vertex, on the box, which the flat floor cannot see again) are, in expectation, the
    direct and indirect light of the scene whose floor has lobe X alone. The area light
    is reached both by emitter samples and by BSDF samples, each with its own lobe
    weights; compared over independent seeds (totals, 5 standard errors)."""
    mixed_floor = FLOOR_AND_BOX.replace('"exponent" value="20"', '"exponent" value="3"')
    alone = {"diffuse": mixed_floor.replace('value="0.3"/>', 'value="0"/>'),
             "glossy": mixed_floor.replace('value="0.6, 0.5, 0.4"', 'value="0"')}
    assert len({mixed_floor, FLOOR_AND_BOX, *alone.values()}) == 4
    # Close to the box, looking away from it: the floor sees the box's lit sides.
    view = {"res": 12, "fov": 30, "origin": "0.55, 0.9, 0.55", "target": "1.1, 0, 1.1"}
    lights = {"area": AREA.replace('<translate y="2.5"/>', '<translate x="1.5" y="2" z="1.5"/>'),
              "point": LIGHTS["point"]}

    def totals(body: str, name: str) -> dict[str, np.ndarray]:
        scene = pk.load_scene(make_scene(body + lights[light], name=name, **view))
        images = [pk.render(scene, "global", spp=16, seed=seed, options={"max_depth": 3})
                  for seed in range(12)]
        return {layer: np.array([image.aovs[layer].sum() for image in images])
                for layer in images[0].aovs}

    mixed = totals(mixed_floor, "mixed")
    for lobe, body in alone.items():
        single = totals(body, lobe)
        for kind, k in (("direct", "bounce.1"), ("indirect", "bounce.2")):
            ours, theirs = mixed[f"{kind}.{lobe}"], single[k]
            se = np.hypot(ours.std(ddof=1), theirs.std(ddof=1)) / np.sqrt(len(ours))
            assert theirs.mean() > 1e-3, (lobe, kind)  # the case has light to split
            assert abs(ours.mean() - theirs.mean()) <= 5 * se + 1e-6, (lobe, kind)


def test_moments_give_the_variance_of_the_pixel_mean(make_scene):
    """The moment estimate agrees with the spread of independent renders."""
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHTS["area"], res=16))
    renders = [pk.render(scene, "global", spp=16, seed=s) for s in range(24)]
    spread = np.var([r.rgb for r in renders], axis=0, ddof=1)
    from_moments = np.mean([r.variance for r in renders], axis=0)
    lit = spread > 1e-4
    ratio = np.median(from_moments[lit] / spread[lit])
    assert 0.85 < ratio < 1.15, ratio


def test_the_moments_split_direct_from_indirect_whatever_the_bounce_channels(make_scene):
    """m2.direct / m2.indirect are of k <= 1 and k >= 2 also with one bounce channel
    (``bounce.1``: every k >= 1); they once followed the bounce channels' last bin."""
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHTS["area"], res=16))

    def render(bounces: int) -> dict[str, np.ndarray]:
        integrator = mi.load_dict({"type": "light_paths", "bounces": bounces})
        image = np.array(mi.render(scene.mi_scene, integrator=integrator, spp=8, seed=2))
        names = ["R", "G", "B", *integrator.aov_names()]
        return {name: image[..., i] for i, name in enumerate(names)}

    one, four = render(1), render(4)
    assert four["m2.indirect.R"].max() > 0
    for name in ("m2.image.R", "m2.direct.R", "m2.indirect.G"):
        np.testing.assert_allclose(one[name], four[name], rtol=1e-5, atol=1e-7)
    every_k = sum(four[f"bounce.{k}.B"] for k in range(1, 5))
    np.testing.assert_allclose(one["bounce.1.B"], every_k, rtol=1e-5, atol=1e-7)


def test_channel_groups_can_be_switched_off(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHTS["point"], res=16))
    none = pk.render(scene, "global", spp=4, seed=1, options={"channels": "none"})
    some = pk.render(scene, "global", spp=4, seed=1, options={"channels": "bounces, whitted",
                                                               "bounces": 2})
    assert none.aovs == {} and none.variance is None
    assert set(some.aovs) == {"bounce.1", "bounce.2", "whitted"}
    np.testing.assert_array_equal(none.rgb, some.rgb)


@pytest.mark.parametrize("group", ["lobes", "moments", "emission", "bounces", "lights"])
def test_a_group_alone_has_the_channels_it_has_among_all(make_scene, group):
    """Alone, a group tallies what it needs itself (three bins of k for the moments and
    the lobes, no derived channels): the same numbers, to float rounding."""
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + GLASS_AND_MIRROR + LIGHTS["all"], res=16))
    every = pk.render(scene, "global", spp=4, seed=3)
    alone = pk.render(scene, "global", spp=4, seed=3, options={"channels": group})
    np.testing.assert_array_equal(alone.rgb, every.rgb)
    assert alone.aovs and set(alone.aovs) < set(every.aovs)
    tolerance = 8 * np.spacing(np.float32(every.rgb.max()))
    for name, layer in alone.aovs.items():
        np.testing.assert_allclose(layer, every.aovs[name], rtol=1e-5, atol=tolerance,
                                   err_msg=name)
    if group == "moments":
        np.testing.assert_allclose(alone.variance, every.variance, rtol=1e-5)


# ----------------------------------------------------------------------
#  Analytic: the integrating sphere
# ----------------------------------------------------------------------

@pytest.mark.parametrize("rho", [0.3, 0.7])
def test_integrating_sphere_bounces_are_geometric(rho):
    """Point light at the centre: every wall point receives E = I/R^2 along its normal and
    reflects rho of what it receives, so bounce k carries (1 - rho) rho^(k-1) of the light
    and the indirect fraction is rho. Bounces 1-4 are deterministic (cosine sampling of a
    diffuse wall weighs rho exactly); only Russian roulette (from depth 5) adds noise."""
    scene = pk.load_scene("integrating_sphere", res=16, rho=rho, intensity=1)
    comparison = pk.compare(scene, spp=4, global_spp=256)
    d = comparison.metrics["decomposition"]
    expected = [(1 - rho) * rho ** (k - 1) for k in (1, 2, 3)] + [rho ** 3]
    global_ = comparison.images["global"]
    # the fractions' noise: that of the image's total luminance, from the moments
    total_y = metrics.luminance(global_.rgb).sum()
    sd_total = np.sqrt((global_.variance @ metrics.LUMINANCE_WEIGHTS).sum()) / total_y
    tolerance = 5 * sd_total + 1e-5
    np.testing.assert_allclose(d["per_bounce"], expected, rtol=0, atol=tolerance)
    assert d["indirect_fraction"] == pytest.approx(rho, abs=tolerance)
    assert d["per_lobe"]["indirect"]["diffuse"] == pytest.approx(rho, abs=tolerance)
    # and the analytic radiance itself: L = rho E / pi / (1 - rho), E = I / R^2 = 1
    assert global_.rgb.mean() == pytest.approx(rho / np.pi / (1 - rho), rel=5 * sd_total)


# ----------------------------------------------------------------------
#  Per light: each light's channels are the path tracer with that light alone
# ----------------------------------------------------------------------

TWO_LIGHTS = {"left": POINT.format(id="left", pos="-1.5, 2.5, 0.5", I="6"),
              "right": SPOT.replace('id="spot"', 'id="right"')}


def test_each_lights_channels_are_a_render_with_that_light_alone(make_scene):
    both = pk.load_scene(make_scene(FLOOR_AND_BOX + "".join(TWO_LIGHTS.values()), name="both",
                                    res=16))
    passes = [pk.render(both, "global", spp=64, seed=s) for s in range(8)]
    for key, light in TWO_LIGHTS.items():
        alone = pk.load_scene(make_scene(FLOOR_AND_BOX + light, name=key, res=16))
        theirs = pk.render(alone, "path", spp=512, seed=99)
        variance_theirs = pk.render(alone, "global", spp=512, seed=98).variance
        ours = np.array([p.aovs[f"light.{key}.direct"] + p.aovs[f"light.{key}.indirect"]
                         for p in passes])
        mean, var_ours = ours.mean(0), ours.var(0, ddof=1) / len(passes)
        z = metrics.z_test(mean, theirs.rgb, var_ours, variance_theirs, dof=len(passes) - 1,
                           min_var=metrics.MIN_SAMPLE_VARIANCE / 512)
        assert z.passed, (key, z)
        # a light's channels are not the other light's: swapping them fails
        other = next(k for k in TWO_LIGHTS if k != key)
        swapped = np.mean([p.aovs[f"light.{other}.direct"] for p in passes], axis=0)
        assert not metrics.z_test(swapped, theirs.rgb, var_ours, variance_theirs,
                                  dof=len(passes) - 1).passed
    for p in passes:
        np.testing.assert_allclose(channels(p, "light."), p.rgb - p.aovs["emission"], rtol=0,
                                   atol=8 * np.spacing(np.float32(p.rgb.max())))


def test_bitwise_where_the_film_with_aovs_outgrows_the_expand_threshold(make_scene):
    """At 256x256 a film of 4 channels is added up through per-thread copies (Dr.Jit's
    expand mode, <= 1M entries) and one of 64 would not be: the integrators keep the mode
    of the film without AOVs, so the image still matches path bit for bit."""
    import drjit as dr

    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHTS["point"], res=256))
    assert 256 * 256 * 4 <= dr.expand_threshold() < 256 * 256 * 64
    assert_bitwise_path(scene, -1, spp=4)
    ours = pk.render(scene, "local_shadowed", spp=4, seed=2,
                     options={"aovs": "all"})
    theirs = pk.render(scene, "path", spp=4, seed=2, options={"max_depth": 2})
    np.testing.assert_array_equal(ours.rgb, theirs.rgb)
    assert dr.expand_threshold() == 1 << 20  # restored


# ----------------------------------------------------------------------
#  Mitsuba's AOV convention (issue 17, item 6)
# ----------------------------------------------------------------------

def test_aov_names_name_what_render_returns_and_the_film_carries_every_channel(tmp_path):
    """A Mitsuba user with <integrator type="light_paths"> in the XML, the documented
    way: aov_names() names exactly the channels mi.render returns after R, G, B (28
    tallied, 51 in all on the Cornell box), and the film's bitmap holds every one, named
    and with the same numbers, whether or not render develops."""
    from conftest import scene_xml

    path = tmp_path / "lp.xml"
    path.write_text(scene_xml(FLOOR_AND_BOX + GLASS_AND_MIRROR + LIGHTS["all"], res=16,
                              integrator='<integrator type="light_paths"/>')
                    .replace("</film>", '<rfilter type="box"/></film>'))
    scene = mi.load_file(str(path))
    integrator = scene.integrator()
    image = mi.render(scene, spp=4, seed=3)
    names = integrator.aov_names()
    assert image.shape[-1] == 3 + len(names)
    assert set(names) - set(integrator.film_aov_names())  # the derived channels, named
    assert not any(name.startswith("pad.") for name in names)
    pixels = np.asarray(image)
    by_name = dict(mi.Bitmap(image, channel_names=["R", "G", "B"] + names).split())
    # each layer is what phongkit reads under that name (output_names)
    ours = pk.render(pk.load_scene(path), "global", spp=4, seed=3,
                     options={"bounces": 4, "light_groups": 8})
    for layer in ("bounce.4", "whitted", "light.sky.indirect", "indirect.transmission",
                  "m2.image"):
        np.testing.assert_array_equal(np.asarray(by_name[layer]), ours.aovs[layer])
    film = scene.sensors()[0].film()
    bitmap = film.bitmap()
    assert bitmap.channel_count() == image.shape[-1]
    film_layers = dict(bitmap.split())
    assert set(film_layers) == set(by_name)
    np.testing.assert_array_equal(np.asarray(bitmap), pixels)
    np.testing.assert_array_equal(pixels[..., :3], np.asarray(
        mi.render(scene, integrator=mi.load_dict({"type": "path"}), spp=4, seed=3))[..., :3])
    # render without developing, as Mitsuba's command line does, then the film
    integrator.render(scene, seed=3, spp=4, develop=False)
    np.testing.assert_array_equal(np.asarray(film.bitmap()), pixels)
    film.write(str(tmp_path / "all.exr"))
    written = mi.Bitmap(str(tmp_path / "all.exr"))
    assert written.channel_count() == image.shape[-1]
