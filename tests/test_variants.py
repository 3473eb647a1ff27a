"""Variant switching: plugins are registered again; scalar_rgb works for tiny renders."""

from __future__ import annotations

import mitsuba as mi
import numpy as np
import pytest

import phongkit as pk


@pytest.fixture
def restore_variant():
    original = mi.variant()
    yield
    pk.init(original)


def test_scalar_variant_tiny_comparison(restore_variant):
    with pytest.warns(UserWarning, match="100x slower"):
        scene = pk.load_scene("cornell_box", res=6, variant="scalar_rgb")
    comparison = pk.compare(scene, spp=4, global_spp=16)
    for image in comparison.images.values():
        assert image.variant == "scalar_rgb" and np.isfinite(image.rgb).all()
    # scalar variants hand out camera samples differently: validated statistically
    validation = comparison.metrics["validation"]["local_shadowed_vs_direct"]
    assert validation["method"].startswith("per-pixel t-test") and validation["passed"]


def test_switching_back_registers_the_plugins_again(restore_variant):
    llvm_scene = pk.load_scene("cornell_box", res=6, variant="llvm_ad_rgb")
    pk.load_scene("cornell_box", res=6, variant="scalar_rgb")
    with pytest.raises(pk.PhongkitError, match="load it again"):
        pk.render(llvm_scene, "local", spp=1)
    again = pk.load_scene("cornell_box", res=6, variant="llvm_ad_rgb")
    assert pk.render(again, "local", spp=1).rgb.mean() > 0


def test_unknown_variant():
    with pytest.raises(pk.PhongkitError, match="unknown Mitsuba variant"):
        pk.init("vulkan_rgb")
