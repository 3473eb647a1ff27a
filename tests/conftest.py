"""Shared fixtures: small scenes written as Mitsuba XML into a temporary folder."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest

import phongkit as pk

SENSOR = """
  <sensor type="perspective">
    <float name="fov" value="{fov}"/>
    <transform name="to_world"><lookat origin="{origin}" target="{target}" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{res}"/><integer name="height" value="{res}"/></film>
    <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
  </sensor>"""

#: A phong floor (the xz plane, facing +y) and a diffuse box standing on it.
FLOOR_AND_BOX = """
  <shape type="rectangle">
    <transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
    <bsdf type="phong">
      <rgb name="diffuse_reflectance" value="0.6, 0.5, 0.4"/>
      <rgb name="specular_reflectance" value="0.3"/>
      <float name="exponent" value="20"/>
    </bsdf>
  </shape>
  <shape type="cube">
    <transform name="to_world"><scale value="0.4"/><translate y="0.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf>
  </shape>"""

POINT = """<emitter type="point" id="{id}"><point name="position" value="{pos}"/>
  <rgb name="intensity" value="{I}"/></emitter>"""
SPOT = """<emitter type="spot" id="spot"><rgb name="intensity" value="12"/>
  <float name="cutoff_angle" value="35"/>
  <transform name="to_world"><lookat origin="-1, 3, 1" target="0, 0, 0" up="0, 1, 0"/></transform>
</emitter>"""
SUN = """<emitter type="directional" id="sun"><vector name="direction" value="-0.4, -1, -0.3"/>
  <rgb name="irradiance" value="2"/></emitter>"""
AREA = """<shape type="rectangle">
  <transform name="to_world"><scale value="0.5"/><rotate x="1" angle="90"/><translate y="2.5"/></transform>
  <emitter type="area"><rgb name="radiance" value="8"/></emitter>
</shape>"""


def scene_xml(body: str, *, res: int = 32, spp: int = 4, fov: float = 45,
              origin: str = "0, 2.5, 4", target: str = "0, 0.3, 0", integrator: str = "") -> str:
    sensor = SENSOR.format(res=res, spp=spp, fov=fov, origin=origin, target=target)
    return f'<scene version="3.0.0">{integrator}{sensor}{textwrap.dedent(body)}</scene>'


@pytest.fixture
def make_scene(tmp_path: Path):
    """Write a scene XML and return its path: make_scene(body, name=..., **sensor)."""

    def make(body: str, name: str = "scene", **kwargs) -> Path:
        path = tmp_path / f"{name}.xml"
        path.write_text(scene_xml(body, **kwargs))
        return path

    return make


@pytest.fixture(scope="session", autouse=True)
def _variant():
    pk.init()


def run_cli(args: list[object], capsys) -> tuple[int, str, str]:
    """Run ``phongkit ARGS`` in this process: (exit code, stdout, stderr)."""
    from phongkit.cli import main

    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return info.value.code, out, err


# ----------------------------------------------------------------------
#  The headless browser (the report's page tests)
# ----------------------------------------------------------------------

CHROMIUM = shutil.which("chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    """The system Chromium driven by Playwright (a browser download cannot work here)."""
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does)")
    playwright_api = pytest.importorskip("playwright.sync_api",
                                         reason="playwright is not installed (pip install playwright)")
    with playwright_api.sync_playwright() as driver:
        launched = driver.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield launched
        launched.close()
