"""Unusual but valid scenes: no shapes, awkward emitter ids, renders from several threads."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX

import phongkit as pk
from phongkit.cli import main
from phongkit.errors import PhongkitError
from phongkit.plugins import light_group_keys, light_key

TINY_SENSOR = """<sensor type="perspective">
    <transform name="to_world"><lookat origin="0, 2.5, 4" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
    <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
  </sensor>"""


def write(tmp_path, body: str, name: str = "scene", integrator: str = ""):
    path = tmp_path / f"{name}.xml"
    path.write_text(f'<scene version="3.0.0">{integrator}{TINY_SENSOR}{body}</scene>')
    return path


def point(emitter_id: str, x: float, intensity: float = 2.0) -> str:
    return (f'<emitter type="point" id="{emitter_id}"><point name="position" '
            f'value="{x}, 1.5, 0.5"/><rgb name="intensity" value="{intensity}"/></emitter>')


# ----------------------------------------------------------------------
#  An emitter and no shapes (issue 17, item 8)
# ----------------------------------------------------------------------

def test_a_scene_without_shapes_renders_black_locally(tmp_path):
    scene = pk.load_scene(write(tmp_path, point("lamp", 0)))
    for technique in ("local", "local_shadowed", "local_ao", "global"):
        image = pk.render(scene, technique, spp=2)
        assert image.rgb.shape == (8, 8, 3) and not image.rgb.any(), technique


def test_a_scene_without_shapes_sees_its_environment(tmp_path):
    scene = pk.load_scene(write(tmp_path, '<emitter type="constant"><rgb name="radiance" '
                                          'value="0.25, 0.5, 1"/></emitter>'))
    for technique in ("local", "global"):
        np.testing.assert_allclose(pk.render(scene, technique, spp=2).rgb,
                                   np.broadcast_to([0.25, 0.5, 1], (8, 8, 3)), rtol=1e-6)


def test_compare_runs_on_a_scene_without_shapes(tmp_path, capsys):
    path = write(tmp_path, point("lamp", 0))
    with pytest.raises(SystemExit) as info:
        main(["compare", str(path), "-o", str(tmp_path / "out"), "--spp", "2",
              "--global-spp", "4", "-q"])
    assert info.value.code == 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    decomposition = metrics["decomposition"]
    assert decomposition["indirect_fraction"] is None and "black" in decomposition["undefined"]
    checks = dict(metrics["validation"])
    # nothing to draw: the raster frames are left out, their check not applicable
    assert checks.pop("raster_vs_local")["passed"] is None
    assert all(check["passed"] for check in checks.values())


# ----------------------------------------------------------------------
#  Emitter ids and light keys (item 9)
# ----------------------------------------------------------------------

AWKWARD_IDS = ["a.b", "a_b", "a b", "other", "7", "a%2Eb", "%", "%25", ".", "%6Fther",
               "%37", "", "", "x"]


def test_light_keys_are_injective_and_keep_exact_ids():
    keys = [light_key(emitter_id, i) for i, emitter_id in enumerate(AWKWARD_IDS)]
    assert len(set(keys)) == len(keys)
    assert keys[:3] == ["a%2Eb", "a_b", "a b"]
    assert keys[3:5] == ["%6Fther", "%37"]  # the group 'other' and index keys stay free
    assert keys[11:13] == ["11", "12"] and keys[-1] == "x"
    for emitter_id, key in zip(AWKWARD_IDS, keys):
        if emitter_id and not set(emitter_id) & set(".%") and emitter_id != "other" \
                and not emitter_id.isdigit():
            assert key == emitter_id
        assert "." not in key


def test_per_light_channels_belong_to_the_light_they_name(tmp_path):
    """a.b, a_b and 'a b' are three lights: a_b's channels hold a_b's light, not a.b's."""
    lights = point("a.b", -1.2, 1) + point("a_b", 0, 2) + point("a b", 1.2, 4)
    scene = pk.load_scene(write(tmp_path, FLOOR_AND_BOX + lights))
    both = pk.render(scene, "local", options={"aovs": "terms, lights"})
    for index, key in enumerate(["a%2Eb", "a_b", "a b"]):
        alone = pk.render(scene, "local", light=index)
        np.testing.assert_allclose(both.aovs[f"diffuse.{key}"] + both.aovs[f"specular.{key}"],
                                   alone.rgb, rtol=1e-5, atol=1e-7)
    global_ = pk.render(scene, "global", spp=2)
    assert {"light.a%2Eb.direct", "light.a_b.direct", "light.a b.direct"} <= set(global_.aovs)


def test_an_emitter_called_other_among_more_than_eight(tmp_path):
    lights = "".join(point(f"l{i}", i * 0.3 - 1.5, 0.5) for i in range(9)) + point("other", 0)
    scene = pk.load_scene(write(tmp_path, FLOOR_AND_BOX + lights))
    emitters = list(scene.mi_scene.emitters())
    assert light_group_keys(emitters, 8)[-1] == "other"
    local = pk.render(scene, "local", options={"aovs": "lights"})
    global_ = pk.render(scene, "global", spp=2)
    assert "diffuse.other" in local.aovs and "light.other.direct" in global_.aovs
    # the lights past the 8th share 'other': l8 and the emitter called other
    past = pk.render(scene, "local", light=8).rgb + pk.render(scene, "local", light=9).rgb
    np.testing.assert_allclose(local.aovs["diffuse.other"] + local.aovs["specular.other"],
                               past, rtol=1e-5, atol=1e-7)


CLASSIC = '<integrator type="local_phong"><string name="form" value="classic"/>{}</integrator>'


@pytest.mark.parametrize("name", ["a.b", "a%2Eb"])
def test_an_override_for_an_id_with_a_dot(tmp_path, name):
    """Is_a.b (the id) and Is_a%2Eb (its key) both set a.b's specular intensity."""
    lights = point("a.b", -1.2, 1) + point("a_b", 1.2, 1)
    plain = pk.load_scene(write(tmp_path, FLOOR_AND_BOX + lights, "plain", CLASSIC.format("")))
    scene = pk.load_scene(write(tmp_path, FLOOR_AND_BOX + lights, "over", CLASSIC.format(
        f'<rgb name="Is_{name}" value="3"/>')))
    options = {"aovs": "lights"}
    before, after = (pk.render(s, "local", options=options).aovs for s in (plain, scene))
    np.testing.assert_allclose(after["specular.a%2Eb"], 3 * before["specular.a%2Eb"],
                               rtol=1e-5, atol=1e-7)
    assert after["specular.a%2Eb"].max() > 0
    np.testing.assert_array_equal(after["specular.a_b"], before["specular.a_b"])
    np.testing.assert_array_equal(after["diffuse.a%2Eb"], before["diffuse.a%2Eb"])


def test_an_override_naming_no_emitter_is_refused(tmp_path, capsys):
    path = write(tmp_path, FLOOR_AND_BOX + point("key", -1) + point("fill", 1), "typo",
                 CLASSIC.format('<rgb name="Is_typo" value="3"/>'))
    with pytest.raises(PhongkitError, match="'typo' names no emitter.*'key', 'fill'"):
        pk.load_scene(path)
    with pytest.raises(SystemExit) as info:
        main(["render", str(path), "-t", "local", "-o", str(tmp_path / "t.exr")])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and len(err.splitlines()) == 1 and "Is_KEY" in err


# ----------------------------------------------------------------------
#  Renders from several threads (item 12)
# ----------------------------------------------------------------------

THREADS = """
import sys, threading
import numpy as np
import phongkit as pk

scene = pk.load_scene("cornell_box", res=16, spp=2)
technique = sys.argv[1]
serial = pk.render(scene, technique).rgb
images = [None] * 8

def work(i):
    images[i] = pk.render(scene, technique).rgb

threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
for t in threads:
    t.start()
for t in threads:
    t.join()
assert all(np.array_equal(image, serial) for image in images)
"""


@pytest.mark.parametrize("technique", ["local", "global", "path"])
def test_renders_from_several_threads(technique):
    """Without the lock: 'pure virtual method called' (abort), 'unknown variable' or wrong
    pixels. In a subprocess, so that an abort fails the test instead of the run."""
    run = subprocess.run([sys.executable, "-c", textwrap.dedent(THREADS), technique],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
