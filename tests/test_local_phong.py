"""The local_phong integrator: analytic radiance, agreement with Mitsuba's path tracer."""

from __future__ import annotations

import gc

import numpy as np
import pytest
from conftest import AREA, FLOOR_AND_BOX, POINT, SPOT, SUN

import phongkit as pk
from phongkit import metrics
from phongkit.plugins import AOV_TERMS
from phongkit.rendering import render_local_passes

# ----------------------------------------------------------------------
#  Analytic case: a phong plane under one point light, seen from straight above
# ----------------------------------------------------------------------

KD, KS, KA, ALPHA, IA, I, H = 0.5, 0.3, 0.4, 20.0, 0.1, 5.0, 1.5
HALF_WIDTH, RES = 1.0, 16

PLANE = f"""
  <integrator type="local_phong">
    <string name="form" value="{{form}}"/>
    <rgb name="ambient" value="{IA}"/>
  </integrator>
  <sensor type="orthographic">
    <transform name="to_world">
      <lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/><scale value="{HALF_WIDTH}"/>
    </transform>
    <film type="hdrfilm"><integer name="width" value="{RES}"/><integer name="height" value="{RES}"/>
      <rfilter type="box"/></film>
    <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
  </sensor>
  <shape type="rectangle"><transform name="to_world"><scale value="3"/></transform>
    <bsdf type="phong"><float name="diffuse_reflectance" value="{KD}"/>
      <float name="specular_reflectance" value="{KS}"/>
      <float name="ambient_reflectance" value="{KA}"/>
      <float name="exponent" value="{ALPHA}"/></bsdf>
  </shape>
  <emitter type="point"><point name="position" value="0, 0, {H}"/>
    <float name="intensity" value="{I}"/></emitter>
"""


def closed_form_radiance(form: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """docs/design.md 3.1/3.2 on the plane z=0 with v = n = (0, 0, 1): r.l = n.l = cos."""
    d2 = x**2 + y**2 + H**2
    cos = H / np.sqrt(d2)
    if form == "physical":
        f_r = KD / np.pi + KS * (ALPHA + 2) / (2 * np.pi) * cos**ALPHA
        return KA * IA + f_r * cos * I / d2
    return KA * IA + (KD * cos * I + KS * cos**ALPHA * I) / (np.pi * d2)


def pixel_statistics(form: str, sub: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of the closed form over each pixel's footprint.

    A box-filtered pixel averages the radiance at uniformly random points of its
    footprint, so with N samples it estimates the mean with variance var / N.
    """
    edges = np.linspace(-HALF_WIDTH, HALF_WIDTH, RES * sub + 1)
    centres = (edges[:-1] + edges[1:]) / 2
    x, y = np.meshgrid(centres, centres)
    radiance = closed_form_radiance(form, x, y).reshape(RES, sub, RES, sub)
    return radiance.mean(axis=(1, 3)), radiance.var(axis=(1, 3))


@pytest.mark.parametrize("form", ["physical", "classic"])
def test_plane_matches_closed_form(tmp_path, form):
    path = tmp_path / "plane.xml"
    path.write_text(f'<scene version="3.0.0">{PLANE.format(form=form)}</scene>')
    spp = 64
    image = pk.render(pk.load_scene(path), "local", spp=spp, seed=1)
    mean, var = pixel_statistics(form)
    # The scene is symmetric about the light's foot, so the image orientation does not matter.
    expected = np.repeat(mean[..., None], 3, axis=-1)
    var_of_mean = np.repeat(var[..., None], 3, axis=-1) / spp
    result = metrics.z_test(image.rgb, expected, var_of_mean, None)
    assert result.passed, result
    np.testing.assert_allclose(image.rgb, expected, rtol=0.06)  # and close in absolute terms
    # The ambient AOV is exactly ka * Ia.
    np.testing.assert_allclose(image.aovs["ambient"], KA * IA, rtol=1e-6)


def test_closed_form_check_can_fail(tmp_path):
    """The same check rejects a light 3 % too bright."""
    path = tmp_path / "plane.xml"
    path.write_text(f'<scene version="3.0.0">{PLANE.format(form="physical")}</scene>'
                    .replace(f'value="{I}"', f'value="{I * 1.03}"'))
    image = pk.render(pk.load_scene(path), "local", spp=64, seed=1)
    mean, var = pixel_statistics("physical")
    expected = np.repeat(mean[..., None], 3, axis=-1)
    var_of_mean = np.repeat(var[..., None], 3, axis=-1) / 64
    assert not metrics.z_test(image.rgb, expected, var_of_mean, None).passed


# ----------------------------------------------------------------------
#  Validation against Mitsuba: local_shadowed == path at max_depth=2
# ----------------------------------------------------------------------

ONE_LIGHT = {
    "point": POINT.format(id="key", pos="1, 3, 1", I="10"),
    "spot": SPOT,
    "directional": SUN,
}


@pytest.mark.parametrize("light", list(ONE_LIGHT))
def test_shadowed_equals_path_depth2_bitwise(make_scene, light):
    """With every AOV on (padded to a power-of-two film) and against Mitsuba's own path."""
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + ONE_LIGHT[light], res=48))
    ours = pk.render(scene, "local_shadowed", spp=4, seed=7,
                     options={"aovs": "all"})
    mitsuba = pk.render(scene, "path", spp=4, seed=7, options={"max_depth": 2})
    assert ours.rgb.mean() > 0.01 and "diffuse" in ours.aovs and "m2" in ours.aovs
    np.testing.assert_array_equal(ours.rgb, mitsuba.rgb)


def _z_test_shadowed_vs_direct(ours_scene: pk.Scene, theirs_scene: pk.Scene | None = None,
                               spp: int = 64) -> metrics.ZTestResult:
    """Variances from the renders' second moments (spp - 1 degrees of freedom)."""
    ours = pk.render(ours_scene, "local_shadowed", spp=spp, seed=0, options={"aovs": "terms, moments"})
    theirs = pk.render(theirs_scene or ours_scene, "direct", spp=spp, seed=100)
    return metrics.z_test(ours.rgb, theirs.rgb, ours.variance, theirs.variance, dof=spp - 1,
                          min_var=metrics.MIN_SAMPLE_VARIANCE / spp)


def test_shadowed_agrees_with_path_several_lights(make_scene):
    lights = (POINT.format(id="a", pos="1, 3, 1", I="6") + POINT.format(id="b", pos="-2, 2, 0",
              I="4") + SPOT)
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + lights, res=24))
    result = _z_test_shadowed_vs_direct(scene)
    assert result.passed, result


def test_shadowed_agrees_with_path_area_light(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + AREA, res=24))
    result = _z_test_shadowed_vs_direct(scene)
    assert result.passed, result


def test_z_test_catches_a_missing_light(make_scene):
    """The validation can fail: drop one of two lights from the local render."""
    both = FLOOR_AND_BOX + POINT.format(id="a", pos="1, 3, 1", I="6") + SPOT
    one = FLOOR_AND_BOX + POINT.format(id="a", pos="1, 3, 1", I="6")
    full = pk.load_scene(make_scene(both, name="both", res=24))
    partial = pk.load_scene(make_scene(one, name="one", res=24))
    assert not _z_test_shadowed_vs_direct(partial, full, spp=16).passed


# ----------------------------------------------------------------------
#  Shadows, forms, AOVs
# ----------------------------------------------------------------------

def test_local_at_least_shadowed_and_larger_in_shadow(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1",
                                                                   I="10"), res=48))
    local = pk.render(scene, "local", spp=4, seed=3).rgb
    shadowed = pk.render(scene, "local_shadowed", spp=4, seed=3).rgb
    assert np.all(local >= shadowed)
    in_shadow = (shadowed.sum(-1) < 1e-6) & (local.sum(-1) > 0.05)
    assert in_shadow.mean() > 0.01  # the box casts a visible shadow on the floor (1.7 %)


@pytest.mark.parametrize("light", ["point", "spot"])
def test_classic_and_physical_diffuse_terms_identical(make_scene, light):
    integrator = '<integrator type="local_phong"><string name="form" value="{}"/></integrator>'
    body = FLOOR_AND_BOX + ONE_LIGHT[light]
    physical = pk.load_scene(make_scene(body, name="p", integrator=integrator.format("physical")))
    classic = pk.load_scene(make_scene(body, name="c", integrator=integrator.format("classic")))
    diffuse_p = pk.render(physical, "local", spp=2).aovs["diffuse"]
    diffuse_c = pk.render(classic, "local", spp=2).aovs["diffuse"]
    assert diffuse_p.max() > 0.05
    np.testing.assert_allclose(diffuse_c, diffuse_p, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("form", ["physical", "classic", "flat"])
def test_aovs_sum_to_image(make_scene, form):
    integrator = (f'<integrator type="local_phong"><string name="form" value="{form}"/>'
                  '<rgb name="ambient" value="0.05"/></integrator>')
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + AREA + SPOT, integrator=integrator,
                                     origin="0, 1.2, 4", target="0, 0.9, 0"))
    image = pk.render(scene, "local", spp=4)
    total = sum(image.aovs[name] for name in AOV_TERMS)
    np.testing.assert_allclose(total, image.rgb, rtol=1e-5, atol=1e-6)
    if form != "flat":
        assert image.aovs["emission"].max() > 1  # the area light is seen by the camera
        assert image.aovs["specular"].max() > 0


def test_flat_form_is_kd(make_scene):
    integrator = '<integrator type="local_phong"><string name="form" value="flat"/></integrator>'
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + SUN, integrator=integrator))
    rgb = pk.render(scene, "local", spp=1).rgb
    allowed = np.array([[0.6, 0.5, 0.4], [0.7, 0.7, 0.7], [0.0, 0.0, 0.0]], dtype=np.float32)
    distance = np.abs(rgb.reshape(-1, 1, 3) - allowed[None]).max(-1).min(-1)
    assert distance.max() < 1e-6  # every pixel is exactly a kd (or background)
    assert (np.abs(rgb - allowed[0]).max(-1) < 1e-6).mean() > 0.3


def test_area_light_point_mode_close_to_sampling_far_away(make_scene):
    """Collapsing a small, distant area light to a point barely changes the image."""
    small_far = AREA.replace('<scale value="0.5"/>', '<scale value="0.1"/>').replace(
        'radiance" value="8"', 'radiance" value="200"')
    integrator = ('<integrator type="local_phong"><string name="area_lights" value="{}"/>'
                  '</integrator>')
    sampled = pk.load_scene(make_scene(FLOOR_AND_BOX + small_far, name="s",
                                       integrator=integrator.format("sample")))
    point = pk.load_scene(make_scene(FLOOR_AND_BOX + small_far, name="p",
                                     integrator=integrator.format("point")))
    a = pk.render(sampled, "local", spp=64).rgb
    b = pk.render(point, "local", spp=4).rgb
    assert b.mean() > 0.05
    assert abs(a.mean() - b.mean()) / b.mean() < 0.02


def test_per_light_overrides(make_scene):
    """Id_/Is_ replace the light's intensity in one term; Ia_ adds to the ambient."""
    base = ('<integrator type="local_phong"><string name="form" value="classic"/>{}'
            '</integrator>')
    body = FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1", I="10")
    plain = pk.render(pk.load_scene(make_scene(body, name="a", integrator=base.format(""))),
                      "local", spp=2)
    changed = pk.render(pk.load_scene(make_scene(body, name="b", integrator=base.format(
        '<rgb name="Id_key" value="20, 10, 0"/><rgb name="Ia_key" value="0.1"/>'))), "local",
        spp=2, options={"aovs": "terms, ka"})
    np.testing.assert_allclose(changed.aovs["specular"], plain.aovs["specular"], rtol=1e-6)
    ratio = changed.aovs["diffuse"].sum((0, 1)) / plain.aovs["diffuse"].sum((0, 1))
    np.testing.assert_allclose(ratio, [2.0, 1.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(changed.aovs["ambient"], 0.1 * changed.aovs["ka"], rtol=1e-6)


def test_environment_light_and_any_bsdf(make_scene):
    """Physical form with Mitsuba BSDFs and a constant environment: finite, plausible."""
    body = """
      <emitter type="constant"><rgb name="radiance" value="1"/></emitter>
      <shape type="sphere"><bsdf type="roughplastic"/></shape>
      <shape type="sphere"><point name="center" value="1.5, 0, 0"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"/></shape>"""
    scene = pk.load_scene(make_scene(body, origin="0, 0, 5", target="0, 0, 0"))
    local = pk.render(scene, "local", spp=16).rgb
    assert np.isfinite(local).all() and local.mean() > 0.1


# ----------------------------------------------------------------------
#  Passes: local, local_shadowed and local_ao from one render
# ----------------------------------------------------------------------

THREE_LIGHTS = (POINT.format(id="key", pos="1, 3, 1", I="6")
                + POINT.format(id="fill", pos="-2, 2, 0", I="4") + SPOT)
PASS_SCENES = {
    # three lights, two with channels of their own: the third is in "other"
    "physical, three lights": (FLOOR_AND_BOX + THREE_LIGHTS,
                               '<integer name="light_groups" value="2"/>'),
    "classic, overrides, area light": (
        FLOOR_AND_BOX + AREA + POINT.format(id="key", pos="1, 3, 1", I="6"),
        '<string name="form" value="classic"/><rgb name="Ia_key" value="0.02"/>'
        '<rgb name="Is_key" value="3"/><float name="kq" value="0.5"/>'),
    "flat": (FLOOR_AND_BOX + SUN, '<string name="form" value="flat"/>'),
    "the scene's own ambient occlusion": (FLOOR_AND_BOX + SPOT,
                                          '<boolean name="ambient_occlusion" value="true"/>'),
    "emitters only": ('<emitter type="constant"><rgb name="radiance" value="0.7"/></emitter>',
                      ""),
}


@pytest.mark.parametrize("case", list(PASS_SCENES))
def test_passes_are_their_techniques_renders_bit_for_bit(make_scene, case):
    """What compare renders once is, image by image, what the three techniques render on
    their own (same seed; box film): pixels, every AOV, the variances."""
    body, settings = PASS_SCENES[case]
    integrator = ('<integrator type="local_phong"><rgb name="ambient" value="0.05"/>'
                  f'{settings}</integrator>')
    scene = pk.load_scene(make_scene(body, integrator=integrator, res=16)).box_filtered()
    aovs, ao_samples = "terms, ka, lights, moments", 3
    passes = render_local_passes(scene, spp=4, seed=5, aovs=aovs, ao_samples=ao_samples)
    # (ao_samples matters to local and local_shadowed only where the scene's own
    # local_phong has ambient_occlusion on: the passes' AO rays are theirs too)
    alone = {technique: pk.render(scene, technique, spp=4, seed=5,
                                  options={"aovs": groups, "ao_samples": ao_samples})
             for technique, groups in (("local", aovs),
                                       ("local_shadowed", "terms, lights, moments"),
                                       ("local_ao", "terms"))}
    assert list(passes) == list(alone)
    for technique, image in alone.items():
        merged = passes[technique]
        assert merged.technique == technique and merged.spp == image.spp
        np.testing.assert_array_equal(merged.rgb, image.rgb, err_msg=technique)
        assert list(merged.aovs) == list(image.aovs), technique
        for name, layer in image.aovs.items():
            np.testing.assert_array_equal(merged.aovs[name], layer, err_msg=f"{technique} {name}")
        if image.variance is None:
            assert merged.variance is None
        else:
            np.testing.assert_array_equal(merged.variance, image.variance, err_msg=technique)
    # the test sees the differences it is about: shadows, AO, the lights' channels
    if case.startswith(("physical", "classic")):
        assert (passes["local"].rgb > passes["local_shadowed"].rgb + 1e-3).any()
        assert (passes["local_ao"].aovs["ao"] < 1).any()
    if case.startswith("physical"):
        assert {"diffuse.other", "specular.fill"} <= set(passes["local_shadowed"].aovs)
    if case == "emitters only":  # every image is the emitters seen, and so is the term
        assert passes["local_shadowed"].rgb.max() == pytest.approx(0.7)
        np.testing.assert_array_equal(passes["local"].aovs["emission"], passes["local"].rgb)


@pytest.mark.parametrize("options, needle", [
    ({"passes": "shadows"}, r"passes: unknown groups \['shadows'\]; use shadowed, occluded"),
    ({"bogus": 1}, r'unreferenced property .*"bogus"'),
])
def test_a_bad_integrator_option_is_one_line(make_scene, options, needle):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + SUN, res=8))
    with pytest.raises(pk.PhongkitError, match=r"^rendering local: .*" + needle) as info:
        pk.render(scene, "local", spp=1, options=options)
    assert "\n" not in str(info.value) and "Traceback" not in str(info.value)


# ----------------------------------------------------------------------
#  Settings are kernel inputs, not literals
# ----------------------------------------------------------------------

@pytest.mark.parametrize("setting", ["ambient", "kl", "Id_key", "Ia_key", "ao_distance"])
def test_a_new_setting_value_reuses_the_compiled_kernel(make_scene, setting):
    """A sweep over a local setting, or a student's next try, compiles nothing new: the
    value is read by the kernel (dr.opaque), not baked into it. The value is one this
    machine's kernel cache has never seen, so that a literal would have to compile."""
    import random

    import drjit as dr

    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1",
                                                                  I="10")), res=16)
    fixed = {"kl": {"form": "classic"}, "Id_key": {"form": "classic"},
             "ao_distance": {"ambient_occlusion": True}}.get(setting, {})

    def options(value: float) -> dict:
        v = [value] * 3 if setting in ("ambient", "Id_key", "Ia_key") else value
        return {**fixed, setting: {"type": "rgb", "value": v} if isinstance(v, list) else v}

    def kernels(value: float) -> list[dict]:
        dr.eval()  # what earlier tests left scheduled would join (and rename) the kernel
        dr.sync_thread()
        gc.collect()  # freed instances move the BSDF call's data offsets (another hash)
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        try:
            pk.render(scene, "local", spp=2, options=options(value))
            return [k for k in dr.kernel_history() if "jit" in str(k.get("type", "")).lower()]
        finally:
            dr.set_flag(dr.JitFlag.KernelHistory, False)

    kernels(0.5)  # compiled, or loaded from the cache
    # A value never seen: a literal would compile anew every time. Up to three values, as
    # Dr.Jit renames a kernel when the scene objects alive change between two renders
    # (the call's data offsets), which a literal cannot pass three times over.
    attempts = []
    for _ in range(3):
        again = kernels(0.25 + random.Random().random() / 8)
        attempts.append([(k["cache_hit"], k.get("operation_count")) for k in again])
        if again and all(k["cache_hit"] for k in again):
            break
    else:
        pytest.fail(f"a new {setting} value compiled a kernel in each of 3 renders "
                    f"(cache hit, operations): {attempts}")


def test_a_loaded_scene_is_freed_without_a_garbage_collection(make_scene):
    """Loading a scene leaves no reference cycle behind: once dropped, its Mitsuba objects
    go at once, so the next scene reuses their instance ids and renders with the same
    kernels. (A cycle kept the parser state, and with it every BSDF and emitter, alive
    until Python's next collection: the next scene got other ids, Dr.Jit's call data
    other offsets, and each render compiled its kernels anew, 0.2-0.4 s each.)"""
    import drjit as dr

    path = make_scene(FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1", I="10"))

    def load_and_render() -> list[str]:
        scene = pk.load_scene(path, res=16)
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        try:
            pk.render(scene, "local", spp=2)
            return [k["hash"] for k in dr.kernel_history()
                    if "jit" in str(k.get("type", "")).lower()]
        finally:
            dr.set_flag(dr.JitFlag.KernelHistory, False)

    dr.eval()  # what earlier tests left scheduled would join the first kernel
    gc.collect()
    gc.disable()  # only reference counting frees what the loads leave
    try:
        hashes = [load_and_render() for _ in range(3)]
    finally:
        gc.enable()
    assert hashes[0] and hashes[1:] == [hashes[0], hashes[0]], hashes
