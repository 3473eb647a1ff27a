"""phongkit.metrics: hand-computed values, identities, monotonicity, the z-test's error rates."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from phongkit import metrics
from phongkit.errors import ImageMismatchError, PhongkitError


def _gray(values: list[list[float]]) -> np.ndarray:
    """A 2D list of gray levels as an HxWx3 image."""
    return np.repeat(np.asarray(values, dtype=np.float64)[:, :, None], 3, axis=2)


@pytest.fixture
def ref() -> np.ndarray:
    return np.random.default_rng(7).uniform(0.05, 1.0, size=(12, 12, 3))


# ------------------------------------------------------------- hand-computed values

X = _gray([[1.0, 2.0], [3.0, 4.0]])
R = _gray([[1.0, 1.0], [1.0, 1.0]])  # errors 0, 1, 2, 3 in every channel


def test_relmse_by_hand():
    # mean((x - r)^2 / (r^2 + eps)) = (0 + 1 + 4 + 9) / 4 / (1 + 0.01)
    assert metrics.relmse(X, R) == pytest.approx(14 / 4 / 1.01, rel=1e-12)
    assert metrics.relmse(X, R, eps=1.0) == pytest.approx(14 / 4 / 2.0, rel=1e-12)
    m = metrics.relmse_map(X, R)
    assert m.shape == (2, 2, 3) and m.dtype == np.float32
    assert m[1, 1, 0] == pytest.approx(9 / 1.01, rel=1e-6)


def test_mae_rmse_and_error_maps_by_hand():
    assert metrics.mae(X, R) == pytest.approx(1.5)
    assert metrics.rmse(X, R) == pytest.approx(math.sqrt(3.5))
    np.testing.assert_array_equal(metrics.signed_error_map(R, X)[:, :, 1], [[0, -1], [-2, -3]])
    np.testing.assert_array_equal(metrics.abs_error_map(R, X)[:, :, 1], [[0, 1], [2, 3]])
    np.testing.assert_array_equal(metrics.squared_error_map(R, X)[:, :, 1], [[0, 1], [4, 9]])


def test_psnr_by_hand():
    black = _gray([[0.0, 0.0], [0.0, 0.0]])
    # one white pixel of four: mse = 1/4 -> 10 log10(4)
    assert metrics.psnr_db(_gray([[1.0, 0.0], [0.0, 0.0]]), black) == pytest.approx(
        10 * math.log10(4)
    )
    # values are clipped to [0, 1] before encoding: 7 displays as 1, -2 as 0
    assert metrics.psnr_db(_gray([[7.0, -2.0], [0.0, 0.0]]), black) == pytest.approx(
        10 * math.log10(4)
    )
    # linear 0.5 encodes to 1.055 * 0.5^(1/2.4) - 0.055 everywhere
    s = 1.055 * 0.5 ** (1 / 2.4) - 0.055
    half = _gray([[0.5, 0.5], [0.5, 0.5]])
    assert metrics.psnr_db(half, black) == pytest.approx(-20 * math.log10(s))
    assert metrics.psnr_db(half, half) == math.inf


def test_luminance():
    img = np.zeros((1, 3, 3))
    img[0, 0, 0], img[0, 1, 1], img[0, 2, 2] = 1.0, 1.0, 1.0
    np.testing.assert_allclose(metrics.luminance(img), [[0.2126, 0.7152, 0.0722]])
    assert metrics.luminance(np.ones((2, 2, 3))) == pytest.approx(np.ones((2, 2)))


# --------------------------------------------------------- perceptual metrics


@pytest.mark.parametrize("metric", ["flip", "delta_e2000"])
def test_identical_images_score_zero(ref, metric):
    mean, *rest = getattr(metrics, metric)(ref, ref.copy())
    assert mean == 0.0
    assert np.all(rest[-1] == 0.0) and rest[-1].shape == ref.shape[:2]


@pytest.mark.parametrize("metric", ["flip", "delta_e2000"])
def test_larger_difference_scores_higher(ref, metric):
    small = getattr(metrics, metric)(ref * 1.05, ref)[0]
    large = getattr(metrics, metric)(ref * 1.5, ref)[0]
    assert 0.0 < small < large


def test_flip_exposure_is_pinned_and_overridable(ref):
    default = metrics.flip(ref * 1.2, ref)[0]
    assert metrics.flip(ref * 1.2, ref, exposure=metrics.DEFAULT_FLIP_EXPOSURE)[0] == default
    assert metrics.flip(ref * 1.2, ref, exposure=(0.0, 1.0))[0] != default
    # pinned: scaling both images changes which exposures see them, so scores differ
    assert metrics.flip(ref * 12, ref * 10)[0] != pytest.approx(default)


@pytest.mark.parametrize("exposure", [(3.0, -3.0), (float("nan"), 1.0), (1.0,), "ab"])
def test_flip_rejects_bad_exposure_instead_of_exiting(ref, exposure):
    with pytest.raises(PhongkitError, match="exposure"):
        metrics.flip(ref, ref, exposure=exposure)


def test_delta_e2000_percentile_and_scale(ref):
    mean, p95, de_map = metrics.delta_e2000(ref * 1.2, ref)
    assert p95 == pytest.approx(np.percentile(de_map, 95), rel=1e-6) and p95 >= mean
    # the default scale is 1 / P99(Y(ref)): the same as passing it explicitly
    scale = 1.0 / np.percentile(metrics.luminance(ref), 99)
    assert metrics.delta_e2000(ref * 1.2, ref, scale=scale)[0] == pytest.approx(mean)
    # ... which makes the metric invariant to the images' common exposure
    assert metrics.delta_e2000(ref * 12, ref * 10)[0] == pytest.approx(mean, rel=1e-6)
    black = np.zeros_like(ref)
    assert metrics.delta_e2000(black, black) == (0.0, 0.0, pytest.approx(np.zeros((12, 12))))
    with pytest.raises(PhongkitError, match="scale"):
        metrics.delta_e2000(ref, ref, scale=0.0)


# -------------------------------------------------------------------- z-test


def _noisy(mean: np.ndarray, sd: float, seed: int) -> np.ndarray:
    return mean + np.random.default_rng(seed).normal(0.0, sd, size=mean.shape)


def test_z_test_accepts_pure_noise(ref):
    # 10 seeds x 1200 pixel-channels of unbiased noise: at alpha = 0.01 (Sidak) the
    # whole-image false-rejection rate is ~1 %; with the 99.75 % rule it is ~0.
    sd = 0.02
    big = np.tile(ref, (10, 10, 1))[:20, :20]
    for seed in range(10):
        against_exact = metrics.z_test(_noisy(big, sd, seed), big, sd**2, None)
        assert against_exact.passed and against_exact.fraction_passed >= 0.9975
        both_noisy = metrics.z_test(
            _noisy(big, sd, seed), _noisy(big, sd, seed + 100), np.full(big.shape, sd**2), sd**2
        )
        assert both_noisy.passed
    result = metrics.z_test(_noisy(big, sd, 0), big, sd**2, 0.0)
    assert result.n == big.size
    assert result.significance == pytest.approx(1 - 0.99 ** (1 / big.size))
    assert result.z_map.shape == big.shape and 0.0 < result.p_min <= 1.0


def test_z_statistic_is_calibrated(ref):
    # per pixel-channel, |z| > 2.5758 (two-sided p < 0.01) must happen ~1 % of the time
    # when both sides are noisy and their variances add
    sd, big = 0.02, np.tile(ref, (10, 10, 1))
    z = np.concatenate(
        [
            metrics.z_test(_noisy(big, sd, s), _noisy(big, sd, s + 50), sd**2, sd**2).z_map
            for s in range(4)
        ]
    )
    assert np.mean(z > 2.5758) == pytest.approx(0.01, abs=0.003)  # ~6 sigma on 57600 draws


def test_z_test_rejects_small_bias(ref):
    sd = 0.001  # noise far below the 5 % bias
    for seed in range(3):
        result = metrics.z_test(_noisy(ref * 1.05, sd, seed), ref, sd**2, None)
        assert not result.passed and result.fraction_passed < 0.5


def test_z_test_exact_images():
    img = np.zeros((2, 2, 3))
    same = metrics.z_test(img, img, None, None)
    assert same.passed and same.p_min == 1.0
    assert not metrics.z_test(img + 1e-3, img, None, 0).passed  # min_var floor 1e-8


def test_z_test_validates_variances():
    img = np.zeros((2, 2, 3))
    with pytest.raises(PhongkitError, match="negative"):
        metrics.z_test(img, img, -1.0, None)
    with pytest.raises(PhongkitError, match="shape"):
        metrics.z_test(img, img, np.zeros((2, 2)), None)
    with pytest.raises(ImageMismatchError):
        metrics.z_test(img, np.zeros((2, 3, 3)), None, None)


# ---------------------------------------------------------- relative std error


def test_mean_relative_standard_error():
    mean = _gray([[1.0, 2.0], [0.5, 0.0]])
    var_y = np.array([[0.01, 0.04], [0.0025, 1e-8]])
    # sd(Y)/max(|Y|, 1e-3) = 0.1, 0.1, 0.1, 1e-4/1e-3 = 0.1
    assert metrics.mean_relative_standard_error(mean, var_y) == pytest.approx(0.1)
    # per-channel variances of a gray image: sd(Y) = sum_c w_c sd_c = sd
    var_rgb = np.repeat(var_y[:, :, None], 3, axis=2)
    assert metrics.mean_relative_standard_error(mean, var_rgb) == pytest.approx(0.1)
    with pytest.raises(PhongkitError, match="shape"):
        metrics.mean_relative_standard_error(mean, np.zeros((3, 3)))


# ----------------------------------------------------------- summary, validation


def test_summary_is_json_ready(ref):
    s = metrics.summary(ref * 1.1, ref)
    assert set(s) == {
        "relmse", "mae", "rmse", "psnr_db", "flip", "delta_e2000_mean", "delta_e2000_p95"
    }  # fmt: skip
    assert all(type(v) is float and v > 0 for v in s.values())
    json.dumps(s, allow_nan=False)
    same = metrics.summary(ref, ref)
    assert same["psnr_db"] is None
    assert all(v == 0.0 for k, v in same.items() if k != "psnr_db")
    json.dumps(same, allow_nan=False)


@pytest.mark.parametrize(
    "fn",
    [
        metrics.relmse, metrics.relmse_map, metrics.mae, metrics.rmse, metrics.psnr_db,
        metrics.abs_error_map, metrics.squared_error_map, metrics.signed_error_map,
        metrics.flip, metrics.delta_e2000, metrics.summary,
    ],
)  # fmt: skip
def test_every_metric_validates_inputs(fn):
    img = np.ones((2, 2, 3))
    with pytest.raises(ImageMismatchError, match="size mismatch"):
        fn(img, np.ones((2, 3, 3)))
    nan = img.copy()
    nan[0, 0, 1] = np.nan
    with pytest.raises(PhongkitError, match="NaN"):
        fn(nan, img)
    with pytest.raises(PhongkitError, match="NaN"):
        fn(img, nan)
    with pytest.raises(PhongkitError, match="HxWx3"):
        fn(np.ones((2, 2)), np.ones((2, 2)))


def test_metrics_do_not_import_colour_science(ref):
    """colour-science takes a second to import: the metrics use phongkit.colorimetry."""
    code = ("import sys, numpy as np; from phongkit import metrics; x = np.ones((4, 4, 3)); "
            "metrics.summary(x * 0.5, x); print('colour' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


@pytest.mark.parametrize("dof", [1, 3, 15, 63, 1023, 65535, None])
def test_student_and_normal_tails_match_scipy(dof):
    stats = pytest.importorskip("scipy.stats")
    law = stats.norm if dof is None else stats.t(dof)
    for x in (0.0, 1e-6, 0.3, 1.0, 3.5, 7.0, 20.0, 100.0, -2.0):
        assert metrics.tail_sf(x, dof) == pytest.approx(law.sf(x), rel=1e-10, abs=1e-300)
    for q in (0.49, 1e-3, 2.5e-9, 1e-15, 1e-30):
        assert metrics.tail_isf(q, dof) == pytest.approx(law.isf(q), rel=1e-10)
    assert metrics.tail_isf(0.5, dof) == 0.0
    with pytest.raises(PhongkitError, match="tail probability"):
        metrics.tail_isf(0.7, dof)


def test_z_test_does_not_import_scipy():
    """scipy.stats takes 0.6 s to import: the z-test evaluates its two tails itself."""
    code = ("import sys, numpy as np; from phongkit import metrics; x = np.ones((8, 8, 3)); "
            "metrics.z_test(x, x * 1.01, 1e-4, 1e-4, dof=15); print('scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"
