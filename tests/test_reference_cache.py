"""The reference cache keys on what the path-traced reference depends on, and nothing else.

A BSDF, an emitter, a mesh file and the film each change the reference: each must miss.
The local model's settings (ambient, form, shadows, attenuation, per-light intensities, a
``$param`` used only in the ``local_phong`` element) do not: each must hit. Then the
end-to-end case of issue 20: an ambient sweep renders its reference once, and
metrics.json says where each reference came from.
"""

from __future__ import annotations

import importlib
import json
import threading
from pathlib import Path

import pytest

import phongkit as pk
from phongkit.cache import PhongkitWarning, ReferenceCache

compare_module = importlib.import_module("phongkit.comparison")  # pk.compare is its function

QUAD = "v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nvn 0 1 0\nf 1//1 4//1 3//1\nf 1//1 3//1 2//1\n"

#: A floor mesh, a phong box, a point light and a local_phong whose settings come from
#: <default>s used only there (amb, form, kq, Ia_key).
SCENE = """<scene version="3.0.0">
  <default name="amb" value="0.05"/>
  <default name="form" value="physical"/>
  <default name="kq" value="0"/>
  <default name="key_ambient" value="0"/>
  <default name="light" value="10"/>
  <integrator type="local_phong">
    <rgb name="ambient" value="$amb"/>
    <string name="form" value="$form"/>
    <float name="kc" value="1"/><float name="kq" value="$kq"/>
    <rgb name="Ia_key" value="$key_ambient"/>
    {local}
  </integrator>
  <sensor type="perspective">
    <float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 2.5, 4" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>{film}</film>
    <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
  </sensor>
  <shape type="obj"><string name="filename" value="meshes/floor.obj"/>
    <transform name="to_world"><scale value="3"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.5, 0.4"/></bsdf></shape>
  <shape type="cube">
    <transform name="to_world"><scale value="0.4"/><translate y="0.5"/></transform>
    <bsdf type="phong"><rgb name="diffuse_reflectance" value="{kd}"/>
      <float name="exponent" value="20"/></bsdf></shape>
  <emitter type="point" id="key"><point name="position" value="{pos}"/>
    <rgb name="intensity" value="$light"/></emitter>
</scene>"""


@pytest.fixture
def scene_file(tmp_path: Path):
    """write(**changes) -> the scene's path, rewritten with the changes."""
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "floor.obj").write_text(QUAD)

    def write(local: str = "", film: str = "", kd: str = "0.7", pos: str = "1, 3, 1") -> Path:
        path = tmp_path / "scene.xml"
        path.write_text(SCENE.format(local=local, film=film, kd=kd, pos=pos))
        return path

    return write


def _reference_hash(path: Path, **params: object) -> str:
    return pk.load_scene(path, **params).reference_hash


@pytest.mark.parametrize("change", [
    {"params": {"amb": 0.3}},
    {"params": {"form": "classic"}},
    {"params": {"kq": 0.5}},
    {"params": {"key_ambient": 0.2}},
    {"local": '<boolean name="shadows" value="true"/>'},
    {"local": '<float name="ao_distance" value="0.5"/>'},
    {"local": '<string name="area_lights" value="point"/>'},
    {"params": {"form": "classic"},
     "local": '<rgb name="Id_key" value="2"/><rgb name="Is_key" value="0.5"/>'},
    {"spp": 16},  # the sampler's count: the reference renders its own
], ids=["ambient", "form", "kq", "Ia_key", "shadows", "ao_distance", "area_lights",
        "Id_Is_key", "sampler_spp"])
def test_local_settings_hit(scene_file, change):
    before = _reference_hash(scene_file())
    params = dict(change.get("params", {}))
    if "spp" in change:
        params["spp"] = change["spp"]
    path = scene_file(local=change.get("local", ""))
    loaded = pk.load_scene(path, **params)
    assert loaded.reference_hash == before
    if "spp" not in change:  # the provenance hash does see the local settings
        assert loaded.content_hash != pk.load_scene(scene_file()).content_hash


def test_what_the_reference_sees_misses(scene_file):
    path = scene_file()
    before = _reference_hash(path)
    assert _reference_hash(path) == before  # stable across loads
    changed = {
        "a BSDF": _reference_hash(scene_file(kd="0.2")),
        # (a vector's components after its first: Dr.Jit 1.5 reads "matrix" as a swizzle)
        "a BSDF's green only": _reference_hash(scene_file(kd="0.7, 0.2, 0.7")),
        "an emitter": _reference_hash(scene_file(), light=11),
        "an emitter's blue only": _reference_hash(scene_file(), light="10, 10, 12"),
        "a point light's height only": _reference_hash(scene_file(pos="1, 2, 1")),
        "the film": _reference_hash(scene_file(film='<rfilter type="gaussian"/>')),
        "the resolution": pk.load_scene(scene_file(), res=24).reference_hash,
    }
    (path.parent / "meshes" / "floor.obj").write_text(QUAD.replace("v 1 0 1", "v 1 0.2 1"))
    changed["a mesh file"] = _reference_hash(scene_file())
    assert {what: h != before for what, h in changed.items()} == dict.fromkeys(changed, True)
    assert len(set(changed.values())) == len(changed)


def _count_calls(monkeypatch, name: str) -> list[int]:
    """A list that grows by one at each call of phongkit.comparison's ``name``."""
    calls: list[int] = []
    original = getattr(compare_module, name)

    def counting(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(compare_module, name, counting)
    return calls


def _count_reference_renders(monkeypatch) -> list[int]:
    return _count_calls(monkeypatch, "_render_reference")


def test_an_ambient_sweep_renders_one_reference(scene_file, tmp_path, monkeypatch):
    """Three comparisons that differ in ambient only: one reference, two hits, and each
    metrics.json names the run that made the reference."""
    path = scene_file()
    cache = ReferenceCache(tmp_path / "cache", run="first-run", command="phongkit compare")
    renders = _count_reference_renders(monkeypatch)
    made = pk.compare(pk.load_scene(path, amb=0.0), spp=2, global_spp=8, cache=cache)
    again = [pk.compare(pk.load_scene(path, amb=a), spp=2, global_spp=8,
                        cache=ReferenceCache(tmp_path / "cache", run="later"))
             for a in (0.1, 0.2)]
    assert len(renders) == 1
    assert made.metrics["reference"]["cached"] is False
    by = made.metrics["reference"]["made_by"]
    assert by["run"] == "first-run" and by["command"] == "phongkit compare" and by["host"]
    for comparison in again:
        ref = comparison.metrics["reference"]
        assert ref["cached"] is True and ref["made_by"] == by
        assert ref["key"] == made.metrics["reference"]["key"]
        assert (comparison.images["global"].rgb == made.images["global"].rgb).all()
    # the local renders did change
    assert (again[1].images["local"].rgb != made.images["local"].rgb).any()
    saved = again[0].save(tmp_path / "point")
    on_disk = json.loads((saved / "metrics.json").read_text())
    assert on_disk["reference"] == json.loads(json.dumps(again[0].metrics["reference"]))


def _count_checks(monkeypatch) -> list[int]:
    return _count_calls(monkeypatch, "validate_light_paths")


def test_a_cached_reference_brings_its_light_paths_check(scene_file, tmp_path, monkeypatch):
    """light_paths vs path runs once, when the entry is rendered: a comparison that reads
    the entry reads its check (which the key determines: the scene without its
    integrator, the reference's seed and settings), marked as from the cache."""
    path = scene_file()
    checks = _count_checks(monkeypatch)
    made = pk.compare(pk.load_scene(path, amb=0.0), spp=2, global_spp=8,
                      cache=ReferenceCache(tmp_path / "cache"))
    assert len(checks) == 1
    again = pk.compare(pk.load_scene(path, amb=0.2), spp=2, global_spp=8,
                       cache=ReferenceCache(tmp_path / "cache"))
    assert len(checks) == 1
    fresh = made.metrics["validation"]["light_paths_vs_path"]
    read = again.metrics["validation"]["light_paths_vs_path"]
    assert fresh["passed"] is True and fresh["cached"] is False
    assert read["cached"] is True and read["method"].startswith(fresh["method"])
    assert {k: v for k, v in read.items() if k not in ("cached", "method")} == \
        {k: v for k, v in fresh.items() if k not in ("cached", "method")}
    assert "validation_light_paths" not in again.metrics["timings_s"]
    # without a cache, or at another seed (another entry), it runs again
    pk.compare(pk.load_scene(path), spp=2, global_spp=8)
    pk.compare(pk.load_scene(path), spp=2, global_spp=8, seed=1,
               cache=ReferenceCache(tmp_path / "cache"))
    assert len(checks) == 3


def test_a_cached_failed_check_still_fails(scene_file, tmp_path, monkeypatch):
    def failing(*args, **kwargs):
        return {"passed": False, "method": "bitwise: a broken light_paths", "max_abs_diff": 1.0}

    monkeypatch.setattr(compare_module, "validate_light_paths", failing)
    path = scene_file()
    with pytest.warns(PhongkitWarning, match="light_paths_vs_path failed"):
        pk.compare(pk.load_scene(path), spp=2, global_spp=8,
                   cache=ReferenceCache(tmp_path / "cache"))
    monkeypatch.undo()
    with pytest.warns(PhongkitWarning, match="light_paths_vs_path failed"):
        again = pk.compare(pk.load_scene(path, amb=0.3), spp=2, global_spp=8,
                           cache=ReferenceCache(tmp_path / "cache"))
    assert again.metrics["validation"]["light_paths_vs_path"]["passed"] is False
    assert again.validation_passed is False


def test_an_entry_stored_without_a_check_runs_it(scene_file, tmp_path, monkeypatch):
    """Entries of an earlier phongkit have no check in their header: it runs."""
    path = scene_file()
    cache = ReferenceCache(tmp_path / "cache")
    scene = pk.load_scene(path)
    image, provenance, check = compare_module.reference(
        scene, **compare_module.reference_arguments(2, 8, None, 0), cache=cache)
    entry = cache.load(provenance["key"], resolution=scene.resolution)
    attributes = {k: v for k, v in entry.attributes.items()
                  if k != compare_module.CHECK_ATTRIBUTE}
    cache.store(provenance["key"], entry.rgb, entry.aovs, attributes)
    checks = _count_checks(monkeypatch)
    again = pk.compare(pk.load_scene(path), spp=2, global_spp=8, cache=cache)
    assert again.metrics["reference"]["cached"] is True and len(checks) == 1
    assert again.metrics["validation"]["light_paths_vs_path"] == {**check, "cached": False}


def test_no_cache_says_this_run_rendered_it(scene_file):
    comparison = pk.compare(pk.load_scene(scene_file()), spp=2, global_spp=4)
    ref = comparison.metrics["reference"]
    assert ref["cached"] is False and ref["key"] is None and ref["made_by"]["pid"] > 0


def test_two_claims_of_one_key_render_it_once(scene_file, tmp_path, monkeypatch):
    """Two threads (each with its own cache object, as two processes would have) need the
    same missing reference at once: one renders it, the other waits and reads it."""
    scene = pk.load_scene(scene_file())
    renders = _count_reference_renders(monkeypatch)
    results: list[dict] = []
    waited: list[str] = []

    def one(name: str) -> None:
        cache = ReferenceCache(tmp_path / "cache", run=name)
        _, provenance, _ = compare_module.reference(
            scene, spp=8, seed=5, cache=cache,
            progress=lambda stage, *_: waited.append(stage) if "waiting" in stage else None)
        results.append(provenance)

    threads = [threading.Thread(target=one, args=(f"t{i}",)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert len(renders) == 1 and len(results) == 2
    assert sorted(r["cached"] for r in results) == [False, True]
    assert results[0]["made_by"] == results[1]["made_by"]
    assert not list((tmp_path / "cache").glob("*.lock"))  # the holder removes its lock


def test_report_of_two_scenes_that_differ_in_ambient_renders_one_reference(scene_file,
                                                                           tmp_path,
                                                                           monkeypatch):
    """`phongkit report A B`: B's reference is A's, from the cache; its page says so."""
    from phongkit.cli import main

    a = scene_file()
    b = a.with_name("b.xml")
    b.write_text(a.read_text().replace('name="amb" value="0.05"', 'name="amb" value="0.2"'))
    out = tmp_path / "report"
    args = ["report", str(a), str(b), "--spp", "2", "--global-spp", "8", "-q",
            "--cache-dir", str(tmp_path / "cache"), "-o", str(out)]
    monkeypatch.setattr("sys.argv", ["/venv/bin/phongkit", *args])  # as the shell runs it
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code in (0, None)
    first, second = (json.loads((out / name / "metrics.json").read_text())["reference"]
                     for name in ("scene", "b"))
    assert first["cached"] is False and second["cached"] is True
    assert second["made_by"] == first["made_by"]
    assert first["made_by"]["command"].startswith(f"phongkit report {a} {b} --spp 2")
    assert len(list((tmp_path / "cache").glob("*.exr"))) == 1
    assert 'id="reference" data-cached="true"' in (out / "b" / "index.html").read_text()


def test_the_sensor_is_in_the_key(scene_file):
    """Two sensors: the same scene (one reference hash), two references."""
    path = scene_file()
    second = ('<sensor type="perspective"><float name="fov" value="30"/>'
              '<transform name="to_world"><lookat origin="0, 4, 4" target="0, 0, 0" '
              'up="0, 1, 0"/></transform><film type="hdrfilm"><integer name="width" '
              'value="16"/><integer name="height" value="16"/></film></sensor>\n</scene>')
    path.write_text(path.read_text().replace("</scene>", second))
    first, other = (pk.load_scene(path, sensor=i) for i in (0, 1))
    assert first.reference_hash == other.reference_hash
    keys = [compare_module.reference_key(s, spp=8, noise=None, seed=1, max_spp=8)
            for s in (first, other)]
    assert (keys[0]["sensor"], keys[1]["sensor"]) == (0, 1)
    assert ReferenceCache.key(**keys[0]) != ReferenceCache.key(**keys[1])


def test_the_scene_hashes_do_not_depend_on_the_order_the_loader_lists_objects(scene_file):
    """Mitsuba's parallel loader lists shapes in varying order (a Cornell box hashed three
    ways in eight processes when the whole scene was traversed in order): the content and
    reference hashes take one digest per object, sorted."""
    import hashlib

    scenes = importlib.import_module("phongkit.scenes")
    loaded = pk.load_scene(scene_file()).mi_scene

    class Reordered:  # the same objects, listed in the other order
        def shapes(self):  # noqa: ANN202
            return list(reversed(loaded.shapes()))

        def emitters(self):  # noqa: ANN202
            return list(reversed(loaded.emitters()))

        def sensors(self):  # noqa: ANN202
            return loaded.sensors()

        def integrator(self):  # noqa: ANN202
            return loaded.integrator()

    def digest(scene: object, integrator: bool) -> str:
        hashed = hashlib.sha256()
        scenes._hash_objects(hashed, scenes._object_digests(scene), integrator=integrator)
        return hashed.hexdigest()

    assert len(loaded.shapes()) > 1
    for integrator in (True, False):
        assert digest(Reordered(), integrator) == digest(loaded, integrator)
    assert digest(loaded, True) != digest(loaded, False)  # the integrator's settings count
    assert digest(pk.load_scene(scene_file(kd="0.2")).mi_scene, True) != digest(loaded, True)
