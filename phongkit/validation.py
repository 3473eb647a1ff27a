"""The physics checks of a comparison: phongkit's renders against Mitsuba's own.

Two identities hold sample by sample (docs/design.md 3.5, 3.9):

* ``light_paths`` is Mitsuba's ``path`` operation for operation, so at the same seed and
  spp its image is bitwise ``path``'s;
* for one delta light, ``local_shadowed`` (physical form) is ``path`` at
  ``max_depth=2``: deterministic per camera ray, so bitwise the same at the same seed
  (Mitsuba's ``direct`` where a BSDF has a null component: :func:`mitsuba_direct_light`).
  With other lights it is a Monte Carlo estimate of the same integral, checked by a
  per-pixel z-test against the reference's ``direct`` (against Mitsuba's ``direct``
  where a BSDF has a null component).

Both identities are about per-sample radiance, which does not depend on the film's
reconstruction filter, but a filter wider than a pixel (gaussian, Mitsuba's default;
tent, lanczos, mitchell, catmullrom) splats each sample into several pixels with atomic
adds whose order varies from run to run on several threads: Mitsuba's ``path`` with a
gaussian filter is not bit-reproducible at 2 threads (measured: max |diff| 1e-7 to 2e-6,
85-97 % of pixels equal). So the bitwise checks render both sides through a box-filtered
copy of the scene's sensor (:meth:`phongkit.scenes.Scene.box_filtered`: the same camera,
film size, sampler and seed), where each sample lands in exactly one pixel. The method
string of each check says which film it used.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from . import metrics
from .rendering import Image, render
from .scenes import Scene

__all__ = ["CHECK_SPP", "LOCAL_CHECK_SPP", "bitwise", "mitsuba_direct_light",
           "validate_light_paths", "validate_local"]

#: Added to the local renders' seed for a Mitsuba render that a z-test holds them to:
#: independent samples.
INDEPENDENT_SEED = 1 << 20
#: The light_paths vs path check renders this many samples per pixel.
CHECK_SPP = 1
#: The bitwise check of local_shadowed against path (one delta light) renders both at
#: this many spp at most: it compares sample by sample, so 4 spp decide what 64 do, and
#: path at max_depth=2 takes 0.3 s at 64 spp (256x256).
LOCAL_CHECK_SPP = 4


def bitwise(ours: np.ndarray, theirs: np.ndarray, method: str) -> dict:
    """The check's record: passed when every value is the same float."""
    difference = np.abs(ours.astype(np.float64) - theirs)
    return {"applicable": True, "method": method, "passed": bool((ours == theirs).all()),
            "max_abs_diff": float(difference.max()),
            "identical_fraction": float((ours == theirs).mean())}


def film_note(scene: Scene) -> str:
    """How the bitwise checks saw the scene: which film, and why."""
    if scene.rfilter == "box":
        return "the scene's box-filtered film"
    return (f"a box-filtered copy of the scene's film (its filter is {scene.rfilter}; "
            "per-sample radiance does not depend on it)")


def mitsuba_direct_light(scene: Scene) -> tuple[str, dict, str]:
    """The Mitsuba technique that renders the local model's direct light sample by
    sample, its options, and how the method string names it.

    Mitsuba's ``path`` at ``max_depth=2``, unless a BSDF has a null component: ``path``
    then returns 0 for a sample whose first BSDF sample passed through that component and
    ended (its alpha logic: such a ray "saw nothing"), dropping the light it had already
    gathered at the surface, so it is not the direct light there. Mitsuba's ``direct``
    with one emitter sample and no BSDF sample has no such rule; elsewhere, for one delta
    light, it is bitwise ``path`` at ``max_depth=2`` too (measured on the bundled scenes
    and the corpus).
    """
    null = scene.null_bsdfs
    if not null:
        return "path", {"max_depth": 2}, "Mitsuba path at max_depth=2"
    return "mitsuba_direct", {}, (
        "Mitsuba direct, 1 emitter sample and no BSDF sample (not path at max_depth=2: "
        f"{', '.join(null)} has a null component, and path drops a sample whose first "
        "bounce passes through it)")


def validate_local(scene: Scene, form: str, shadowed: Image, direct: Image, seed: int,
                   local_options: Mapping[str, object] | None = None) -> dict:
    """local_shadowed vs direct.

    For one delta light: bitwise against Mitsuba's own ``path`` at ``max_depth=2``
    (:func:`mitsuba_direct_light` says when Mitsuba's ``direct`` instead; same seed, at
    most :data:`LOCAL_CHECK_SPP` spp, both on a box-filtered film). Otherwise a per-pixel
    z-test of ``shadowed`` against the reference's ``direct``, or where a BSDF has a null
    component against Mitsuba's ``direct`` (its moments through phongkit's
    ``rgb_moments`` integrator, an independent seed, the local spp).
    ``local_options`` are the integrator options ``shadowed`` was rendered with.
    """
    relmse = metrics.relmse(shadowed.rgb, direct.rgb)
    if form != "physical":
        return {"applicable": False, "passed": None, "relmse": relmse, "method": "none",
                "note": f"validation applies to the physical form only; the {form} form "
                        "differs from the physical BRDF by design (see the model term)"}
    mitsuba, options, against = mitsuba_direct_light(scene)
    if scene.has_single_delta_light:
        box = scene.box_filtered()
        spp = min(shadowed.spp, LOCAL_CHECK_SPP)
        ours = shadowed if box is scene and spp == shadowed.spp else render(
            box, "local_shadowed", spp=spp, seed=seed, options=local_options)
        theirs = render(box, mitsuba, spp=spp, seed=seed, options=options)
        check = bitwise(ours.rgb, theirs.rgb, f"bitwise against {against} (one delta "
                        f"light, same seed, {spp} spp) on {film_note(scene)}")
        return {**check, "relmse": relmse, "spp": spp,
                "relmse_same_seed": metrics.relmse(ours.rgb, theirs.rgb)}
    if shadowed.variance is None or direct.variance is None:
        return {"applicable": False, "passed": None, "relmse": relmse, "method": "none",
                "note": "a z-test needs variances: render at least 2 spp"}
    if mitsuba == "path":  # the reference's direct is path at max_depth=2
        against = "the reference's direct"
    else:  # the reference's direct keeps path's rule, which mitsuba_direct_light avoids
        direct = render(scene, mitsuba, spp=shadowed.spp, seed=seed + INDEPENDENT_SEED,
                        options=options, moments=True)
    dof = min(shadowed.spp, direct.spp) - 1
    z = metrics.z_test(shadowed.rgb, direct.rgb, shadowed.variance, direct.variance,
                       dof=dof, min_var=metrics.MIN_SAMPLE_VARIANCE / shadowed.spp)
    return {"applicable": True, "method": f"per-pixel z-test against {against}, Student-t "
                                          f"with {dof} dof (variances from second moments)",
            "passed": bool(z.passed), "relmse": relmse, "fraction_passed": z.fraction_passed,
            "p_min": z.p_min, "significance": z.significance}


def validate_light_paths(scene: Scene, seed: int, options: Mapping[str, object]) -> dict:
    """light_paths with the reference's ``options`` (all channels on) vs Mitsuba's
    ``path``: same seed, :data:`CHECK_SPP` spp, both on a box-filtered film; bitwise."""
    box = scene.box_filtered()
    ours = render(box, "global", spp=CHECK_SPP, seed=seed, options=options)
    theirs = render(box, "path", spp=CHECK_SPP, seed=seed)
    method = (f"bitwise: light_paths (all channels) vs Mitsuba path, max_depth=-1, "
              f"{CHECK_SPP} spp at {scene.resolution[0]}x{scene.resolution[1]}, seed "
              f"{seed}, on {film_note(scene)}")
    return {**bitwise(ours.rgb, theirs.rgb, method), "spp": CHECK_SPP}
