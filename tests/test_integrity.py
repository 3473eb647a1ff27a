"""Issue 10, case by case: no number silently wrong, no file destroyed, one-line errors.

Each test is named after its case (``test_caseNN_...``) and failed before the fix. Tests
of checks that ``phongkit.rendering`` / ``phongkit.comparison`` must still call (the rendering
core's modules) are marked ``xfail(strict=True)`` until they are wired; the validators
themselves are tested directly here.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import signal
import socket
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from conftest import FLOOR_AND_BOX, POINT, run_cli, scene_xml

import phongkit as pk
from phongkit import arguments, files, scenes
from phongkit.cache import PhongkitWarning, ReferenceCache
from phongkit.cli import main
from phongkit.errors import InvalidTypeError, InvalidValueError, PhongkitError
from phongkit.exr import read_exr, write_exr

LIGHT = POINT.format(id="key", pos="1, 3, 1", I="10")
SMALL = ["--res", "16", "--spp", "2", "--global-spp", "4", "--no-cache", "-q"]

def assert_one_line_error(err: str, *needles: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("phongkit: error: ") and "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def no_rendering(monkeypatch) -> None:
    """Make any render fail the test: the checks must come first."""
    import mitsuba as mi

    def refuse(*args, **kwargs):
        raise AssertionError("rendered before the check")

    monkeypatch.setattr(mi, "render", refuse)


# ======================================================================
#  1. The scene hash follows what Mitsuba loaded
# ======================================================================

INCLUDING = """<scene version="3.0.0">
  <default name="mesh" value="meshes/quad.obj"/>
  <include filename="lights.xml"/>
  <sensor type="perspective">
    <transform name="to_world"><lookat origin="0, 2.5, 4" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film>
    <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
  </sensor>
  <shape type="obj"><string value="meshes/floor.obj" name="filename"/></shape>
  <shape type="obj"><string name="filename" value="$mesh"/></shape>
</scene>"""
LIGHTS = """<scene version="3.0.0">
  <emitter type="point" id="key"><point name="position" value="1, 3, 1"/><rgb name="intensity" value="{I}"/></emitter>
</scene>"""
QUAD = "v -{s} 0 -{s}\nv {s} 0 -{s}\nv {s} 0 {s}\nv -{s} 0 {s}\nf 1 3 2\nf 1 4 3\n"


@pytest.fixture
def including_scene(tmp_path) -> Path:
    """A scene whose light is in an included file, one mesh named with its attributes
    in the other order and one through a $param."""
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "floor.obj").write_text(QUAD.format(s=3))
    (tmp_path / "meshes" / "quad.obj").write_text(QUAD.format(s=0.5).replace(" 0 ", " 0.5 "))
    (tmp_path / "lights.xml").write_text(LIGHTS.format(I=10))
    path = tmp_path / "scene.xml"
    path.write_text(INCLUDING)
    return path


def test_case01_a_change_in_an_included_file_changes_the_hash(including_scene):
    before = pk.load_scene(including_scene).content_hash
    assert pk.load_scene(including_scene).content_hash == before  # stable across loads
    (including_scene.parent / "lights.xml").write_text(LIGHTS.format(I=11))
    assert pk.load_scene(including_scene).content_hash != before


def test_case01_a_mesh_named_with_attributes_in_the_other_order_is_hashed(including_scene):
    before = pk.load_scene(including_scene).content_hash
    (including_scene.parent / "meshes" / "floor.obj").write_text(QUAD.format(s=2))
    assert pk.load_scene(including_scene).content_hash != before


def test_case01_a_mesh_named_by_a_parameter_is_hashed(including_scene):
    before = pk.load_scene(including_scene).content_hash
    (including_scene.parent / "meshes" / "other.obj").write_text(QUAD.format(s=0.7))
    assert pk.load_scene(including_scene, mesh="meshes/other.obj").content_hash != before
    (including_scene.parent / "meshes" / "quad.obj").write_text(QUAD.format(s=0.6))
    assert pk.load_scene(including_scene).content_hash != before


def test_case01_stale_reference_is_not_served_after_an_include_changes(including_scene,
                                                                     tmp_path):
    cache = ReferenceCache(tmp_path / "cache")
    first = pk.compare(pk.load_scene(including_scene), spp=2, global_spp=4, cache=cache)
    misses = cache.misses
    (including_scene.parent / "lights.xml").write_text(LIGHTS.format(I=40))
    second = pk.compare(pk.load_scene(including_scene), spp=2, global_spp=4, cache=cache)
    assert cache.misses > misses  # rendered again, not served from the cache
    ratio = second.images["global"].rgb.mean() / first.images["global"].rgb.mean()
    assert ratio == pytest.approx(4.0, rel=1e-3)


def test_case01_the_file_resolver_is_restored_not_cleared(including_scene):
    import mitsuba as mi

    resolver = mi.file_resolver()
    resolver.append("/phongkit-test-entry")
    try:
        before = [str(resolver[i]) for i in range(len(resolver))]
        pk.load_scene(including_scene)
        after = mi.file_resolver()
        assert [str(after[i]) for i in range(len(after))] == before
    finally:
        mi.file_resolver().clear()
        for entry in before[:-1]:
            mi.file_resolver().append(entry)


# ======================================================================
#  4. Undefined results are not reported as results
# ======================================================================

@pytest.mark.parametrize(("body", "needle"), [
    (POINT.format(id="key", pos="1, 3, 1", I="-10"), "light 'key'"),
    (POINT.format(id="key", pos="1, 3, 1", I="nan"), "NaN"),
    ('<shape type="sphere"><emitter type="area"><rgb name="radiance" value="-1"/></emitter>'
     '</shape>', "negative radiance"),
])
def test_case04_negative_or_nan_light_is_refused_at_load(make_scene, body, needle, monkeypatch):
    no_rendering(monkeypatch)
    with pytest.raises(PhongkitError, match=needle) as info:
        pk.load_scene(make_scene(FLOOR_AND_BOX + body))
    assert "must be >= 0" in str(info.value)


@pytest.mark.parametrize(("bsdf", "needle"), [
    ('<bsdf type="diffuse" id="paint"><rgb name="reflectance" value="nan"/></bsdf>',
     "BSDF 'paint' in scene.xml has a NaN reflectance.value"),
    ('<bsdf type="roughconductor"><float name="alpha" value="nan"/></bsdf>', "NaN alpha"),
])
def test_case04_nan_material_value_is_refused_at_load(make_scene, bsdf, needle, monkeypatch):
    """Mitsuba's range checks let NaN through (every comparison with it is false)."""
    no_rendering(monkeypatch)
    body = f'<shape type="sphere" id="ball">{bsdf}</shape>'
    with pytest.raises(PhongkitError, match=needle) as info:
        pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT + body))
    assert "give it a finite value" in str(info.value)


def test_case04_negative_ambient_is_refused_at_load(make_scene):
    integrator = '<integrator type="local_phong"><rgb name="ambient" value="-0.1"/></integrator>'
    with pytest.raises(PhongkitError, match="ambient"):
        pk.load_scene(make_scene(FLOOR_AND_BOX + LIGHT, integrator=integrator))


def test_case04_black_scene_says_undefined_and_writes_null(make_scene, tmp_path, capsys):
    scene = make_scene(FLOOR_AND_BOX + POINT.format(id="key", pos="1, 3, 1", I="0"))
    out = tmp_path / "out"
    code, stdout, err = run_cli(["compare", scene, "-o", out, *SMALL[:-1]], capsys)
    assert code == 0, err
    assert not re.search(r"\bnan\b", stdout, re.I) and "undefined" in stdout
    metrics = json.loads((out / "metrics.json").read_text(),
                         parse_constant=lambda name: pytest.fail(f"bare {name} in JSON"))
    assert metrics["decomposition"]["indirect_fraction"] is None
    code, stdout, _ = run_cli(["compare", scene, "-o", out, *SMALL[:-1], "--json"], capsys)
    parsed = json.loads(stdout, parse_constant=lambda name: pytest.fail(f"bare {name}"))
    assert parsed["decomposition"]["shadow_leak_fraction"] is None


def test_case04_strict_json_turns_nan_into_null_with_a_reason():
    from phongkit.metrics import to_json

    text = to_json({"decomposition": {"x": float("nan"), "y": 0.5}, "z": [float("inf")]},
                   {"decomposition": "the global render is black"})
    parsed = json.loads(text, parse_constant=lambda name: pytest.fail(name))
    assert parsed["decomposition"] == {"x": None, "y": 0.5} and parsed["z"] == [None]
    assert parsed["undefined"] == {"decomposition.x": "the global render is black",
                                   "z.0": "not a finite number"}


# ======================================================================
#  5. Never replace what is not a regular file
# ======================================================================

@pytest.fixture
def fifo(tmp_path) -> Path:
    path = tmp_path / "pipe.exr"
    os.mkfifo(path)
    return path


def test_case05_output_onto_fifo_is_refused(make_scene, fifo, capsys, monkeypatch):
    no_rendering(monkeypatch)
    code, _, err = run_cli(["render", make_scene(LIGHT), "-t", "local", "-o", fifo], capsys)
    assert code == 2
    assert_one_line_error(err, "named pipe (FIFO)", "never replaces")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_case05_output_onto_a_device_is_refused(make_scene, tmp_path, capsys, monkeypatch):
    # Through a link to /dev/null: on the old code this replaced the link, not the device.
    link = tmp_path / "null.exr"
    link.symlink_to(os.devnull)
    no_rendering(monkeypatch)
    code, _, err = run_cli(["render", make_scene(LIGHT), "-t", "local", "-o", link], capsys)
    assert code == 2
    assert_one_line_error(err, "is a device")
    assert link.is_symlink() and stat.S_ISCHR(os.stat(os.devnull).st_mode)


def test_case05_compare_output_folder_that_is_a_fifo_is_refused(make_scene, tmp_path, capsys,
                                                              monkeypatch):
    pipe = tmp_path / "out"
    os.mkfifo(pipe)
    no_rendering(monkeypatch)
    code, _, err = run_cli(["compare", make_scene(LIGHT), "-o", pipe, *SMALL], capsys)
    assert code == 2 and stat.S_ISFIFO(os.lstat(pipe).st_mode)
    assert_one_line_error(err, "is not a writable folder")


def test_case05_the_one_writer_refuses_fifos_sockets_and_folders(fifo, tmp_path):
    sock_path = tmp_path / "s.exr"
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(sock_path))
    try:
        for target, kind in ((fifo, "FIFO"), (sock_path, "socket"), (tmp_path, "directory")):
            with pytest.raises(PhongkitError, match=kind):
                files.atomic_write(target, b"data")
    finally:
        server.close()
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and stat.S_ISSOCK(os.lstat(sock_path).st_mode)
    with pytest.raises(PhongkitError, match="FIFO"):
        write_exr(fifo, np.zeros((2, 2, 3), np.float32))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.exr", "s.exr"]


# ======================================================================
#  6. SIGTERM, stale staging folders, the whole output tree checked first
# ======================================================================

def test_case06_sigterm_during_save_exits_143_and_leaves_nothing(make_scene, tmp_path, capsys,
                                                              monkeypatch):
    compare_module = importlib.import_module("phongkit.comparison")  # not pk.compare, a function
    real_write, calls = compare_module.write_exr, []

    def write_then_terminate(*args, **kwargs):
        calls.append(args[0])
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # as `kill` would, mid-save
        return real_write(*args, **kwargs)

    monkeypatch.setattr(compare_module, "write_exr", write_then_terminate)
    out = tmp_path / "out"
    code, _, err = run_cli(["compare", make_scene(FLOOR_AND_BOX + LIGHT), "-o", out, *SMALL],
                           capsys)
    assert code == 143 and len(calls) == 3
    assert_one_line_error(err, "terminated")
    assert not out.exists() or list(out.iterdir()) == []  # no .phongkit-* left either
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the caller's handler is back


def test_case06_stale_staging_folders_are_cleared(make_scene, tmp_path, capsys):
    out = tmp_path / "out"
    dead = out / ".phongkit-999999999-0badc0de"  # no such process
    old_format = out / ".phongkit-k2j3h4x0"        # what earlier versions left
    alive = out / f".phongkit-{os.getppid()}-1234abcd"
    for folder in (dead, old_format, alive):
        (folder / "terms").mkdir(parents=True)
        (folder / "terms" / "shadow.exr").write_bytes(b"half")
    code, _, err = run_cli(["compare", make_scene(FLOOR_AND_BOX + LIGHT), "-o", out, *SMALL],
                           capsys)
    assert code == 0, err
    assert not dead.exists() and not old_format.exists()
    assert alive.exists()  # a run that is still writing keeps its folder
    assert (out / "metrics.json").is_file()


@pytest.mark.parametrize("blocker", ["terms", "metrics.json/", "terms/shadow.exr/"])
def test_case06_the_output_tree_is_checked_before_the_first_render(make_scene, tmp_path, capsys,
                                                                 monkeypatch, blocker):
    out = tmp_path / "out"
    out.mkdir()
    target = out / blocker.rstrip("/")
    if blocker.endswith("/"):
        target.mkdir(parents=True)  # a folder where a file goes
    else:
        target.write_text("a file named like a folder phongkit writes")
    no_rendering(monkeypatch)
    code, _, err = run_cli(["compare", make_scene(FLOOR_AND_BOX + LIGHT), "-o", out, *SMALL],
                           capsys)
    assert code == 2
    assert_one_line_error(err, str(target))
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == \
        sorted({blocker.rstrip("/"), *(["terms"] if blocker.startswith("terms/") else [])})


def test_case06_staged_folder_checks_every_target_before_moving_any(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "terms").write_text("in the way")
    with pytest.raises(PhongkitError, match="terms"), files.staged_folder(out) as staging:
        (staging / "a.exr").write_bytes(b"a")
        (staging / "terms").mkdir()
        (staging / "terms" / "b.exr").write_bytes(b"b")
    assert sorted(p.name for p in out.iterdir()) == ["terms"]  # a.exr was not moved either


# ======================================================================
#  7. A report is written page by page
# ======================================================================

def test_case07_report_keeps_the_pages_of_the_scenes_done(tmp_path, capsys, monkeypatch):
    import phongkit.cli as cli

    scenes = []
    for name in ("a", "b", "c"):
        path = tmp_path / f"{name}.xml"
        path.write_text(scene_xml(FLOOR_AND_BOX + LIGHT, res=16, spp=2))
        scenes.append(path)
    real = cli.run_comparison

    def third_is_interrupted(scene, options, progress):
        if Path(scene).stem == "c":
            raise KeyboardInterrupt  # or a crash, or a kill: A and B must survive it
        return real(scene, options, progress)

    monkeypatch.setattr(cli, "run_comparison", third_is_interrupted)
    out = tmp_path / "reports"
    code, _, err = run_cli(["report", *scenes, "-o", out, *SMALL], capsys)
    assert code == 130 and "interrupted" in err
    for name in ("a", "b"):
        assert (out / name / "index.html").is_file() and (out / name / "metrics.json").is_file()
    assert not (out / "c").exists()
    index = (out / "index.html").read_text()
    assert 'data-scene="a"' in index and 'data-scene="b"' in index
    assert 'data-scene="c"' not in index


# ======================================================================
#  8. One line, exit 2, for input that cannot be honoured
# ======================================================================

@pytest.mark.parametrize(("args", "needles"), [
    (["--spp", "10000000000"], ["--spp 10000000000", "at most 4294967295"]),
    (["--seed", "4294967296"], ["--seed must be from 0 to"]),
    (["--seed", "2147483648"], ["--seed must be from 0 to"]),
    (["--seed", "-1"], ["--seed must be from 0 to"]),
])
@pytest.mark.parametrize("command", ["render", "compare"])
def test_case08_out_of_range_numbers_are_one_line(make_scene, tmp_path, capsys, monkeypatch,
                                                  command, args, needles):
    no_rendering(monkeypatch)
    scene = make_scene(FLOOR_AND_BOX + LIGHT)
    out = ["-o", tmp_path / ("x.exr" if command == "render" else "out")]
    technique = ["-t", "local"] if command == "render" else []
    code, _, err = run_cli([command, scene, *technique, *args, *out], capsys)
    assert code == 2
    assert_one_line_error(err, *needles)
    assert list(tmp_path.glob("x.exr")) == [] and not (tmp_path / "out").exists()


def test_case08_cuda_variant_without_a_gpu_is_one_line(make_scene, tmp_path, capsys):
    from phongkit import backend

    if backend._cuda_works():
        pytest.skip("this machine has a working CUDA device")
    code, _, err = run_cli(["render", make_scene(LIGHT), "-t", "local", "--variant",
                            "cuda_ad_rgb", "-o", tmp_path / "x.exr"], capsys)
    assert code == 2
    assert_one_line_error(err, "cuda_ad_rgb needs a working NVIDIA GPU", "llvm_ad_rgb")
    import mitsuba as mi

    assert mi.variant() != "cuda_ad_rgb"


@pytest.mark.parametrize("delay", [0.15, 0.3, 0.5])
@pytest.mark.parametrize(("signum", "code", "word"), [(signal.SIGINT, 130, "interrupted"),
                                                       (signal.SIGTERM, 143, "terminated")])
def test_case08_ctrl_c_or_sigterm_in_the_first_half_second(tmp_path, delay, signum, code, word):
    scene = tmp_path / "s.xml"
    scene.write_text(scene_xml(FLOOR_AND_BOX + LIGHT, res=128, spp=1024))
    out = tmp_path / "o.exr"
    # (a path-traced render that takes a second or two: still running at 0.5 s)
    started = time.monotonic()
    process = subprocess.Popen([sys.executable, "-m", "phongkit", "render", str(scene),
                                "-t", "global", "-o", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # A signal before the interpreter runs phongkit's first line meets Python's defaults
    # (a traceback, or death by SIGTERM), which no program can change: on a loaded machine
    # that start can take longer than `delay` (seen in CI). So the signal goes at `delay`
    # or once phongkit's handlers are in place, whichever is later.
    _wait_for_handlers(process.pid, timeout=30)
    time.sleep(max(0.0, delay - (time.monotonic() - started)))
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=60)
    if process.returncode == 0:
        pytest.skip(f"the render finished in under {delay} s")
    assert process.returncode == code, stderr
    assert_one_line_error(stderr, word)
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["s.xml"]


def test_case08_a_signal_during_the_writable_folder_probe_leaves_no_probe(tmp_path,
                                                                          monkeypatch):
    """The output folder is tried by making a probe folder and removing it; SIGTERM
    between the two (seen once in CI in the test above) waits for the removal, then
    raises as usual."""
    from phongkit import interrupts

    real_rmdir = Path.rmdir

    def rmdir_after_a_signal(self: Path) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)  # without the deferral the handler raises here, before the removal
        real_rmdir(self)

    monkeypatch.setattr(Path, "rmdir", rmdir_after_a_signal)
    previous = interrupts.install()
    try:
        with pytest.raises(interrupts.Terminated):
            assert files._can_create_in(tmp_path) is True
            time.sleep(1.0)  # raised within 20 ms of the probe's end
    finally:
        interrupts.restore(previous)
    assert list(tmp_path.iterdir()) == []


def _wait_for_handlers(pid: int, timeout: float) -> None:
    """Until process ``pid`` catches SIGTERM (its SigCgt mask in /proc): phongkit's
    __main__ installs its SIGINT and SIGTERM handlers together, first thing."""
    status = Path(f"/proc/{pid}/status")
    if not status.exists():  # not Linux: the fixed delay only
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            caught = next(int(line.split()[1], 16) for line in status.read_text().splitlines()
                          if line.startswith("SigCgt:"))
        except (OSError, StopIteration):
            return  # it has ended
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.005)


def test_case08_ctrl_c_during_a_path_traced_render_writes_no_partial_image(tmp_path):
    """Mitsuba cancels the render on Ctrl-C and returns the partial image as if finished
    (it wrote a half-rendered EXR and exited 0)."""
    out = tmp_path / "o.exr"
    process = subprocess.Popen([sys.executable, "-m", "phongkit", "render", "cornell_box",
                                "-t", "global", "--res", "96", "--spp", "1024", "-o", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.5)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    if process.returncode == 0 and "Received interrupt" not in stderr:
        pytest.skip("the render finished before the signal")
    assert process.returncode == 130, stderr
    assert_one_line_error(stderr, "interrupted")
    assert not out.exists() and stdout == ""


def test_case08_ctrl_c_between_the_renders_of_a_comparison(tmp_path):
    """Mitsuba 3.9 leaves its SIGINT handler behind after a render with a Python
    integrator; Ctrl-C after the first of several renders then crashed (SIGSEGV)."""
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "phongkit", "compare", "cornell_box",
                                "--res", "64", "--spp", "16", "--global-spp", "1024",
                                "--no-cache", "-o", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in process.stderr:  # the first stage is done: its render has returned
        if line.strip().startswith("local"):
            break
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=300)
    if process.returncode == 0:
        pytest.skip("the comparison finished before the signal")
    assert process.returncode == 130, stderr
    # the stages that finished while the signal was on its way still say so
    messages = [line for line in stderr.splitlines() if not line.startswith("  ")]
    assert_one_line_error("\n".join(messages), "interrupted")
    assert "Traceback" not in stderr
    assert not out.exists() or list(out.iterdir()) == []


def test_case08_cache_entry_of_another_resolution_is_a_miss(tmp_path):
    cache = ReferenceCache(tmp_path)
    cache.store("k", np.ones((16, 16, 3), np.float32), {"variance": np.zeros((16, 16, 3))},
                {"spp": 4})
    assert cache.load("k", resolution=(16, 16)).aovs["variance"].shape == (16, 16, 3)
    with pytest.warns(PhongkitWarning, match="16x16, not the 24x24"):
        assert cache.load("k", resolution=(24, 24)) is None
    assert list(tmp_path.iterdir()) == [] and (cache.hits, cache.misses) == (1, 1)


def test_case08_compare_renders_again_over_a_cache_entry_of_another_size(make_scene, tmp_path,
                                                                       monkeypatch):
    """A key that does not tell the sizes apart (as a copied or hand-made cache would)."""
    cache = ReferenceCache(tmp_path / "cache")
    key = ReferenceCache.key
    monkeypatch.setattr(ReferenceCache, "key", staticmethod(lambda **parts: key(
        **{k: v for k, v in parts.items() if k not in ("resolution", "scene")})))
    path = make_scene(FLOOR_AND_BOX + LIGHT)
    pk.compare(pk.load_scene(path, res=16), spp=2, global_spp=4, cache=cache)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = pk.compare(pk.load_scene(path, res=24), spp=2, global_spp=4, cache=cache)
    assert again.images["global"].rgb.shape == (24, 24, 3)
    assert any("not the 24x24" in str(w.message) for w in caught)


def test_case08_huge_resolution_is_refused_with_the_memory_it_needs(make_scene, tmp_path,
                                                                   capsys, monkeypatch):
    no_rendering(monkeypatch)
    code, _, err = run_cli(["render", "cornell_box", "-t", "local", "--res", "16384x16384",
                            "-o", tmp_path / "x.exr"], capsys)
    assert code == 2
    assert_one_line_error(err, "16384x16384", "GiB of memory", "--res")
    # With few samples the memory alone decides: here, as on a machine with 8 GiB free.
    monkeypatch.setattr(arguments, "available_memory", lambda: 8 * 2**30)
    code, _, err = run_cli(["render", "cornell_box", "-t", "local", "--res", "16384x16384",
                            "--spp", "1", "-o", tmp_path / "x.exr"], capsys)
    assert code == 2
    assert_one_line_error(err, "8.0 GiB are available")
    assert list(tmp_path.iterdir()) == []


def test_case08_render_budget_counts_memory_and_samples():
    arguments.check_render_budget((256, 256), 64, channels=20)
    with pytest.raises(InvalidValueError, match="samples"):
        arguments.check_render_budget((16384, 16384), 64, channels=3)
    assert arguments.render_memory((16384, 16384), 18) > 64 * 2**30  # local's channels


@pytest.fixture(scope="module")
def small_scene():
    return pk.load_scene("cornell_box", res=8, spp=1)


def test_case08_numpy_integers_are_accepted(small_scene):
    image = pk.render(small_scene, "local", spp=np.int64(4), seed=np.int32(1))
    assert image.spp == 4 and type(image.spp) is int
    assert arguments.check_spp(np.uint16(3)) == 3 and arguments.check_seed(np.int64(7)) == 7


@pytest.mark.parametrize(("call", "needle"), [
    (lambda s: pk.render(s, "local", spp=2**40), "at most 4294967295"),
    (lambda s: pk.render("cornell_box", "local"), "pk.load_scene"),
    (lambda s: pk.load_scene("cornell_box", spp=2**40), "at most 4294967295"),
])
def test_case08_python_arguments_raise_phongkit_errors(small_scene, call, needle):
    with pytest.raises(PhongkitError, match=needle.replace(".", r"\.")):
        call(small_scene)


@pytest.mark.parametrize(("call", "error", "needle"), [
    (lambda s: pk.render(s, "local", spp=1, seed=2**32), InvalidValueError, "seed"),
    (lambda s: pk.render(s, "local", spp=1, light=5), InvalidValueError, "light 5"),
    (lambda s: pk.compare(s, spp=1, global_spp=2, cache="dir"), InvalidTypeError,
     "ReferenceCache('dir')"),
])
def test_case08_python_arguments_checked_in_render_and_compare(small_scene, call, error,
                                                               needle):
    with pytest.raises(error) as info:
        call(small_scene)
    assert needle in str(info.value)


@pytest.mark.parametrize(("check", "error", "needle"), [
    (lambda: arguments.check_seed(2**32), InvalidValueError, "from 0 to 1073741823"),
    (lambda: arguments.check_seed("1"), InvalidTypeError, "must be an integer"),
    (lambda: arguments.check_spp(True), InvalidTypeError, "must be an integer"),
    (lambda: arguments.check_light(5, 1), InvalidValueError, "indices 0 to 0"),
    (lambda: arguments.check_light(0, 0), InvalidValueError, "no emitters"),
    (lambda: arguments.check_cache("dir"), InvalidTypeError, "ReferenceCache('dir')"),
    (lambda: scenes.check_scene("cornell_box"), InvalidTypeError,
     "pk.render(pk.load_scene('cornell_box'), ...)"),
    (lambda: arguments.check_comparison(global_spp=4, noise=0.1), InvalidValueError,
     "not both"),
    (lambda: arguments.check_noise(1.5), InvalidValueError, "(0, 1)"),
])
def test_case08_validators_name_the_fix(check, error, needle):
    with pytest.raises(error) as info:
        check()
    assert needle in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(("call", "error"), [
    (lambda: scenes.parse_resolution(0), InvalidValueError),
    (lambda: scenes.parse_resolution("0x10"), InvalidValueError),
    (lambda: scenes.parse_resolution("big"), InvalidValueError),
    (lambda: scenes.parse_resolution(1.5), InvalidTypeError),
    (lambda: pk.load_scene("cornell_box", res=0), InvalidValueError),
    (lambda: pk.load_scene("cornell_box", spp=0), InvalidValueError),
])
def test_case08_one_exception_type_per_kind_of_bad_value(call, error):
    # `except ValueError` catches res=0 as it catches spp=0 (issue 19)
    with pytest.raises(error):
        call()


def test_case08_one_builder_for_every_command_line_a_page_shows():
    line = arguments.command_line("sweep", ["a b.xml"], {
        "param": ["rho=0.2,0.5", "spp=4"], "o": "out", "res": "8x8", "seed": None,
        "no_cache": True, "quiet": False, "global_spp": 64})
    assert line == ("phongkit sweep 'a b.xml' --param rho=0.2,0.5 --param spp=4 -o out "
                    "--res 8x8 --no-cache --global-spp 64")


def test_case08_argument_checks_import_no_module_that_uses_them():
    """arguments.py sits below scenes, render and compare: the scenes <-> arguments
    import circle (check_scene) is gone."""
    import ast

    tree = ast.parse(Path(arguments.__file__).read_text(encoding="utf-8"))
    imported = {node.module for node in ast.walk(tree)
                if isinstance(node, ast.ImportFrom) and node.level}
    assert imported <= {"errors", "cache"}, imported


# ======================================================================
#  9. Scene names and paths; bare `phongkit`
# ======================================================================

def test_case09_a_folder_given_as_scene_is_named_a_folder(tmp_path, capsys):
    (tmp_path / "box").mkdir()
    (tmp_path / "box" / "box.xml").write_text(scene_xml(LIGHT))
    code, _, err = run_cli(["render", tmp_path / "box", "-t", "local"], capsys)
    assert code == 2
    assert_one_line_error(err, "is a folder, not a scene file", "box.xml")


def test_case09_a_folder_named_like_a_bundled_scene_does_not_hide_it(tmp_path, capsys,
                                                                     monkeypatch):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):  # the second run finds the first one's output folder `cornell_box`
        code, _, err = run_cli(["compare", "cornell_box", "-o", "cornell_box", *SMALL], capsys)
        assert code == 0, err
    assert (tmp_path / "cornell_box" / "metrics.json").is_file()


def test_case09_bare_phongkit_prints_the_help(capsys):
    code, out, _ = run_cli([], capsys)
    assert code == 0 and "Usage: phongkit" in out and "report" in out


# ======================================================================
#  10. `phongkit diff`: idiff's exit codes
# ======================================================================

@pytest.fixture
def rgb_exr(tmp_path) -> Path:
    rgb = np.random.default_rng(0).random((8, 8, 3), dtype=np.float32)
    return write_exr(tmp_path / "rgb.exr", rgb)


def _exr_with(path: Path, channels: dict[str, np.ndarray]) -> Path:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}
                 ).write(str(path))
    return path


def test_case10_diff_folder_argument_is_a_file_error(rgb_exr, tmp_path, capsys):
    code, out, err = run_cli(["diff", rgb_exr, tmp_path], capsys)
    assert code == 4 and "PASS" not in out and "FAILURE" not in out
    assert_one_line_error(err, "is a folder")


@pytest.mark.parametrize("args", [["--bogus"], [], ["--fail", "x"], ["--metric", "ssim"],
                                  ["--fail", "-1"]])
def test_case10_diff_usage_errors_are_4_not_failure(rgb_exr, capsys, args):
    code, out, err = run_cli(["diff", rgb_exr, *([rgb_exr] if args else []), *args], capsys)
    assert code == 4, err
    assert_one_line_error(err)
    assert "FAILURE" not in out and "PASS" not in out


def test_case10_diff_into_an_unwritable_folder_prints_no_verdict(rgb_exr, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code, out, err = run_cli(["diff", rgb_exr, rgb_exr, "-o", blocker / "d"], capsys)
    assert code == 4 and "PASS" not in out
    assert_one_line_error(err, "a_file")


def test_case10_gray_against_rgb_is_a_channel_mismatch(rgb_exr, tmp_path, capsys):
    gray = _exr_with(tmp_path / "gray.exr", {"Y": np.full((8, 8), 0.5)})
    code, out, err = run_cli(["diff", rgb_exr, gray], capsys)
    assert code == 3 and "PASS" not in out
    assert_one_line_error(err, "channel mismatch", "Y")


def test_case10_alpha_in_one_image_only_is_a_channel_mismatch(rgb_exr, tmp_path, capsys):
    rgb = read_exr(rgb_exr).rgb
    rgba = _exr_with(tmp_path / "rgba.exr", {"R": rgb[..., 0], "G": rgb[..., 1],
                                             "B": rgb[..., 2], "A": np.ones((8, 8))})
    code, _, err = run_cli(["diff", rgb_exr, rgba], capsys)
    assert code == 3
    assert_one_line_error(err, "channel mismatch", "A")
    other = _exr_with(tmp_path / "rgba2.exr", {"R": rgb[..., 0], "G": rgb[..., 1],
                                               "B": rgb[..., 2], "A": np.zeros((8, 8))})
    code, out, _ = run_cli(["diff", rgba, other], capsys)
    assert code == 2 and "alpha differs" in out and out.strip().endswith("FAILURE")


@pytest.fixture
def expensive_calls(monkeypatch) -> dict[str, int]:
    """How often HDR-FLIP and CIEDE2000 are evaluated (reset it by assigning 0)."""
    from phongkit import metrics

    calls = {"flip": 0, "delta_e2000": 0}
    for name in calls:
        real = getattr(metrics, name)

        def counted(*args, _real=real, _name=name, **kwargs):
            calls[_name] += 1
            return _real(*args, **kwargs)

        monkeypatch.setattr(metrics, name, counted)
    return calls


def test_diff_computes_flip_and_ciede2000_only_when_asked_and_once(rgb_exr, tmp_path, capsys,
                                                                    expensive_calls):
    calls = expensive_calls
    other = write_exr(tmp_path / "b.exr", read_exr(rgb_exr).rgb * 1.1)
    for options, expected in ((["--metric", "abs"], {"flip": 0, "delta_e2000": 0}),
                              (["--metric", "flip"], {"flip": 1, "delta_e2000": 0}),
                              (["--metric", "delta_e_p95"], {"flip": 0, "delta_e2000": 1}),
                              (["--all-metrics"], {"flip": 1, "delta_e2000": 1})):
        calls.update(flip=0, delta_e2000=0)
        code, out, _ = run_cli(["diff", rgb_exr, other, *options, "--fail", "100",
                                "--warn", "100"], capsys)
        assert code == 0 and ("HDR-FLIP" in out) == bool(expected["flip"])
        assert calls == expected, options


# ======================================================================
#  11. --json is pure JSON
# ======================================================================

def test_case11_json_stdout_is_pure_json_with_mitsuba_warnings(make_scene, tmp_path, capfd,
                                                            monkeypatch):
    import mitsuba as mi

    import phongkit.cli as cli

    real = cli.run_comparison

    def warning_mitsuba(scene, options, progress):
        # What scalar variants and many plugins do: Mitsuba prints a WARN line (on the
        # process's stdout, with colour codes, unless phongkit routes its log).
        mi.Log(mi.LogLevel.Warn, "a warning from Mitsuba")
        return real(scene, options, progress)

    monkeypatch.setattr(cli, "run_comparison", warning_mitsuba)
    with pytest.raises(SystemExit) as info:
        main(["compare", str(make_scene(FLOOR_AND_BOX + LIGHT)), "-o", str(tmp_path / "out"),
              *SMALL[:-1], "--json"])
    out, err = capfd.readouterr()
    assert info.value.code == 0, err
    assert json.loads(out)["scene"] == "scene"  # nothing but the JSON on stdout
    assert "a warning from Mitsuba" in err and "\x1b[" not in err


def test_case11_mitsuba_log_goes_to_stderr(capsys):
    import mitsuba as mi

    from phongkit import backend

    backend.send_log_to(lambda line: print(line, file=sys.stderr))
    try:
        mi.Log(mi.LogLevel.Warn, "routed")
        out, err = capsys.readouterr()
    finally:
        backend.send_log_to(print)
    assert "routed" in err and "routed" not in out and "\x1b[" not in err


# ======================================================================
#  12. More than 8 lights: the per-light split says what it does
# ======================================================================

def test_case12_more_than_8_lights_is_stated_in_metrics_and_on_the_page(tmp_path, capsys):
    lights = "".join(POINT.format(id=f"l{i}", pos=f"{i - 4}, 3, 1", I="2") for i in range(9))
    scene = tmp_path / "nine.xml"
    scene.write_text(scene_xml(FLOOR_AND_BOX + lights, res=16, spp=2))
    code, _, err = run_cli(["report", scene, "-o", tmp_path / "r", *SMALL], capsys)
    assert code == 0, err
    note = json.loads((tmp_path / "r" / "nine" / "metrics.json").read_text())[
        "decomposition"]["per_light_note"]
    assert "9 lights" in note
    from markupsafe import escape

    assert str(escape(note)) in (tmp_path / "r" / "nine" / "index.html").read_text()


# ======================================================================
#  14. The pytest plugin imports nothing heavy
# ======================================================================

def test_case14_importing_the_pytest_plugin_loads_no_mitsuba():
    result = subprocess.run([sys.executable, "-c",
                             "import sys, phongkit.pytest_plugin, phongkit; "
                             "heavy = [m for m in ('mitsuba', 'drjit', 'numpy', 'OpenEXR') "
                             "if m in sys.modules]; print(heavy); sys.exit(bool(heavy))"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_case14_a_pytest_session_that_never_uses_phongkit_does_not_load_it(tmp_path):
    (tmp_path / "test_other.py").write_text(
        "import sys\n\ndef test_nothing_heavy():\n    assert 'mitsuba' not in sys.modules\n")
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                             str(tmp_path)], capture_output=True, text=True, timeout=120,
                            cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "phongkit" in subprocess.run(
        [sys.executable, "-m", "pytest", "--help"], capture_output=True, text=True,
        cwd=tmp_path, timeout=120).stdout  # the plugin is there, just idle


# ======================================================================
#  One place for each job
# ======================================================================

def test_one_checksum_format_for_the_cache_and_the_plugin(tmp_path):
    path = write_exr(tmp_path / "x.exr", np.zeros((2, 2, 3), np.float32))
    files.write_checksum(path)
    line = (tmp_path / "x.sha256").read_text()
    assert line == f"{files.file_sha256(path)}  x.exr\n"  # `sha256sum -c` reads it
    cache = ReferenceCache(tmp_path / "cache")
    entry = cache.store("k", np.zeros((2, 2, 3), np.float32), {}, {})
    assert files.read_checksum(entry) == files.file_sha256(entry)
    assert files.checksum_path(entry).read_text().endswith(f"  {entry.name}\n")


def test_the_report_takes_its_formulas_from_the_metric_table():
    from phongkit import metrics
    from phongkit.report import _metric_rows

    assert [r["formula"] for r in _metric_rows()] == [m.formula
                                                      for m in metrics.summary_metrics()]
    assert f"eps = {metrics.RELMSE_EPS:g}" in metrics.FORMULAS["relmse"]


def test_metrics_json_formulas_are_the_metric_table():
    from phongkit import metrics

    compare = importlib.import_module("phongkit.comparison")
    assert compare.FORMULAS is metrics.FORMULAS


def test_the_report_computes_flip_and_ciede2000_at_most_once(tmp_path, expensive_calls):
    from phongkit import metrics
    from phongkit.report import write_report

    comparison = pk.compare(pk.load_scene("cornell_box", res=16), spp=2, global_spp=4)
    calls = expensive_calls
    # compare keeps its evaluation (an ImagePair): the report evaluates nothing again
    assert isinstance(comparison.pair, metrics.ImagePair)
    calls.update(flip=0, delta_e2000=0)
    write_report([comparison], tmp_path / "r")
    assert calls == {"flip": 0, "delta_e2000": 0}
    # a comparison without one is evaluated once
    comparison.pair = None
    write_report([comparison], tmp_path / "r2")
    assert calls == {"flip": 1, "delta_e2000": 1}


def test_an_output_folder_is_tried_not_inferred_and_the_probe_leaves_nothing(tmp_path):
    """/proc passes the mode-bit check for root, yet nothing can be made there; a
    writable folder passes, and the probe that found out is gone."""
    with pytest.raises(PhongkitError, match="/proc is not a writable folder"):
        files.check_output_tree("/proc/phongkit-out")
    files.check_output_tree(tmp_path / "new" / "out", ["a/b.exr"])
    assert list(tmp_path.iterdir()) == []
