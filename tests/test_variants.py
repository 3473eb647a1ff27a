"""Variant switching: plugins are registered again; scalar_rgb works for tiny local renders
and Mitsuba's path, and refuses light_paths (a Dr.Jit loop) with one line."""

from __future__ import annotations

import mitsuba as mi
import numpy as np
import pytest

import phongkit as pk
from phongkit import metrics


@pytest.fixture
def restore_variant():
    original = mi.variant()
    yield
    pk.init(original)


def test_scalar_variant_tiny_renders(restore_variant):
    with pytest.warns(UserWarning, match="100x slower"):
        scene = pk.load_scene("cornell_box", res=6, variant="scalar_rgb")
    for technique in ("local", "local_shadowed", "path"):
        image = pk.render(scene, technique, spp=4)
        assert image.variant == "scalar_rgb" and np.isfinite(image.rgb).all()
        assert image.rgb.mean() > 0
    # scalar variants hand out camera samples differently: agreement is statistical
    # (path has no moments: both are means of 256 samples of the same estimator, so the
    # local render's variance stands for both)
    ours = pk.render(scene, "local_shadowed", spp=256, options={"aovs": "terms, moments"})
    theirs = pk.render(scene, "path", spp=256, seed=9, options={"max_depth": 2})
    assert not np.array_equal(ours.rgb, theirs.rgb)
    assert metrics.z_test(ours.rgb, theirs.rgb, ours.variance, ours.variance, dof=255).passed
    for refused in (lambda: pk.render(scene, "global", spp=1),
                    lambda: pk.compare(scene, spp=4, global_spp=16)):
        with pytest.raises(pk.PhongkitError, match="needs a JIT variant"):
            refused()


def test_switching_back_registers_the_plugins_again(restore_variant):
    llvm_scene = pk.load_scene("cornell_box", res=6, variant="llvm_ad_rgb")
    with pytest.warns(UserWarning, match="100x slower"):
        pk.load_scene("cornell_box", res=6, variant="scalar_rgb")
    with pytest.raises(pk.PhongkitError, match="load it again"):
        pk.render(llvm_scene, "local", spp=1)
    again = pk.load_scene("cornell_box", res=6, variant="llvm_ad_rgb")
    assert pk.render(again, "local", spp=1).rgb.mean() > 0


def test_unknown_variant():
    with pytest.raises(pk.PhongkitError, match="unknown Mitsuba variant"):
        pk.init("vulkan_rgb")
