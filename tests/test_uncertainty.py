"""Every number with its uncertainty (docs/design.md 3.8), and numbers that do not depend
on the lights' scale."""

from __future__ import annotations

import importlib
import json
import math

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT

import phongkit as pk
from phongkit import metrics
from phongkit.cli import main
from phongkit.decompose import decompose, fractions
from phongkit.errors import PhongkitError
from phongkit.report import _metric_function, format_error, standard_error_of

cm = importlib.import_module("phongkit.comparison")  # the module (pk.compare is the function)
POINT_LIGHT = POINT.format(id="key", pos="1, 3, 1", I="{I}")


def renders(scene: pk.Scene, seed: int, *, local_spp: int = 4, global_spp: int = 16
            ) -> tuple[dict[str, pk.Image], object]:
    """What compare renders (local, local_shadowed, the light_paths reference), and the
    terms, without the validations."""
    passes = cm.render_local_passes(scene, spp=local_spp, seed=seed, aovs=cm.LOCAL_AOVS,
                                    ao_samples=1)
    local, shadowed = passes["local"], passes["local_shadowed"]
    global_ = pk.render(scene, "global", spp=global_spp, seed=seed + cm.GLOBAL_SEED_OFFSET,
                        options={"bounces": cm.BOUNCES, "light_groups": cm.LIGHT_GROUPS})
    direct = cm.direct_of(global_)
    terms = decompose(local.rgb, local.aovs["ambient"], shadowed.rgb, direct.rgb, global_.rgb,
                      interreflection=cm.interreflection_of(global_))
    images = {"local": local, "local_shadowed": shadowed, "direct": direct, "global": global_}
    return images, terms


# ----------------------------------------------------------------------
#  Calibration: the stated standard error is the spread over seeds
# ----------------------------------------------------------------------

SEEDS = 60


def test_fraction_standard_errors_match_their_spread_over_seeds(make_scene):
    """Over 60 seeds (16x16, 4 + 16 spp) the standard deviation of a fraction matches
    the root mean square of its stated standard errors within 25 % (the spread of 60
    values is itself uncertain by ~9 %)."""
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + POINT_LIGHT.format(I="10"), res=16))
    values: dict[str, list[float]] = {"indirect_fraction": [], "shadow_leak_fraction": []}
    errors: dict[str, list[float]] = {key: [] for key in values}
    for seed in range(SEEDS):
        d = cm.decomposition_of(*renders(scene, seed), keys=["key"])
        for key in values:
            values[key].append(d[key])
            errors[key].append(d[f"{key}_se"])
    for key in values:
        spread = float(np.std(values[key], ddof=1))
        stated = math.sqrt(float(np.mean(np.square(errors[key]))))
        assert spread > 0
        assert 0.75 < stated / spread < 1.25, (key, stated, spread)


def test_ratio_standard_error_against_simulated_renders():
    """Correlated part and total sampled per pixel, the delta method against 3000
    replicates: grey (the three channels equal), so the luminance rule is exact."""
    rng = np.random.default_rng(7)
    pixels, spp, replicates = 64, 16, 3000
    scale = rng.uniform(0.5, 2.0, pixels)

    def render(n: int) -> tuple[np.ndarray, np.ndarray]:
        direct = rng.exponential(scale, (n, spp, pixels))
        part = direct * rng.uniform(0, 1, (n, spp, pixels)) ** 2  # correlated with total
        return part, direct + part

    part, total = render(replicates)
    f = part.mean(1).sum(-1) / total.mean(1).sum(-1)
    part, total = part[0], total[0]  # one render, with its moments

    def grey(a: np.ndarray) -> np.ndarray:
        return np.repeat(a[None, :, None], 3, axis=2)

    pm, tm = part.mean(0), total.mean(0)
    se = metrics.ratio_standard_error(
        grey(pm), grey(tm), grey(((part ** 2).mean(0) - pm ** 2) / (spp - 1)),
        grey(((total ** 2).mean(0) - tm ** 2) / (spp - 1)),
        grey(((part * total).mean(0) - pm * tm) / (spp - 1)))
    assert se == pytest.approx(f.std(), rel=0.15)
    assert metrics.ratio_standard_error(*(np.zeros((1, 1, 3)),) * 5) is None  # black: undefined


# ----------------------------------------------------------------------
#  relMSE and RMSE without the renders' noise
# ----------------------------------------------------------------------

def test_noise_removed_recovers_the_error_of_noise_free_images():
    """RMSE: exact in expectation whatever the noise. relMSE: its denominator keeps the
    reference's noise, so it is held at a reference with 5 % relative noise."""
    rng = np.random.default_rng(3)
    y = rng.uniform(0.05, 1.0, (128, 128, 3))  # the truth
    x = 1.1 * y  # a model 10 % too bright
    var_x, var_r = np.full(y.shape, 0.01), np.full(y.shape, 0.04)
    x_hat = x + rng.normal(0, np.sqrt(var_x))
    r_hat = y + rng.normal(0, np.sqrt(var_r))
    got = metrics.noise_removed(x_hat, r_hat, var_x, var_r)
    assert metrics.rmse(x_hat, r_hat) > 2 * metrics.rmse(x, y)  # the noise dominates raw
    assert got["rmse_noise_removed"] == pytest.approx(metrics.rmse(x, y), rel=0.05)
    rel_var_r, rel_var_x = (0.05 * y) ** 2, (0.025 * y) ** 2
    x5, r5 = x + rng.normal(0, np.sqrt(rel_var_x)), y + rng.normal(0, np.sqrt(rel_var_r))
    relmse = metrics.noise_removed(x5, r5, rel_var_x, rel_var_r)["relmse_noise_removed"]
    assert metrics.relmse(x5, r5) > 1.3 * metrics.relmse(x, y)
    assert relmse == pytest.approx(metrics.relmse(x, y), rel=0.15)
    # MAE's floor: a perfect model (x = y) against this noise
    perfect = y + rng.normal(0, np.sqrt(var_x))
    assert got["mae_noise_floor"] == pytest.approx(metrics.mae(perfect, r_hat), rel=0.02)
    assert {"relmse_noise_removed", "rmse_noise_removed", "mae_noise_floor"} <= set(
        metrics.FORMULAS)


# ----------------------------------------------------------------------
#  metrics.json and the page
# ----------------------------------------------------------------------

def test_every_fraction_has_its_standard_error_in_metrics_json_and_on_the_page(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + POINT_LIGHT.format(I="10"), res=16))
    m = pk.compare(scene, spp=4, global_spp=16).metrics
    d = m["decomposition"]
    for key in ("indirect_fraction", "shadow_leak_fraction", "ambient_fraction",
                "model_fraction", "emission_fraction", "whitted_fraction"):
        assert isinstance(d[f"{key}_se"], float) and d[f"{key}_se"] >= 0, key
    assert d["indirect_fraction_se"] > 0 and d["shadow_leak_fraction_se"] > 0
    assert len(d["per_bounce_se"]) == len(d["per_bounce"])
    assert d["per_lobe_se"].keys() == d["per_lobe"].keys()
    for kind in d["per_lobe"]:
        assert d["per_lobe_se"][kind].keys() == d["per_lobe"][kind].keys()
    row = d["per_light"]["key"]
    assert {"direct_se", "indirect_se", "shadow_leak_se"} <= set(row)
    lvg = m["local_vs_global"]
    assert 0 <= lvg["rmse_noise_removed"] <= lvg["rmse"]
    assert 0 <= lvg["relmse_noise_removed"] <= lvg["relmse"]
    assert lvg["mae_noise_floor"] > 0
    json.loads(metrics.to_json(m))

    # the page: "47.2 % ± 0.1", the standard error found by the parallel key
    m_fn = _metric_function(m)
    for key in ("decomposition.indirect_fraction", "decomposition.per_bounce.1",
                "decomposition.per_lobe.direct.diffuse", "decomposition.per_light.key.direct"):
        assert standard_error_of(m, key) is not None, key
        assert "± " in m_fn(key, "pct"), key
    assert standard_error_of(m, "local_vs_global.relmse") is None
    assert "±" not in m_fn("local_vs_global.relmse", "sig4")
    assert format_error(0.001, "pct") == "0.1" and format_error(0.0004, "pct2") == "0.04"
    assert format_error(0.0004, "pct") == "0.04"


def test_without_moments_the_standard_errors_are_absent_and_say_why(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + POINT_LIGHT.format(I="10"), res=16))
    d = cm.decomposition_of(*renders(scene, 1, local_spp=1), keys=["key"])
    assert "indirect_fraction_se" not in d and "per_bounce_se" not in d
    assert "at least 2 samples" in d["se_note"]


# ----------------------------------------------------------------------
#  The lights' scale (issue 17, item 11)
# ----------------------------------------------------------------------

def test_shadowed_pixel_fraction_does_not_depend_on_the_lights_scale(make_scene):
    counts = []
    for intensity in ("10", "1e-30", "1e30"):
        scene = pk.load_scene(make_scene(FLOOR_AND_BOX + POINT_LIGHT.format(I=intensity),
                                         res=16))
        local = pk.render(scene, "local", spp=2, seed=0, options={"aovs": "terms"})
        shadowed = pk.render(scene, "local_shadowed", spp=2, seed=0)
        terms = decompose(local.rgb, local.aovs["ambient"], shadowed.rgb, shadowed.rgb,
                          local.rgb)
        counts.append(fractions(terms, local.rgb, local.rgb)["shadowed_pixel_fraction"])
    assert counts[0] > 0.02
    assert counts == [counts[0]] * 3


def test_very_bright_lights_say_the_moments_overflowed(make_scene, capsys):
    """1e30 renders finitely; its square does not fit a float32: one line with the fix
    (exit 2), not 'check the render for NaNs'."""
    path = make_scene(FLOOR_AND_BOX + POINT_LIGHT.format(I="1e30"), res=16)
    with pytest.raises(PhongkitError, match="overflowed float32 although the render is "
                                            "finite.*scale every light"):
        pk.compare(pk.load_scene(path), spp=2, global_spp=4)
    with pytest.raises(SystemExit) as info:
        main(["compare", str(path), "-q", "--no-cache", "--spp", "2", "--global-spp", "4",
              "-o", str(path.parent / "out")])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("phongkit: error: ") and "overflowed float32" in err
    assert not (path.parent / "out").exists()  # nothing half-written


def test_dim_lights_keep_their_fractions_and_say_why_they_have_no_errors(make_scene):
    """At intensity 1e-30 the squares underflow float32: the fractions (and the shadowed
    pixels) are those of intensity 10, the standard errors absent with the reason."""
    bright, dim = (pk.compare(pk.load_scene(make_scene(
        FLOOR_AND_BOX + POINT_LIGHT.format(I=intensity), res=16)), spp=2, global_spp=4)
        .metrics["decomposition"] for intensity in ("10", "1e-30"))
    assert dim["shadowed_pixel_fraction"] == bright["shadowed_pixel_fraction"] > 0.02
    assert dim["indirect_fraction"] == pytest.approx(bright["indirect_fraction"], rel=1e-5)
    assert "indirect_fraction_se" in bright and "indirect_fraction_se" not in dim
    assert "underflowed float32" in dim["se_note"]


def test_a_sampler_that_rounds_the_count_is_recorded_with_what_it_rendered():
    """Orthogonal arrays need p^2 samples, p prime: 64 spp render 121. The image says 121,
    and its variance divides by 121 - 1: the same per-sample moments at 64 would state
    errors sqrt(120/63) = 1.38x too large."""
    from pathlib import Path

    scene = pk.load_scene(Path(__file__).parent / "corpus" / "sampler_orthogonal.xml")
    image = pk.render(scene, "local_shadowed", spp=64, options={"aovs": "moments"})
    assert image.spp == 121
    np.testing.assert_allclose(image.variance,
                               cm.moment_variance(image.rgb, image.aovs["m2"], 121))
    comparison = pk.compare(scene, spp=64, global_spp=64)
    assert comparison.metrics["spp"] == {"local": 121, "global": 121}
