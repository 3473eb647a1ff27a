"""compare: the decomposition, its validation, noise-aware references and the cache."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from conftest import AREA, FLOOR_AND_BOX, POINT

import phongkit as pk
from phongkit import metrics
from phongkit.cache import PhongkitWarning, ReferenceCache
from phongkit.cli import main
from phongkit.comparison import compare
from phongkit.exr import read_exr

LIGHT = POINT.format(id="key", pos="1, 3, 1", I="10")
AMBIENT = '<integrator type="local_phong"><rgb name="ambient" value="0.05"/></integrator>'


@pytest.fixture(scope="module")
def cornell(tmp_path_factory):
    scene = pk.load_scene("cornell_box", res=32)
    comparison = compare(scene, spp=8, global_spp=256)
    out = comparison.save(tmp_path_factory.mktemp("cornell"))
    return comparison, out


def test_cornell_box_decomposition(cornell):
    comparison, _ = cornell
    m = comparison.metrics
    validation = m["validation"]["local_shadowed_vs_direct"]
    assert validation["passed"] is True and validation["method"].startswith("bitwise")
    d = m["decomposition"]
    # A closed white box: a large share of the light arrives after several bounces.
    assert 0.2 < d["indirect_fraction"] < 0.8
    assert 0.001 < d["shadow_leak_fraction"] < 0.2
    assert 0 < d["shadowed_pixel_fraction"] < 0.5
    assert d["ambient_fraction"] > 0
    for key in ("relmse", "mae", "psnr_db", "flip", "delta_e2000_mean"):
        assert np.isfinite(m["local_vs_global"][key])
    assert len(m["best_ambient"]) == 3 and min(m["best_ambient"]) >= 0
    assert m["spp"] == {"local": 8, "global": 256}
    assert m["validation"]["light_paths_vs_path"]["passed"] is True


def test_error_is_the_sum_of_the_terms(cornell):
    """E = S + A - R + M, with R from the k >= 2 channels: exact up to the float32 rounding
    of the film's channel sums (direct + R vs the image, ~1 ulp of the brightest pixel)."""
    comparison = cornell[0]
    t, global_ = comparison.terms, comparison.images["global"].rgb
    ulp = np.spacing(np.float32(np.abs(global_).max()))
    np.testing.assert_allclose(t.error, t.shadow + t.ambient - t.interreflection + t.model,
                               rtol=0, atol=4 * ulp)
    direct = comparison.images["direct"].rgb
    np.testing.assert_allclose(t.interreflection, global_ - direct.astype(np.float64),
                               rtol=0, atol=4 * ulp)


def test_written_files_reproduce_the_metrics(cornell):
    comparison, out = cornell
    on_disk = json.loads((out / "metrics.json").read_text())
    for name in ("local.exr", "local_shadowed.exr", "direct.exr", "global.exr",
                 "terms/ambient.exr", "terms/shadow.exr", "terms/interreflection.exr",
                 "terms/error.exr"):
        assert (out / name).is_file()
    local, global_ = read_exr(out / "local.exr"), read_exr(out / "global.exr")
    assert metrics.relmse(local.rgb, global_.rgb) == pytest.approx(
        on_disk["local_vs_global"]["relmse"], rel=1e-12)
    assert "variance" in global_.aovs and global_.attributes["technique"] == "global"
    assert on_disk["decomposition"] == comparison.metrics["decomposition"]
    # terms/error.exr is local - global of the written images, to float32 rounding
    error = read_exr(out / "terms" / "error.exr").rgb
    np.testing.assert_allclose(error, local.rgb - global_.rgb, atol=1e-6)


def test_best_ambient_closed_form(cornell):
    """The fitted Ia minimises the squared error: nudging it either way does worse."""
    comparison, _ = cornell
    local = comparison.images["local"]
    base = local.rgb - local.aovs["ambient"]
    ka, target = local.aovs["ka"], comparison.images["global"].rgb
    best = np.array(comparison.metrics["best_ambient"])

    def sse(Ia: np.ndarray) -> float:
        return float(((base + ka * Ia - target) ** 2).sum())

    for delta in (0.01, -0.01):
        assert sse(best) < sse(np.maximum(best + delta, 0))
    fit = comparison.metrics["best_ambient_fit"]
    assert fit["rmse_after"] <= fit["rmse_before"]


def test_validation_by_z_test_with_an_area_light(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + AREA, res=24))
    validation = compare(scene, spp=16, global_spp=64).metrics["validation"][
        "local_shadowed_vs_direct"]
    assert validation["method"].startswith("per-pixel z-test") and validation["passed"] is True


def test_classic_form_validation_not_applicable(make_scene):
    integrator = '<integrator type="local_phong"><string name="form" value="classic"/></integrator>'
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, integrator=integrator, res=16))
    validation = compare(scene, spp=4, global_spp=16).metrics["validation"][
        "local_shadowed_vs_direct"]
    assert validation["passed"] is None and validation["applicable"] is False


@pytest.mark.parametrize(("more", "less"), [("scattering", "sun")])
def test_indirect_fraction_means_what_it_says(more, less):
    """Facing high-albedo walls bounce more light than objects under the open sun."""
    fractions = {}
    for name in (more, less):
        scene = pk.load_scene(name, res=24)
        fractions[name] = compare(scene, spp=4, global_spp=64).metrics["decomposition"][
            "indirect_fraction"]
    assert fractions[more] > fractions[less] + 0.1, fractions


# ----------------------------------------------------------------------
#  Noise-aware references
# ----------------------------------------------------------------------

def test_noise_target_is_reached_and_falls_like_one_over_sqrt_spp(make_scene):
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + AREA, res=16))
    achieved = {}
    for target in (0.08, 0.04):
        m = compare(scene, spp=4, global_spp=None, noise=target).metrics
        assert m["noise"]["global_mrse"] <= target
        achieved[m["spp"]["global"]] = m["noise"]["global_mrse"]
    (spp_a, rse_a), (spp_b, rse_b) = sorted(achieved.items())
    assert spp_b > spp_a
    # Halving the target takes about 4x the samples; the error follows 1/sqrt(spp).
    predicted = rse_a * np.sqrt(spp_a / spp_b)
    assert 0.6 * predicted < rse_b < 1.5 * predicted


# ----------------------------------------------------------------------
#  The reference cache
# ----------------------------------------------------------------------

def _renders_counted(monkeypatch) -> list[str]:
    import importlib

    compare_module = importlib.import_module("phongkit.comparison")
    rendered: list[str] = []
    original = compare_module.render

    def counting(scene, technique, **kwargs):
        rendered.append(f"{technique}@{kwargs.get('spp')}")
        return original(scene, technique, **kwargs)

    for module in (compare_module, importlib.import_module("phongkit.validation")):
        monkeypatch.setattr(module, "render", counting)
    return rendered


def test_cache_hit_renders_no_path_traced_image(make_scene, tmp_path, monkeypatch):
    cache = ReferenceCache(tmp_path / "cache")
    path = make_scene(FLOOR_AND_BOX + LIGHT, res=16)
    first = compare(pk.load_scene(path), spp=4, global_spp=16, cache=cache)
    rendered = _renders_counted(monkeypatch)
    second = compare(pk.load_scene(path), spp=4, global_spp=16, cache=cache)
    # only local_shadowed's check against path (one point light) renders a path-traced
    # image; light_paths' own check came with the cached reference
    assert sorted(r for r in rendered if not r.startswith("local")) == ["path@4"]
    assert cache.hits == 1
    np.testing.assert_array_equal(first.images["global"].rgb, second.images["global"].rgb)
    for layer in ("bounce.2", "light.key.indirect", "m2.image"):
        np.testing.assert_array_equal(first.images["global"].aovs[layer],
                                      second.images["global"].aovs[layer])
    np.testing.assert_array_equal(first.images["global"].variance,
                                  second.images["global"].variance)
    # another spp, or a changed scene, renders again
    compare(pk.load_scene(path), spp=4, global_spp=32, cache=cache)
    assert "global@32" in rendered
    rendered.clear()
    path.write_text(path.read_text().replace('value="10"', 'value="11"'))
    compare(pk.load_scene(path), spp=4, global_spp=16, cache=cache)
    assert "global@16" in rendered


def test_cache_key_follows_mesh_content(tmp_path):
    from test_materials import INDEPENDENT, OBJ_QUAD

    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "quad.obj").write_text(OBJ_QUAD)
    path = tmp_path / "s.xml"
    path.write_text(INDEPENDENT.format(extra=""))
    before = pk.load_scene(path).content_hash
    (tmp_path / "meshes" / "quad.obj").write_text(OBJ_QUAD.replace("v 1 0 1", "v 1 0.2 1"))
    assert pk.load_scene(path).content_hash != before


def test_corrupt_cache_entry_is_reported_and_rendered_again(make_scene, tmp_path):
    cache = ReferenceCache(tmp_path / "cache")
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, res=16))
    compare(scene, spp=4, global_spp=16, cache=cache)
    for entry in (tmp_path / "cache").glob("*.exr"):
        data = entry.read_bytes()
        entry.write_bytes(data[: len(data) // 2])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = compare(scene, spp=4, global_spp=16, cache=cache)
    assert any(issubclass(w.category, PhongkitWarning) and "corrupt" in str(w.message)
               for w in caught)
    assert np.isfinite(again.images["global"].rgb).all() and cache.hits == 0


# ----------------------------------------------------------------------
#  The CLI
# ----------------------------------------------------------------------

def test_compare_cli_writes_everything(make_scene, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as info:
        main(["compare", str(make_scene(FLOOR_AND_BOX + LIGHT, integrator=AMBIENT, res=16)),
              "-o", str(out), "--spp", "4", "--global-spp", "16", "--no-cache", "--json"])
    assert info.value.code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((out / "metrics.json").read_text())
    for key in ("scene", "variant", "resolution", "spp", "seed", "validation",
                "local_vs_global", "decomposition", "best_ambient", "timings_s"):
        assert key in printed
    assert not list(out.glob(".phongkit-*"))  # the staging folder is gone


@pytest.mark.parametrize(("args", "needle"), [
    (["--noise", "0"], "--noise must be"),
    (["--noise", "-0.1"], "--noise must be"),
    (["--spp", "0"], "--spp must be a positive integer"),
    (["--global-spp", "16", "--noise", "0.1"], "either --global-spp or --noise"),
    (["--cache-dir", "{file}/cache"], "cache folder"),
    (["-o", "{file}/out"], "not a writable folder"),
    # root passes os.access on /proc, where no folder can be made: tried, not inferred
    (["-o", "/proc/phongkit-out"], "not a writable folder"),
])
def test_compare_bad_input(make_scene, tmp_path, capsys, args, needle):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    scene = make_scene(FLOOR_AND_BOX + LIGHT, res=8)
    args = [a.format(file=a_file) for a in args]
    with pytest.raises(SystemExit) as info:
        main(["compare", str(scene), "-q", *args])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err


def test_scene_without_lights(make_scene, capsys):
    with pytest.raises(SystemExit) as info:
        main(["compare", str(make_scene(FLOOR_AND_BOX, res=8)), "-q", "--no-cache"])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and "has no lights" in err


def test_shadow_term_split_per_light(make_scene):
    lights = POINT.format(id="left", pos="-1.5, 2.5, 0.5", I="6") + POINT.format(
        id="right", pos="1.5, 2.5, 0.5", I="6")
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + lights, res=24))
    comparison = compare(scene, spp=8, global_spp=32)
    d = comparison.metrics["decomposition"]
    rows = d["per_light"]
    assert set(rows) == {"left", "right"}
    assert all(row["shadow_leak"] > 0 for row in rows.values())
    # the per-light shadow terms (from the per-light AOVs) add up to the whole one
    assert sum(r["shadow_leak"] for r in rows.values()) == pytest.approx(
        d["shadow_leak_fraction"], rel=1e-4)
    # and each light's direct + indirect add up to the global image (emission aside)
    assert sum(r["direct"] + r["indirect"] for r in rows.values()) == pytest.approx(
        1 - d["emission_fraction"], rel=1e-5)


def test_moment_validation_passes_clean_renders_and_catches_a_bias(make_scene):
    """The z-test with moment variances (benchmarks/bench_ztest.py measures it over 300
    seeds: 100 % of clean renders pass, 90 % of 5 % biased ones fail)."""
    from phongkit.comparison import GLOBAL_SEED_OFFSET, direct_of, render_reference
    from phongkit.rendering import Image
    from phongkit.validation import validate_local

    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + AREA + LIGHT, res=24))
    for seed in range(3):
        shadowed = pk.render(scene, "local_shadowed", spp=64, seed=seed,
                             options={"aovs": "terms, moments"})
        direct = direct_of(render_reference(scene, spp=1024, seed=seed + GLOBAL_SEED_OFFSET))
        assert validate_local(scene, "physical", shadowed, direct, seed)["passed"] is True
        brighter = Image(rgb=shadowed.rgb * 1.1, technique="local_shadowed", spp=64,
                         seed=seed, variant=shadowed.variant,
                         variance=shadowed.variance * 1.1**2)
        assert validate_local(scene, "physical", brighter, direct, seed)["passed"] is False


def test_spp_is_honoured_exactly_and_channels_are_saved(make_scene, tmp_path):
    """12 and 100 stay 12 and 100 (no passes to round to); global.exr has the layers."""
    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, res=16))
    comparison = compare(scene, spp=12, global_spp=100)
    assert comparison.metrics["spp"] == {"local": 12, "global": 100}
    out = comparison.save(tmp_path / "out")
    global_ = read_exr(out / "global.exr")
    assert global_.attributes["spp"] == 100
    for layer in ("emission", "bounce.1", "bounce.4", "direct.diffuse", "indirect.glossy",
                  "light.key.direct", "light.key.indirect", "whitted", "m2.image", "variance"):
        assert layer in global_.aovs, layer
    assert "99 degrees of freedom" in comparison.metrics["noise"]["method"]


def test_the_local_model_is_rendered_once(make_scene, monkeypatch):
    """local, local_shadowed and local_ao come from one local_phong render (its passes);
    on a box film with one delta light its shadowed pass is also what the check against
    Mitsuba's path compares, so nothing else renders the local model at the local spp."""
    import mitsuba as mi

    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, integrator=AMBIENT, res=16))
    scene = scene.box_filtered()
    renders: list[tuple[str, int]] = []
    original = mi.render

    def counting(mi_scene, *args, integrator=None, spp=0, **kwargs):
        renders.append((type(integrator).__name__, spp))
        return original(mi_scene, *args, integrator=integrator, spp=spp, **kwargs)

    monkeypatch.setattr(mi, "render", counting)
    comparison = compare(scene, spp=4, global_spp=16)
    local_renders = [r for r in renders if r == ("LocalPhongIntegrator", 4)]
    assert len(local_renders) == 1, renders
    assert comparison.metrics["validation"]["local_shadowed_vs_direct"]["passed"] is True
    assert list(comparison.metrics["timings_s"])[0] == "local"
    assert {"local_shadowed", "local_ao"}.isdisjoint(comparison.metrics["timings_s"])


def test_a_second_comparison_scores_what_it_shares_from_memory(make_scene, tmp_path,
                                                              monkeypatch):
    """The points of an ambient sweep share their reference: the next point preprocesses
    it for HDR-FLIP once, scores the path-traced rungs (and the fitted-ambient rungs, the
    ambient being all that changed) from memory, and gets the numbers it would compute."""
    from phongkit import flip
    from phongkit.flip import FlipReference

    cache = ReferenceCache(tmp_path / "cache")

    def point(ambient: float) -> dict:
        integrator = f'<integrator type="local_phong"><rgb name="ambient" value="{ambient}"/>' \
                     '</integrator>'
        scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, integrator=integrator,
                                         res=16))
        return compare(scene, spp=4, global_spp=16, cache=cache).metrics

    def flips(m: dict) -> list:
        return [m["local_vs_global"]["flip"]] + [(r["rung"], r["flip"]) for r in m["ladder"]]

    point(0.05)
    calls: list[int] = []
    side = flip._side
    monkeypatch.setattr(flip, "_side", lambda *a, **k: calls.append(1) or side(*a, **k))
    remembered = point(0.1)
    from_memory = len(calls)
    monkeypatch.setattr(FlipReference, "memo_scores", 0)
    monkeypatch.setattr(FlipReference, "keep_bytes", 0)
    monkeypatch.setattr(FlipReference, "_last", None)
    calls.clear()
    computed = point(0.1)
    assert flips(remembered) == flips(computed)
    # the reference, Whitted, 2 and 3 bounces, and the two fitted ambients
    assert len(calls) - from_memory >= 6, (from_memory, len(calls))


def test_a_local_side_is_compared_only_with_its_own_scene_and_settings(make_scene):
    """compare(local_side=...) takes the local renders made for this scene, spp and seed
    (the same numbers as rendering them itself) and refuses any other, in one line."""
    from phongkit.comparison import render_local_side
    from phongkit.errors import PhongkitError

    scene = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, res=8))
    side = render_local_side(scene, spp=4, seed=3)
    given = compare(scene, spp=4, global_spp=16, seed=3, local_side=side)
    itself = compare(scene, spp=4, global_spp=16, seed=3)
    from phongkit.sweeps import flatten_metrics

    def measured(numbers: dict) -> dict:  # (not the timings, the reference's provenance)
        return {k: v for k, v in flatten_metrics(numbers).items()
                if not k.startswith(("timings_s.", "reference.")) and not k.endswith("time_ms")}

    assert measured(given.metrics) == measured(itself.metrics)
    assert given.metrics["timings_s"]["local"] == round(side.timings["local"], 4)
    other = pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, name="other", res=9))
    for scene_, spp, seed in ((scene, 8, 3), (scene, 4, 4), (other, 4, 3)):
        with pytest.raises(PhongkitError, match="render them with render_local_side") as e:
            compare(scene_, spp=spp, global_spp=16, seed=seed, local_side=side)
        assert "\n" not in str(e.value)
