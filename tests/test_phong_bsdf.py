"""The phong BSDF: sampling (chi-square), reciprocity, energy, equivalence with diffuse."""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import phongkit as pk
from phongkit.plugins import blinn_lobe_max_albedo


def phong(**props) -> dict:
    return {"type": "phong", **props}


@pytest.mark.parametrize("lobe", ["phong", "blinn"])
@pytest.mark.parametrize("alpha", [5.0, 50.0, 200.0])
@pytest.mark.parametrize("theta", [0.2, 1.0, 1.4])
def test_chi2_sampling_matches_pdf(lobe, alpha, theta):
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    ks = 0.5 if lobe == "phong" else 0.45
    bsdf = phong(lobe=lobe, exponent=alpha, diffuse_reflectance=0.3, specular_reflectance=ks)
    sample, pdf = BSDFAdapter("phong", bsdf, wi=[float(np.sin(theta)), 0.0, float(np.cos(theta))])
    # Sharp lobes need a finer histogram and pdf integration to resolve them.
    res = 201 if alpha > 100 else 101
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3, res=res, ires=32 if alpha > 100 else 16)
    assert test.run(), test.messages


def test_chi2_detects_a_wrong_pdf(tmp_path, monkeypatch):
    """The chi-square check can fail: pretend the lobe is sharper than it is."""
    monkeypatch.chdir(tmp_path)  # a failing test writes chi2_data.py into the working folder
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    sample, _ = BSDFAdapter("phong", phong(exponent=20.0, specular_reflectance=0.5,
                                           diffuse_reflectance=0.2), wi=[0.5, 0, 0.866])
    _, wrong_pdf = BSDFAdapter("phong", phong(exponent=40.0, specular_reflectance=0.5,
                                              diffuse_reflectance=0.2), wi=[0.5, 0, 0.866])
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=wrong_pdf,
                         sample_dim=3)
    assert not test.run()


def _random_directions(n: int, seed: int) -> mi.Vector3f:
    rng = np.random.default_rng(seed)
    u = rng.random((2, n))
    return mi.warp.square_to_uniform_hemisphere(mi.Point2f(u[0], u[1]))


@pytest.mark.parametrize("lobe", ["phong", "blinn"])
def test_reciprocal(lobe):
    bsdf = mi.load_dict(phong(lobe=lobe, exponent=12.0, specular_reflectance=0.4))
    ctx = mi.BSDFContext()
    wi, wo = _random_directions(2000, 1), _random_directions(2000, 2)
    si = dr.zeros(mi.SurfaceInteraction3f, 2000)
    si.wi = wi
    f_io = bsdf.eval(ctx, si, wo) / mi.Frame3f.cos_theta(wo)
    si.wi = wo
    f_oi = bsdf.eval(ctx, si, wi) / mi.Frame3f.cos_theta(wi)
    np.testing.assert_allclose(np.array(f_io), np.array(f_oi), rtol=2e-4, atol=1e-6)


@pytest.mark.parametrize("lobe", ["phong", "blinn"])
@pytest.mark.parametrize("alpha", [1.0, 10.0, 100.0])
def test_energy_never_exceeds_one(lobe, alpha):
    """Directional albedo E[f cos / pdf] <= 1 for the most reflective allowed material."""
    lobe_albedo = max(1.0, blinn_lobe_max_albedo(alpha)) if lobe == "blinn" else 1.0
    kd = 0.2
    ks = (1 - kd) / lobe_albedo
    bsdf = mi.load_dict(phong(lobe=lobe, exponent=alpha, diffuse_reflectance=kd,
                              specular_reflectance=ks))
    n = 200_000
    rng = np.random.default_rng(3)
    for cos_theta in (1.0, 0.9, 0.5, 0.1):
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(float(np.sqrt(1 - cos_theta**2)), 0.0, cos_theta)
        _, weight = bsdf.sample(mi.BSDFContext(), si, mi.Float(rng.random(n)),
                                mi.Point2f(rng.random(n), rng.random(n)))
        weights = np.array(weight[0])
        albedo = weights.mean()
        assert albedo <= 1.0 + 4 * weights.std() / np.sqrt(n)
        if cos_theta == 1.0:  # the bound is tight: at normal incidence it is reached
            assert albedo > 0.97


def test_blinn_normalisation_bound_matches_numeric_integral():
    from scipy import integrate

    for alpha in (1.0, 10.0, 30.0, 200.0):
        def integrand(theta: float, a: float = alpha) -> float:
            return ((a + 8) / (8 * np.pi) * np.cos(theta / 2) ** a * np.cos(theta)
                    * np.sin(theta) * 2 * np.pi)
        numeric, _ = integrate.quad(integrand, 0, np.pi / 2)
        assert blinn_lobe_max_albedo(alpha) == pytest.approx(numeric, rel=1e-6)


def test_diffuse_reflectance_and_traverse():
    bsdf = mi.load_dict(phong(diffuse_reflectance={"type": "rgb", "value": [0.2, 0.3, 0.4]}))
    si = dr.zeros(mi.SurfaceInteraction3f)
    np.testing.assert_allclose(np.array(bsdf.eval_diffuse_reflectance(si)).ravel(),
                               [0.2, 0.3, 0.4], rtol=1e-6)
    params = mi.traverse(bsdf)
    assert "diffuse_reflectance.value" in params and "specular_reflectance.value" in params


@pytest.mark.parametrize("key", ["diffuse_reflectance.value", "specular_reflectance.value"])
def test_kd_and_ks_are_differentiable(key):
    """d(f cos)/d(kd or ks) through Dr.Jit's AD: kd/pi cos and the lobe times cos."""
    bsdf = mi.load_dict(phong(exponent=10.0, specular_reflectance=0.3))
    params = mi.traverse(bsdf)
    dr.enable_grad(params[key])
    params.update()
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(0.0, 0.0, 1.0)
    value = bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0.0, 0.0, 1.0))
    dr.backward(dr.sum(value))
    grad = np.array(dr.grad(params[key])).ravel()
    # one grey value drives R, G and B: the summed value has three times the slope
    per_channel = 1 / np.pi if key.startswith("diffuse") else 12 / (2 * np.pi)
    np.testing.assert_allclose(grad, 3 * per_channel, rtol=1e-5)


CORNELL_LIKE = """
  <shape type="cube"><transform name="to_world"><scale value="2"/></transform>
    <boolean name="flip_normals" value="true"/>{bsdf}</shape>
  <shape type="sphere"><float name="radius" value="0.6"/><point name="center" value="0, -1.4, 0"/>
    {bsdf}</shape>
  <emitter type="point"><point name="position" value="0.5, 1.5, 0.3"/>
    <rgb name="intensity" value="6"/></emitter>"""


def test_ks_zero_equals_mitsuba_diffuse_bitwise_under_path(make_scene):
    kd = "0.6, 0.4, 0.3"
    as_phong = (f'<bsdf type="phong"><rgb name="diffuse_reflectance" value="{kd}"/>'
                '<float name="specular_reflectance" value="0"/></bsdf>')
    as_diffuse = f'<bsdf type="diffuse"><rgb name="reflectance" value="{kd}"/></bsdf>'
    view = {"origin": "0, 0, 1.9", "target": "0, 0, 0", "fov": 80, "res": 24}
    a = pk.load_scene(make_scene(CORNELL_LIKE.format(bsdf=as_phong), name="p", **view))
    b = pk.load_scene(make_scene(CORNELL_LIKE.format(bsdf=as_diffuse), name="d", **view))
    image_phong = pk.render(a, "global", spp=8, seed=5).rgb
    image_diffuse = pk.render(b, "global", spp=8, seed=5).rgb
    assert image_diffuse.mean() > 0.05
    np.testing.assert_array_equal(image_phong, image_diffuse)


FURNACE = """
  <emitter type="constant"><rgb name="radiance" value="1"/></emitter>
  <shape type="sphere"><bsdf type="phong">
    <float name="diffuse_reflectance" value="{kd}"/><float name="specular_reflectance" value="{ks}"/>
    <float name="exponent" value="{alpha}"/></bsdf></shape>"""


@pytest.mark.parametrize(("kd", "ks", "alpha"), [(1.0, 0.0, 30.0), (0.5, 0.5, 10.0),
                                                 (0.0, 1.0, 100.0)])
def test_white_furnace(make_scene, kd, ks, alpha):
    """A sphere in a uniform white environment: 1 for kd = 1, never above 1."""
    scene = pk.load_scene(make_scene(FURNACE.format(kd=kd, ks=ks, alpha=alpha),
                                     origin="0, 0, 4", target="0, 0, 0", fov=30, res=16))
    rgb = pk.render(scene, "global", spp=512, seed=2).rgb[..., 0]
    on_sphere = rgb[5:11, 5:11]  # the centre of the image is on the sphere
    # 36 pixels x 512 spp: the mean's standard error is about 0.2 %.
    if ks == 0:
        assert on_sphere.mean() == pytest.approx(1.0, abs=8e-3)
    assert on_sphere.mean() <= 1.0 + 8e-3


@pytest.mark.parametrize(("props", "problem"), [
    ({"diffuse_reflectance": 0.7, "specular_reflectance": 0.5}, "would create energy"),
    ({"diffuse_reflectance": -0.1}, "negative"),
    ({"specular_reflectance": float("nan")}, "NaN"),
    ({"exponent": 0.0}, "exponent must be"),
    ({"exponent": -3.0}, "exponent must be"),
    ({"lobe": "ward"}, "lobe must be"),
    ({"diffuse_reflectance": 0.2, "specular_reflectance": 0.78, "lobe": "blinn",
      "exponent": 10.0}, "would create energy"),
])
def test_invalid_values_rejected_at_load_time(props, problem):
    with pytest.raises(Exception, match=problem):
        mi.load_dict(phong(**props))


def test_invalid_material_is_one_clean_line_from_load_scene(make_scene):
    body = ('<shape type="sphere"><bsdf type="phong"><float name="diffuse_reflectance" '
            'value="0.9"/><float name="specular_reflectance" value="0.3"/></bsdf></shape>')
    with pytest.raises(pk.PhongkitError) as info:
        pk.load_scene(make_scene(body))
    message = str(info.value)
    assert "\n" not in message and "would create energy" in message and "kd + ks" in message


def test_twosided_reflects_from_behind_like_the_front():
    one = mi.load_dict(phong(exponent=15.0, specular_reflectance=0.4))
    two = mi.load_dict(phong(exponent=15.0, specular_reflectance=0.4, twosided=True))
    wi, wo = _random_directions(500, 4), _random_directions(500, 5)
    si = dr.zeros(mi.SurfaceInteraction3f, 500)
    si.wi = wi
    front = np.array(two.eval(mi.BSDFContext(), si, wo))
    np.testing.assert_array_equal(front, np.array(one.eval(mi.BSDFContext(), si, wo)))
    si.wi = mi.Vector3f(wi.x, wi.y, -wi.z)
    back = np.array(two.eval(mi.BSDFContext(), si, mi.Vector3f(wo.x, wo.y, -wo.z)))
    np.testing.assert_array_equal(back, front)
    assert np.array(one.eval(mi.BSDFContext(), si, mi.Vector3f(wo.x, wo.y, -wo.z))).max() == 0


def test_twosided_chi2_from_behind():
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

    sample, pdf = BSDFAdapter("phong", phong(exponent=20.0, specular_reflectance=0.5,
                                             twosided=True), wi=[0.6, 0.0, -0.8])
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3)
    assert test.run(), test.messages
