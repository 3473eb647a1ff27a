"""phongkit.testing, `phongkit diff` and the pytest plugin: they fail when they should.

What is shown here (numbers in the assertions):

- a 1 % brightness change, a moved highlight, a missing shadow and a single hot pixel
  are each caught by the metric/threshold that suits it, while an identical re-render
  and a smaller, benign change pass the same thresholds;
- the z-test: 0 false positives in 400 seeds of pure Gaussian noise with exact
  variances under Mitsuba's rule, the Sidak family-wise rate ~alpha (1 %) with
  pass_fraction 1, at most ~1 % with variances estimated from 32 passes; a 5 % bias is
  caught in every seed at 2048 spp (relative per-sample sd 1), not at 256 spp; on the
  Cornell box `direct` re-renders with other seeds pass and a 5 % bias is caught at
  64 spp;
- determinism: same scene, technique, spp, seed and variant -> bit-identical pixels, in
  one process and across processes, for all four techniques;
- `phongkit diff` exit codes 0/1/2/3/4 including a truncated EXR and other dimensions;
- the plugin from a fresh project (a pytest subprocess, no conftest).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT

import phongkit as pk
from phongkit import testing
from phongkit.cli import main
from phongkit.errors import ExrFileError, ImageMismatchError, PhongkitError
from phongkit.exr import read_exr, write_exr
from phongkit.raster.context import gl_available
from phongkit.testing import (
    ImagesDifferError,
    ImageWarning,
    assert_images_close,
    assert_unbiased,
    compare_images,
    unbiased_test,
)

# ------------------------------------------------------------------ rendered cases


@pytest.fixture(scope="module")
def renders(tmp_path_factory) -> dict[str, np.ndarray]:
    """A phong floor and a box lit by a point light (32x32, 16 spp), and its variations."""
    from conftest import scene_xml

    folder = tmp_path_factory.mktemp("scenes")

    def scene(light_pos: str, name: str) -> pk.Scene:
        path = folder / f"{name}.xml"
        path.write_text(scene_xml(FLOOR_AND_BOX + POINT.format(id="key", pos=light_pos,
                                                               I="10"), res=32, spp=16))
        return pk.load_scene(path)

    base, moved = scene("1, 3, 1", "base"), scene("1.15, 3, 1", "moved")
    reference = pk.render(base, "local_shadowed", seed=0)
    hot = reference.rgb.copy()
    hot[10, 20] += 5.0  # x = 20, y = 10
    return {
        "reference": reference.rgb,
        "image": reference,
        "same": pk.render(base, "local_shadowed", seed=0).rgb,
        "bright": reference.rgb * 1.01,
        "slightly_bright": reference.rgb * 1.002,
        "moved_highlight": pk.render(moved, "local_shadowed", seed=0).rgb,
        "no_shadow": pk.render(base, "local", seed=0).rgb,  # local: shadows off (ambient 0)
        "hot_pixel": hot,
    }


#: case -> (tolerances that suit it, what it is caught by)
CASES = {
    # a uniform change: every lit pixel is 1 % off, i.e. rel ~ 0.009 > 0.005
    "bright": dict(metric="rel", fail=0.005, failpercent=10),
    # a local change, large where it happens (rel up to 0.75, p90 0.06)
    "moved_highlight": dict(metric="rel", fail=0.05, failpercent=2),
    # a region off by up to 0.15 in radiance, a few % of the pixels
    "no_shadow": dict(metric="abs", fail=0.01, failpercent=1),
    # one pixel: only hardfail sees it (1 pixel of 1024 is within failpercent 1)
    "hot_pixel": dict(metric="abs", fail=0.01, failpercent=1, hardfail=1.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_change_is_caught_by_its_metric(renders, case, tmp_path):
    tolerances = CASES[case]
    with pytest.raises(ImagesDifferError) as info:
        assert_images_close(renders[case], renders["reference"], output_dir=tmp_path,
                            **tolerances)
    message = str(info.value)
    assert f"metric {tolerances['metric']}" in message
    assert "worst pixel (x=" in message and "actual (" in message
    assert "x the threshold" in message  # how far over
    for name in ("actual.exr", "reference.exr", "difference.exr"):
        assert (tmp_path / name).is_file() and name in message
    assert str(tmp_path) in message
    # the same tolerances accept the identical re-render
    assert_images_close(renders["same"], renders["reference"], **tolerances)


def test_benign_changes_pass_the_same_tolerances(renders):
    assert_images_close(renders["slightly_bright"], renders["reference"], **CASES["bright"])
    # the hot pixel is under failpercent: without hardfail it is not seen
    loose = {k: v for k, v in CASES["hot_pixel"].items() if k != "hardfail"}
    assert_images_close(renders["hot_pixel"], renders["reference"], **loose)


def test_hot_pixel_message_locates_it(renders):
    with pytest.raises(ImagesDifferError) as info:
        assert_images_close(renders["hot_pixel"], renders["reference"], metric="abs",
                            fail=0.01, failpercent=1, hardfail=1.0)
    message = str(info.value)
    assert "worst pixel (x=20, y=10)" in message
    assert "hardfail 1" in message and "5x the threshold" in message
    result = info.value.result
    assert result.worst_xy == (20, 10) and result.n_over_fail == 1
    assert Path(info.value.files["difference"]).parent.name.startswith("phongkit-diff-")


def test_missing_shadow_is_caught_by_a_global_metric_too(renders):
    with pytest.raises(ImagesDifferError, match=r"mean_relmse = 0\.0\d+ > fail 0\.001"):
        assert_images_close(renders["no_shadow"], renders["reference"], metric="mean_relmse",
                            fail=1e-3)


def test_difference_exr_has_signed_difference_and_maps(renders, tmp_path):
    with pytest.raises(ImagesDifferError):
        assert_images_close(renders["no_shadow"], renders["reference"], output_dir=tmp_path,
                            metric="abs", fail=0.01)
    diff = read_exr(tmp_path / "difference.exr")
    np.testing.assert_allclose(diff.rgb, renders["no_shadow"] - renders["reference"],
                               atol=1e-6)
    assert set(diff.aovs) >= {"abs", "error", "over_fail"}
    assert diff.attributes["metric"] == "abs" and diff.attributes["verdict"] == "failure"
    np.testing.assert_array_equal(read_exr(tmp_path / "actual.exr").rgb, renders["no_shadow"])


# -------------------------------------------------------------- idiff semantics


def _image(n_off: int, amount: float) -> tuple[np.ndarray, np.ndarray]:
    """A 10x10 reference and a copy with ``n_off`` pixels raised by ``amount``."""
    ref = np.full((10, 10, 3), 0.5, np.float32)
    actual = ref.copy()
    actual.reshape(-1, 3)[:n_off] += amount
    return actual, ref


def test_failpercent_and_hardfail_follow_idiff():
    actual, ref = _image(3, 0.1)  # 3 % of the pixels off by 0.1
    assert compare_images(actual, ref, metric="abs", fail=0.05).verdict == "failure"
    assert compare_images(actual, ref, metric="abs", fail=0.05, failpercent=3).verdict == "ok"
    assert compare_images(actual, ref, metric="abs", fail=0.05,
                          failpercent=2.9).verdict == "failure"
    assert compare_images(actual, ref, metric="abs", fail=0.05, failpercent=5,
                          hardfail=0.09).verdict == "failure"
    assert compare_images(actual, ref, metric="abs", fail=0.2).verdict == "ok"


def test_warning_between_warn_and_fail():
    actual, ref = _image(3, 0.1)
    with pytest.warns(ImageWarning, match="warn 0.01"):
        result = assert_images_close(actual, ref, metric="abs", fail=0.5, warn=0.01)
    assert result.verdict == "warning" and result.passed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert_images_close(actual, ref, metric="abs", fail=0.5, warn=0.01, warnpercent=5)
        assert_images_close(actual, ref, metric="abs", fail=0.5)  # no warn threshold


def test_per_pixel_metrics_by_hand():
    ref = np.array([[[1.0, 0.5, 0.0]]])
    actual = np.array([[[1.1, 0.5, 0.02]]])
    abs_ = compare_images(actual, ref, metric="abs", fail=1).worst_error
    rel = compare_images(actual, ref, metric="rel", fail=1).worst_error
    relmse = compare_images(actual, ref, metric="relmse", fail=1).worst_error
    assert abs_ == pytest.approx(0.1)
    assert rel == pytest.approx(max(0.1 / 1.01, 0.02 / 0.01))
    assert relmse == pytest.approx((0.01 / 1.01 + 0 + 0.0004 / 0.01) / 3)


@pytest.mark.parametrize(("metric", "fail", "ok"), [
    ("mean_relmse", 1e-3, False), ("mean_relmse", 1e-2, True),
    ("mae", 1e-3, False), ("mae", 0.02, True),
    ("rmse", 1e-2, False), ("rmse", 0.05, True),
    ("psnr", 40.0, False), ("psnr", 20.0, True),
    ("flip", 0.01, False), ("flip", 0.2, True),
    ("delta_e", 0.3, False), ("delta_e", 10.0, True),
])
def test_global_metrics_are_thresholds(metric, fail, ok):
    actual, ref = _image(10, 0.1)
    result = compare_images(actual, ref, metric=metric, fail=fail)
    assert result.kind == "global" and (result.verdict == "ok") is ok, result.message()
    if metric == "psnr":
        assert result.value == pytest.approx(pk.metrics.psnr_db(actual, ref))
        if not ok:
            assert "dB below it" in result.reasons[0]


def test_inputs_arrays_images_and_paths(renders, tmp_path):
    path = renders["image"].save(tmp_path / "ref.exr")
    for reference in (path, str(path), read_exr(path), renders["image"], renders["reference"]):
        assert assert_images_close(renders["same"], reference, metric="abs").verdict == "ok"
    gray = np.full((4, 4), 0.25)
    assert_images_close(gray, np.full((4, 4, 3), 0.25), metric="abs")


def test_bad_inputs_are_clear_errors(tmp_path):
    ref = np.zeros((4, 4, 3))
    with pytest.raises(ImageMismatchError, match="size mismatch"):
        assert_images_close(np.zeros((4, 5, 3)), ref)
    with pytest.raises(ExrFileError, match="no such file"):
        assert_images_close(tmp_path / "missing.exr", ref)
    with pytest.raises(PhongkitError, match="unknown metric 'ssim'"):
        assert_images_close(ref, ref, metric="ssim")
    with pytest.raises(PhongkitError, match="global metric"):
        assert_images_close(ref, ref, metric="flip", failpercent=1)
    with pytest.raises(ImageMismatchError, match="HxWx3"):
        assert_images_close(np.zeros((4, 4, 4)), ref)


def test_nan_pixels_fail():
    ref = np.full((4, 4, 3), 0.5)
    actual = ref.copy()
    actual[1, 2, 0] = np.nan
    with pytest.raises(ImagesDifferError, match="1 pixels are NaN or infinite"):
        assert_images_close(actual, ref, metric="abs", fail=1.0, failpercent=10, hardfail=9)
    with pytest.raises(ImagesDifferError, match="undefined"):
        assert_images_close(actual, ref, metric="mean_relmse", fail=1.0)


# ------------------------------------------------------------------------- z-test


@pytest.fixture(scope="module")
def cornell_direct():
    """Cornell box `direct` at 16x16: an 8192 spp reference with its variance (from the
    second moments of light_paths)."""
    scene = pk.load_scene("cornell_box", res=16, spp=4)
    mean = pk.render(scene, "direct", spp=256 * 32, seed=0)
    return scene, mean, mean.variance


def test_rerender_with_other_seeds_passes_and_bias_is_caught(cornell_direct):
    scene, mean, variance = cornell_direct
    for seed in range(1000, 1005):
        image = pk.render(scene, "direct", spp=64, seed=seed)
        result = assert_unbiased(image, mean, variance)  # spp from image, reference's too
        assert result.spp == 64 and result.reference_spp == 256 * 32
        with pytest.raises(ImagesDifferError) as info:
            assert_unbiased(image.rgb * 1.05, mean, variance, spp=64)
        message = str(info.value)
        assert "pixel-channels fail" in message and "worst z = " in message
        ratio = float(re.search(r"mean actual / mean reference = ([\d.]+);", message)[1])
        assert 1.02 < ratio < 1.08  # 1.05 times this render's own noise
        assert info.value.result.worst_z > info.value.result.z_critical


def _noise_trial(seed: int, *, spp: int, ref_spp: int, bias: float = 0.0,
                 passes: int | None = None, pass_fraction: float = 0.9975) -> bool:
    """Pure Gaussian noise around a fixed 16x16 image, per-sample relative sd 1."""
    rng = np.random.default_rng(seed)
    mu = np.random.default_rng(123).uniform(0.05, 1.0, (16, 16, 3))
    sample_var = mu ** 2
    if passes:
        pass_means = mu + rng.standard_normal((passes, *mu.shape)) * np.sqrt(
            sample_var * passes / ref_spp)
        ref, var_ref = pass_means.mean(0), pass_means.var(0, ddof=1) / passes
    else:
        ref = mu + rng.standard_normal(mu.shape) * np.sqrt(sample_var / ref_spp)
        var_ref = sample_var / ref_spp
    actual = mu * (1 + bias) + rng.standard_normal(mu.shape) * np.sqrt(sample_var / spp)
    return unbiased_test(actual, ref, var_ref, spp=spp, reference_spp=ref_spp,
                         pass_fraction=pass_fraction).passed


def test_z_test_false_positive_rate_on_pure_noise():
    # Mitsuba's rule with exact variances: no false alarm in 400 seeds.
    assert sum(not _noise_trial(s, spp=64, ref_spp=4096) for s in range(400)) == 0
    # Pure Sidak (every pixel-channel must pass): the family-wise rate is alpha = 1 %.
    n = 2000
    rate = sum(not _noise_trial(s, spp=64, ref_spp=4096, pass_fraction=1.0)
               for s in range(n)) / n
    assert 0.003 <= rate <= 0.018, rate
    # Variances estimated from 32 independent passes: still rare.
    rate = sum(not _noise_trial(s, spp=64, ref_spp=4096 * 32, passes=32)
               for s in range(1000)) / 1000
    assert rate <= 0.015, rate


def test_z_test_catches_a_5_percent_bias_at_2048_spp():
    caught = [not _noise_trial(s, spp=2048, ref_spp=2048 * 64, bias=0.05) for s in range(20)]
    assert all(caught)
    # ... and the power it has at 256 spp is small: the test cannot see what noise hides
    assert sum(not _noise_trial(s, spp=256, ref_spp=256 * 64, bias=0.05)
               for s in range(20)) <= 4


def test_unbiased_reads_variance_and_spp_from_an_exr(cornell_direct, tmp_path):
    scene, mean, variance = cornell_direct
    path = write_exr(tmp_path / "ref.exr", mean.rgb, aovs={"variance": variance},
                     attributes=mean.metadata)
    image = pk.render(scene, "direct", spp=64, seed=2000)
    write_exr(tmp_path / "img.exr", image.rgb, attributes=image.metadata)
    result = assert_unbiased(tmp_path / "img.exr", path)
    assert result.reference_spp == 256 * 32 and result.spp == 64
    # an explicit actual variance replaces the spp rule
    assert_unbiased(image, path, actual_variance=variance * 128)


def test_unbiased_needs_to_know_the_noise():
    ref = np.full((4, 4, 3), 0.5)
    with pytest.raises(PhongkitError, match="variance"):
        assert_unbiased(ref, ref)
    with pytest.raises(PhongkitError, match="spp="):
        assert_unbiased(ref, ref, np.full((4, 4, 3), 1e-4))


# -------------------------------------------------------------------- determinism


DETERMINISM_SCRIPT = """
import sys, phongkit as pk
scene = pk.load_scene("cornell_box_area", res=16, spp=4)
for technique in sys.argv[2:]:
    pk.render(scene, technique, seed=7).save(f"{sys.argv[1]}/{technique}.exr")
"""


def test_renders_are_bit_identical_run_after_run(tmp_path):
    scene = pk.load_scene("cornell_box_area", res=16, spp=4)
    # raster draws with OpenGL where an EGL context can be made (tests/test_raster.py)
    names = [t for t in pk.TECHNIQUES if t != "raster" or gl_available()[0]]
    subprocess.run([sys.executable, "-c", DETERMINISM_SCRIPT, str(tmp_path), *names],
                   check=True, timeout=120)
    for technique in names:
        first = pk.render(scene, technique, seed=7)
        again = pk.render(scene, technique, seed=7)
        other_process = read_exr(tmp_path / f"{technique}.exr")
        assert first.rgb.tobytes() == again.rgb.tobytes(), technique
        assert first.rgb.tobytes() == other_process.rgb.tobytes(), technique
        assert other_process.attributes["variant"] == first.variant
        # and the seed matters (an area light: every Monte Carlo technique is noisy here;
        # raster draws one deterministic frame)
        if pk.TECHNIQUES[technique].renderer is None:
            assert not np.array_equal(first.rgb, pk.render(scene, technique, seed=8).rgb)


# ---------------------------------------------------------------- phongkit diff


def _diff(args: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main(["diff", *map(str, args)])
    out, err = capsys.readouterr()
    return info.value.code, out, err


@pytest.fixture
def diff_files(renders, tmp_path) -> dict[str, Path]:
    files = {name: write_exr(tmp_path / f"{name}.exr", renders[name])
             for name in ("reference", "same", "bright", "moved_highlight", "no_shadow",
                          "hot_pixel")}
    files["small"] = write_exr(tmp_path / "small.exr", renders["reference"][:16])
    data = files["reference"].read_bytes()
    files["truncated"] = tmp_path / "truncated.exr"
    files["truncated"].write_bytes(data[: len(data) // 2])
    files["text"] = tmp_path / "text.exr"
    files["text"].write_text("not an image")
    files["missing"] = tmp_path / "missing.exr"
    return files


@pytest.mark.parametrize(("test", "options", "code", "verdict"), [
    ("same", [], 0, "PASS"),
    # under --fail, over idiff's default warn 1e-6: a warning
    ("bright", ["--fail", "0.05"], 1, "WARNING"),
    ("bright", ["--metric", "rel", "--fail", "0.005", "--failpercent", "10"], 2, "FAILURE"),
    ("moved_highlight", ["--metric", "rel", "--fail", "0.05", "--failpercent", "2"], 2,
     "FAILURE"),
    ("no_shadow", ["--fail", "0.01", "--failpercent", "1"], 2, "FAILURE"),
    ("hot_pixel", ["--fail", "0.01", "--failpercent", "1", "--warn", "10"], 0, "PASS"),
    ("hot_pixel", ["--fail", "0.01", "--failpercent", "1", "--hardfail", "1"], 2, "FAILURE"),
    ("no_shadow", ["--metric", "mean_relmse", "--fail", "1e-3"], 2, "FAILURE"),
    ("no_shadow", ["--metric", "psnr", "--fail", "20"], 0, "PASS"),
])
def test_diff_verdicts_and_exit_codes(diff_files, capsys, test, options, code, verdict):
    status, out, err = _diff([diff_files["reference"], diff_files[test], *options], capsys)
    assert status == code, out + err
    assert out.strip().splitlines()[-1] == verdict
    for label in ("relMSE", "MAE", "RMSE", "PSNR", "max |a-r|"):
        assert label in out
    assert "FLIP" not in out and "CIEDE2000" not in out  # computed only when asked for
    metric = options[options.index("--metric") + 1] if "--metric" in options else "abs"
    assert (f"{metric} = " if metric in ("mean_relmse", "psnr") else "pixels (") in out


def test_diff_hot_pixel_report(diff_files, capsys):
    _, out, _ = _diff([diff_files["reference"], diff_files["hot_pixel"], "--hardfail", "1"],
                      capsys)
    assert re.search(r"max \|a-r\| +5 at \(x=20, y=10\)", out), out
    assert "worst pixel (x=20, y=10)" in out and "> hardfail 1" in out


@pytest.mark.parametrize(("test", "code", "needle"), [
    ("small", 3, "size mismatch"),
    ("truncated", 4, "truncated or corrupt"),
    ("text", 4, "not an OpenEXR file"),
    ("missing", 4, "no such file"),
])
def test_diff_file_errors(diff_files, capsys, test, code, needle):
    status, out, err = _diff([diff_files["reference"], diff_files[test]], capsys)
    assert status == code
    errors = [line for line in err.splitlines() if line.startswith("phongkit: error:")]
    assert len(errors) == 1 and needle in errors[0], err
    assert "PASS" not in out and "FAILURE" not in out  # (OpenEXR itself may print a warning)


def test_diff_writes_difference_images(diff_files, capsys, tmp_path):
    status, out, _ = _diff([diff_files["reference"], diff_files["no_shadow"], "--fail", "0.01",
                            "-o", tmp_path / "d"], capsys)
    assert status == 2 and "difference.exr" in out
    assert read_exr(tmp_path / "d" / "difference.exr").aovs["over_fail"].sum() > 0


def test_diff_bad_metric_is_a_usage_error(diff_files, capsys):
    status, _, err = _diff([diff_files["reference"], diff_files["same"], "--metric", "ssim"],
                           capsys)
    # idiff's code for usage errors: 2 would read as FAILURE
    assert status == 4 and err.startswith("phongkit: error: Invalid value for '--metric': 'ssim'")


# --------------------------------------------------------- the plugin, from outside

USER_TEST = '''
import os
import numpy as np

def image():
    y, x = np.mgrid[0:8, 0:8] / 8.0
    rgb = np.stack([x, y, 0.5 + 0 * x], axis=-1).astype(np.float32)
    return rgb * float(os.environ.get("PK_GAIN", "1"))

def test_ramp(phongkit_reference):
    if os.environ.get("PK_VARIANT"):
        import mitsuba as mi
        mi.set_variant(os.environ["PK_VARIANT"])
    phongkit_reference("ramp", image())

def test_noisy(phongkit_reference):
    rng = np.random.default_rng(int(os.environ.get("PK_SEED", "0")))
    mean = image() + 0.1
    if phongkit_reference.updating:  # a 64x better estimate, with its variance
        phongkit_reference("noisy", mean + rng.normal(0, 0.01 / 8, mean.shape),
                           variance=np.full(mean.shape, (0.01 / 8) ** 2))
    else:
        phongkit_reference("noisy", mean + rng.normal(0, 0.01, mean.shape),
                           actual_variance=0.01 ** 2)
'''


def _pytest(project: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    environment.update(env)
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rs",
                           "test_user.py", *args], cwd=project, env=environment,
                          capture_output=True, text=True, timeout=120)


def test_plugin_in_a_fresh_project(tmp_path):
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_user.py").write_text(textwrap.dedent(USER_TEST))
    refs = project / "tests" / "references"

    missing = _pytest(project)
    assert missing.returncode == 1
    assert "does not exist" in missing.stdout and "--phongkit-update-refs" in missing.stdout

    update = _pytest(project, "--phongkit-update-refs", PK_VARIANT="scalar_rgb")
    assert update.returncode == 0, update.stdout + update.stderr
    assert "wrote 2 reference(s)" in update.stdout
    assert read_exr(refs / "ramp.exr").attributes["variant"] == "scalar_rgb"
    assert "variance" in read_exr(refs / "noisy.exr").aovs
    assert (refs / "ramp.sha256").read_text().endswith("  ramp.exr\n")

    check = _pytest(project, PK_VARIANT="scalar_rgb", PK_SEED="5")
    assert check.returncode == 0, check.stdout + check.stderr
    assert "2 passed" in check.stdout

    # another variant: the deterministic reference is skipped, the noisy one still tested
    other = _pytest(project, PK_VARIANT="llvm_ad_rgb", PK_SEED="5")
    assert other.returncode == 0 and "1 passed, 1 skipped" in other.stdout, other.stdout
    assert "rendered in scalar_rgb and this run uses llvm_ad_rgb" in other.stdout

    brighter = _pytest(project, PK_VARIANT="scalar_rgb", PK_GAIN="1.05")
    assert brighter.returncode == 1
    assert "2 failed" in brighter.stdout
    assert "phongkit image differences" in brighter.stdout
    assert "difference.exr" in brighter.stdout and "metric abs" in brighter.stdout
    assert "z-test" in brighter.stdout

    data = bytearray((refs / "ramp.exr").read_bytes())
    data[-10] ^= 0xFF
    (refs / "ramp.exr").write_bytes(bytes(data))
    corrupt = _pytest(project, PK_VARIANT="scalar_rgb")
    assert corrupt.returncode == 1
    assert f"phongkit reference {refs / 'ramp.exr'} is corrupt" in corrupt.stdout
    assert "regenerate it with: python -m pytest test_user.py::test_ramp " \
           "--phongkit-update-refs" in corrupt.stdout
    assert "Traceback" not in corrupt.stdout


def test_plugin_references_folder_from_the_ini(tmp_path):
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_user.py").write_text(textwrap.dedent(USER_TEST))
    (project / "pytest.ini").write_text("[pytest]\nphongkit_references = refs/golden\n")
    update = _pytest(project, "--phongkit-update-refs", "-k", "ramp")
    assert update.returncode == 0, update.stdout + update.stderr
    assert (project / "refs" / "golden" / "ramp.exr").is_file()
    assert _pytest(project, "-k", "ramp").returncode == 0


# ----------------------------------------------- phongkit diff and the kit: one verdict


def _exr(path: Path, channels: dict[str, np.ndarray]) -> Path:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}
                 ).write(str(path))
    return path


def _rgb(value: np.ndarray, **layers: np.ndarray) -> dict[str, np.ndarray]:
    channels = {c: value[..., i] for i, c in enumerate("RGB")}
    for name, arr in layers.items():
        channels.update({f"{name}.{c}": arr[..., i] for i, c in enumerate("RGB")}
                        if arr.ndim == 3 else {name: arr})
    return channels


def test_nan_matches_nan_and_inf_matches_inf_as_in_idiff(tmp_path, capsys):
    img = np.random.default_rng(2).random((6, 6, 3)).astype(np.float32)
    img[1, 2, 0], img[3, 3, 1], img[4, 4, 2] = np.nan, np.inf, -np.inf
    a = _exr(tmp_path / "nan.exr", _rgb(img))
    status, out, err = _diff([a, a], capsys)
    assert status == 0 and out.strip().endswith("PASS"), out + err
    assert compare_images(img, img.copy(), metric="abs").verdict == "ok"
    for metric in ("mean_relmse", "psnr"):  # the matched pixels count as equal
        assert compare_images(img, img.copy(), metric=metric).verdict == "ok", metric
    other = img.copy()
    other[3, 3, 1] = -np.inf  # +inf against -inf, and NaN against a number, fail
    other[1, 2, 0] = 0.5
    result = compare_images(other, img, metric="abs", fail=1.0)
    assert result.verdict == "failure" and result.n_nonfinite == 2


def test_diff_compares_every_layer_both_files_have(tmp_path, capsys):
    img = np.random.default_rng(3).random((6, 6, 3)).astype(np.float32)
    plain = _exr(tmp_path / "plain.exr", _rgb(img))
    foo = _exr(tmp_path / "foo.exr", _rgb(img, foo=img))
    status, _, err = _diff([plain, foo], capsys)
    assert status == 3 and "channel mismatch" in err and "layer foo (R, G, B)" in err, err
    assert "--ignore-extra-layers" in err
    status, out, _ = _diff([plain, foo, "--ignore-extra-layers"], capsys)
    assert status == 0 and out.strip().endswith("PASS")
    with pytest.raises(ImageMismatchError, match="layer foo"):
        compare_images(foo, plain)
    assert compare_images(foo, plain, ignore_extra_layers=True).verdict == "ok"
    # a layer both have is compared
    foo2 = _exr(tmp_path / "foo2.exr", _rgb(img, foo=img * 1.5))
    status, out, _ = _diff([foo, foo2], capsys)
    assert status == 2 and "channel foo.R differs" in out, out


def test_compare_images_and_diff_agree_on_rgba(tmp_path, capsys):
    img = np.random.default_rng(4).random((6, 6, 3)).astype(np.float32)
    a = _exr(tmp_path / "a.exr", _rgb(img, A=np.ones((6, 6))))
    b = _exr(tmp_path / "b.exr", _rgb(img * (1 + 1e-5), A=np.zeros((6, 6))))
    status, out, _ = _diff([a, b, "--fail", "0.01"], capsys)
    assert status == 2 and "alpha differs" in out
    # the same files in Python: the same verdict (before, the alpha check and idiff's warn
    # default lived in the command line only)
    assert compare_images(b, a, fail=0.01, metric="abs").verdict == "failure"
    c = _exr(tmp_path / "c.exr", _rgb(img * (1 + 1e-5), A=np.ones((6, 6))))
    status, out, _ = _diff([a, c, "--fail", "0.01"], capsys)
    assert status == 1 and testing.diff_images(a, c, testing.Tolerances(
        metric="abs", fail=0.01)).verdict == "warning"


def test_tolerances_one_value_or_the_seven_keywords():
    ref = np.full((4, 4, 3), 0.5)
    actual = ref.copy()
    actual[0, 0] = 0.6
    tol = testing.Tolerances(metric="abs", fail=0.05, failpercent=10)
    by_value = compare_images(actual, ref, tol)
    by_keywords = compare_images(actual, ref, metric="abs", fail=0.05, failpercent=10)
    assert by_value.verdict == by_keywords.verdict == "ok"
    assert by_value.tolerances == by_keywords.tolerances == tol
    assert compare_images(actual, ref, tol, failpercent=1).verdict == "failure"
    with pytest.raises(TypeError, match="unknown tolerance keywords"):
        compare_images(actual, ref, tol, fial=1)
    with pytest.raises(PhongkitError, match="global metric"):
        compare_images(actual, ref, metric="mae", failpercent=1)


def test_the_plugin_passes_the_tolerance_fields():
    from dataclasses import fields

    from phongkit import pytest_plugin

    assert pytest_plugin._CLOSE_KEYS == {f.name for f in fields(testing.Tolerances)}
    testing.Tolerances.of(**pytest_plugin.DEFAULT_TOLERANCES).checked()
