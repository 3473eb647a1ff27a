"""Every bundled scene under every technique against its EXR reference in tests/references.

Regenerate the references (after a deliberate change to a scene, a plugin or Mitsuba):

    python -m pytest tests/test_references.py --phongkit-update-refs

Two kinds of reference (see phongkit.pytest_plugin and phongkit.testing):

- ``local`` and ``local_shadowed``: one render at 16x16, 16 spp, seed 0, no variance
  layer. The test renders the same again, so in the same variant the pixels are
  bit-identical; the plugin's default tolerance (abs 1e-4 on up to 1 % of the pixels)
  leaves room for another CPU's rounding only. In another variant these are skipped.
- ``direct`` and ``global`` (light_paths, i.e. Mitsuba's path tracer): 32768 spp (seed 0)
  with the variance of that mean, from the render's second moments, as a ``variance``
  layer. The test renders 1024 spp with another seed and applies the z-test, in any
  variant. (The references in the repository were made as the mean of 32 passes of 1024
  spp of Mitsuba's ``path``, seeds 0..31: bitwise the same estimator, so still valid.)

Why ``pass_fraction=0.99`` and not Mitsuba's 0.9975 for the path-traced ones: a 16x16
image has 768 pixel-channels, so 99.75 % allows a single failing pixel-channel, and a
pixel that fails usually fails in all three channels at once. Path-traced pixel means
at 1024 spp are not yet normal in the far tail that the Sidak level (z > 4.36) probes
(rare bright paths, e.g. via the light's hot spot on the Cornell box ceiling). Measured
over 40 other seeds per scene (llvm_ad_rgb), clean re-renders failed 0.9975 in 7-68 % of
the seeds for ``global`` and 0-12 % for ``direct``; 0.99 (up to 7 failing
pixel-channels) failed none, except 10 % for ``global`` of ``shininess``. With 0.99 a
5 % brighter image still fails in >= 93 % of the seeds for every scene and technique
except cornell_box ``global`` (15 %; its noise at 1024 spp hides 5 %).
tests/test_testing.py measures the test's false-positive rate and power at controlled
noise.
"""

from __future__ import annotations

import pytest

import phongkit as pk

RES = 16
LOCAL_SPP, LOCAL_SEED = 16, 0
PATH_TRACED = ("direct", "global")
REF_SPP, REF_PASSES = 1024, 32
TEST_SPP, TEST_SEED = 1024, 1_000_003  # not one of the reference's seeds 0..31
#: Caustics (light through the glass and off the mirror onto the room) are the heaviest
#: tail of all: at 1024 spp 1 seed in 10 fails mirror_and_glass's global, at 8192 none.
TEST_SPP_OF = {"mirror_and_glass": 8192}
PASS_FRACTION = 0.99


#: The techniques with references: `path` renders the same images as `global`.
TECHNIQUES = ("local", "local_shadowed", "direct", "global")


@pytest.mark.parametrize("technique", TECHNIQUES)
@pytest.mark.parametrize("scene_name", list(pk.bundled_scenes()))
def test_reference(phongkit_reference, scene_name: str, technique: str) -> None:
    scene = pk.load_scene(scene_name, res=RES, spp=LOCAL_SPP)
    name = f"{scene_name}_{technique}"
    if technique in PATH_TRACED:
        if phongkit_reference.updating:
            mean = pk.render(scene, technique, spp=REF_SPP * REF_PASSES, seed=0)
            phongkit_reference(name, mean, variance=mean.variance)
        else:
            image = pk.render(scene, technique, spp=TEST_SPP_OF.get(scene_name, TEST_SPP),
                              seed=TEST_SEED)
            phongkit_reference(name, image, pass_fraction=PASS_FRACTION)
    else:
        image = pk.render(scene, technique, spp=LOCAL_SPP, seed=LOCAL_SEED)
        phongkit_reference(name, image)


def test_no_stale_references(phongkit_reference) -> None:
    """Every file in the references folder belongs to a bundled scene and technique."""
    expected = {f"{scene}_{technique}{suffix}" for scene in pk.bundled_scenes()
                for technique in TECHNIQUES for suffix in (".exr", ".sha256")}
    present = {p.name for p in phongkit_reference.directory.iterdir()
               if not p.name.startswith(".")} if phongkit_reference.directory.is_dir() else set()
    stale = sorted(present - expected)
    assert not stale, (f"references without a bundled scene/technique in "
                       f"{phongkit_reference.directory}: {stale}; delete them")
