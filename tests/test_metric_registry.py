"""The metric registry: one record per metric, read by everything that names a metric."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import run_cli

import phongkit as pk
from phongkit import metric_registry, metrics, testing
from phongkit.metric_registry import GLOBAL, Metric


@pytest.fixture
def peak_metric():
    """A test-only metric, registered for one test: the largest value of the image."""
    metric = metric_registry.register(Metric(
        "test_peak", "test peak value", "max(x) (a test-only metric)", GLOBAL, 100.0,
        lambda p: p.max_abs_map(), value=lambda p: float(p.x.max()),
        aliases=("test_peak_alias",), summary_key="test_peak"))
    yield metric
    metric_registry.unregister(metric.name)


def test_a_registered_metric_is_in_diff_help_and_usable(peak_metric, tmp_path, capsys):
    code, out, _ = run_cli(["diff", "--help"], capsys)
    assert code == 0 and "test_peak" in out
    from phongkit.exr import write_exr

    a = write_exr(tmp_path / "a.exr", np.full((4, 4, 3), 0.5, np.float32))
    code, out, _ = run_cli(["diff", a, a, "--metric", "test_peak_alias"], capsys)
    assert code == 0 and "test peak value  0.5" in out, out
    code, out, _ = run_cli(["diff", a, a, "--metric", "test_peak", "--fail", "0.1"], capsys)
    assert code == 2 and "test_peak = 0.5 > fail 0.1" in out, out


def test_a_registered_metric_is_in_metrics_json_and_the_report(peak_metric, tmp_path):
    from phongkit.report import write_report

    comparison = pk.compare(pk.load_scene("cornell_box", res=16), spp=2, global_spp=4)
    comparison.save(tmp_path / "c")
    saved = json.loads((tmp_path / "c" / "metrics.json").read_text())
    peak = float(comparison.images["local"].rgb.max())
    assert saved["local_vs_global"]["test_peak"] == pytest.approx(peak)
    assert saved["formulas"]["test_peak"] == peak_metric.formula
    write_report([comparison], tmp_path / "r")
    html = (tmp_path / "r" / "cornell_box" / "index.html").read_text()
    assert "test peak value" in html and "max(x) (a test-only metric)" in html
    assert 'data-metric="local_vs_global.test_peak"' in html


def test_registering_a_taken_name_is_refused(peak_metric):
    with pytest.raises(pk.PhongkitError, match="taken"):
        metric_registry.register(peak_metric)
    with pytest.raises(pk.PhongkitError, match="taken"):
        metric_registry.register(Metric("other", "x", "x", GLOBAL, 1.0, lambda p: None,
                                        value=lambda p: 0.0, aliases=("psnr_db",)))


def test_the_testing_docstring_lists_the_registry():
    """The docstring's table is static text (python -OO has no docstrings to edit); this
    holds it to the registry."""
    assert testing._metric_table() in testing.__doc__


def test_python_OO_imports_the_testing_kit_and_runs_the_cli(tmp_path):
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    code = "import phongkit.testing, phongkit.pytest_plugin; print('ok')"
    run = subprocess.run([sys.executable, "-OO", "-c", code], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr
    run = subprocess.run([sys.executable, "-OO", "-m", "phongkit", "diff", "--help"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0 and "mean_relmse" in run.stdout, run.stderr


def test_metrics_needs_no_openexr_and_the_cli_no_numpy():
    code = ("import sys, phongkit.metrics; a = 'OpenEXR' in sys.modules; "
            "import phongkit.cli; print(a)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert run.stdout.strip() == "False", run.stderr
    code = "import sys, phongkit.cli; print('numpy' in sys.modules, 'mitsuba' in sys.modules)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert run.stdout.strip() == "False False", run.stderr


def test_one_min_sample_variance():
    assert not hasattr(testing, "MITSUBA_MIN_SAMPLE_VARIANCE")
    assert metrics.MIN_SAMPLE_VARIANCE is metric_registry.MIN_SAMPLE_VARIANCE


def test_summary_keys_and_values_come_from_the_registry():
    rng = np.random.default_rng(1)
    r = rng.random((8, 8, 3))
    x = r * 1.1
    summary = metrics.summary(x, r)
    assert list(summary) == [m.summary_key for m in metric_registry.summary_metrics()]
    assert summary["relmse"] == pytest.approx(np.mean((x - r) ** 2 / (r**2 + 1e-2)), 1e-12)
    assert summary["mae"] == pytest.approx(np.abs(x - r).mean(), 1e-12)
    assert summary["rmse"] == pytest.approx(np.sqrt(((x - r) ** 2).mean()), 1e-12)
    # the banded evaluation equals the whole-image one, bands of one row included
    pair = metrics.ImagePair(x, r)
    pair.BAND_PIXELS = 1
    assert pair.relmse() == pytest.approx(summary["relmse"], 1e-13)
    assert np.array_equal(pair.max_abs_map(), np.abs(x - r).max(axis=2))


def test_every_name_and_alias_resolves_and_the_unknown_one_says_which_exist():
    for name in metric_registry.choices():
        assert testing.resolve_metric(name.upper()) in metric_registry.METRICS
    with pytest.raises(pk.PhongkitError, match="use one of abs, rel"):
        testing.resolve_metric("ssim")
