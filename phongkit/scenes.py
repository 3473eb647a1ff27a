"""Loading scenes: bundled names or Mitsuba XML files, with overrides.

A scene is loaded once and rendered with several integrators (one per
technique), so :class:`Scene` keeps the loaded ``mi.Scene`` together with what
the techniques need: the ``local_phong`` settings the file declares, the
resolution, the default spp and a hash of everything the image depends on.
"""

from __future__ import annotations

import hashlib
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import mitsuba as mi

from . import backend
from .errors import PhongkitError
from .materials import MATERIAL_MODES, replace_materials

#: Where the bundled scenes live (the repository's top-level ``scenes/``);
#: PHONGKIT_SCENES points elsewhere.
SCENES_DIR = Path(os.environ.get("PHONGKIT_SCENES", Path(__file__).resolve().parent.parent
                                 / "scenes"))
DEFAULT_SCENE = "cornell_box"
#: Comparisons use a box filter unless the scene's film names another one: the
#: gaussian default makes cheap renders 2.5x slower and correlates neighbouring
#: pixels, which the per-pixel z-test assumes independent.
DEFAULT_RFILTER = "box"


@dataclass
class Scene:
    """A loaded scene and what every technique needs to render it."""

    name: str
    path: Path
    mi_scene: mi.Scene
    resolution: tuple[int, int]
    spp: int
    rfilter: str
    local_config: dict
    params: dict = field(default_factory=dict)
    content_hash: str = ""
    variant: str = ""
    materials: str = "original"

    @property
    def has_single_delta_light(self) -> bool:
        emitters = self.mi_scene.emitters()
        return len(emitters) == 1 and mi.has_flag(emitters[0].flags(), mi.EmitterFlags.Delta)


# ----------------------------------------------------------------------
#  Bundled scenes
# ----------------------------------------------------------------------

def bundled_scenes() -> dict[str, str]:
    """Bundled scene names and the one-line description each file opens with."""
    scenes = {}
    for path in sorted(SCENES_DIR.glob("*.xml")):
        scenes[path.stem] = scene_description(path)
    return scenes


def scene_description(path: Path) -> str:
    match = re.search(r"<!--(.*?)-->", path.read_text(encoding="utf-8"), re.S)
    if not match:
        return ""
    lines = [line.strip() for line in match.group(1).strip().splitlines()]
    return lines[0] if lines else ""


def resolve_scene_path(name_or_path: str | os.PathLike) -> Path:
    """A bundled scene name or a path to a Mitsuba XML file -> the file's path."""
    text = str(name_or_path)
    candidate = Path(text)
    if text.endswith(".xml") or os.sep in text or candidate.exists():
        if not candidate.is_file():
            raise PhongkitError(f"scene file {text} does not exist; give a path to a Mitsuba "
                                "XML file or a bundled name (phongkit scenes lists them)")
        return candidate.resolve()
    bundled = SCENES_DIR / f"{text}.xml"
    if bundled.is_file():
        return bundled
    names = ", ".join(bundled_scenes()) or "(none found in " + str(SCENES_DIR) + ")"
    raise PhongkitError(f"unknown scene {text!r}; bundled scenes: {names}")


# ----------------------------------------------------------------------
#  Loading
# ----------------------------------------------------------------------

def load_scene(name_or_path: str | os.PathLike = DEFAULT_SCENE, *,
               res: int | tuple[int, int] | None = None, spp: int | None = None,
               rfilter: str | None = None, variant: str | None = None,
               materials: str = "original", **overrides: object) -> Scene:
    """Load a bundled scene or a Mitsuba XML file.

    ``res`` (N or (W, H)) and ``spp`` override the file's film and sampler;
    other keyword arguments set the file's ``<default name=...>`` parameters.
    ``rfilter`` forces a reconstruction filter (default: the file's, else box).
    ``materials="phong"`` replaces every BSDF by its Phong stand-in
    (:mod:`phongkit.materials`), for the local and the global renders alike.
    """
    backend.init(variant)
    if materials not in MATERIAL_MODES:
        raise PhongkitError(f"materials must be one of {', '.join(MATERIAL_MODES)}, "
                            f"got {materials!r}")
    path = resolve_scene_path(name_or_path)
    resolution = None if res is None else parse_resolution(res)
    if spp is not None:
        check_spp(spp)

    try:
        text = path.read_text(encoding="utf-8")
        root = ET.fromstring(text)
    except (OSError, UnicodeDecodeError) as e:
        raise PhongkitError(f"cannot read scene file {path}: {e}") from None
    except ET.ParseError as e:
        raise PhongkitError(f"scene file {path} is not well-formed XML ({e}); "
                            "fix the file") from None
    if root.tag != "scene":
        raise PhongkitError(f"scene file {path} has <{root.tag}> at its root, not <scene>; "
                            "give a Mitsuba 3 scene file")

    declared = {d.get("name"): d.get("value") for d in root.iter("default")}
    params: dict[str, str] = {}
    if resolution is not None and "res" in declared and resolution[0] == resolution[1]:
        params["res"] = str(resolution[0])
        resolution = None
    if spp is not None and "spp" in declared:
        params["spp"] = str(spp)
        spp = None
    for key, value in overrides.items():
        if key not in declared:
            known = ", ".join(k for k in declared if k) or "none"
            raise PhongkitError(f"scene {path.name} has no parameter {key!r}; "
                                f"its <default> parameters: {known}")
        params[key] = _xml_value(value)

    if materials == "phong":
        replace_materials(root, path.name)
    chosen_filter = _patch_sensor(root, path, resolution, spp, rfilter)
    xml = ET.tostring(root, encoding="unicode")
    mi_scene = _load_xml(xml, path, params)

    sensor = mi_scene.sensors()[0]
    size = sensor.film().size()
    integrator = mi_scene.integrator()
    local_config = integrator.config if hasattr(integrator, "config") else {}
    return Scene(
        name=path.stem, path=path, mi_scene=mi_scene,
        resolution=(int(size[0]), int(size[1])),
        spp=int(sensor.sampler().sample_count()),
        rfilter=chosen_filter, local_config=dict(local_config), params=params,
        content_hash=_content_hash(path, xml, params),
        variant=mi.variant(), materials=materials,
    )


def parse_resolution(res: int | str | tuple[int, int]) -> tuple[int, int]:
    """N, (W, H) or 'WxH' -> (W, H), both positive."""
    try:
        if isinstance(res, str):
            parts = res.lower().split("x")
            w, h = (int(parts[0]), int(parts[0])) if len(parts) == 1 else map(int, parts)
        elif isinstance(res, int):
            w = h = res
        else:
            w, h = (int(v) for v in res)
    except (TypeError, ValueError):
        raise PhongkitError(f"resolution {res!r} is not N or WxH; give e.g. 64 or 128x96") \
            from None
    if w <= 0 or h <= 0 or w > 16384 or h > 16384:
        raise PhongkitError(f"resolution {w}x{h} is out of range; give 1..16384 per side")
    return w, h


def check_spp(spp: object, name: str = "spp") -> int:
    if isinstance(spp, bool) or not isinstance(spp, int) or spp <= 0:
        raise PhongkitError(f"{name} must be a positive integer, got {spp!r}")
    return spp


def _xml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ", ".join(str(v) for v in value)
    return str(value)


def _patch_sensor(root: ET.Element, path: Path, resolution: tuple[int, int] | None,
                  spp: int | None, rfilter: str | None) -> str:
    """Apply res/spp overrides and the reconstruction filter to the first sensor's film."""
    sensor = root.find("sensor")
    if sensor is None:
        raise PhongkitError(f"scene file {path} has no <sensor>; add a camera to render it")
    film = sensor.find("film")
    if film is None:
        film = ET.SubElement(sensor, "film", {"type": "hdrfilm"})
    if resolution is not None:
        for name, value in zip(("width", "height"), resolution):
            _set_child(film, "integer", name, str(value))
    if spp is not None:
        sampler = sensor.find("sampler")
        if sampler is None:
            sampler = ET.SubElement(sensor, "sampler", {"type": "independent"})
        _set_child(sampler, "integer", "sample_count", str(spp))
    existing = film.find("rfilter")
    if rfilter is not None or existing is None:
        if existing is not None:
            film.remove(existing)
        film.append(ET.Element("rfilter", {"type": rfilter or DEFAULT_RFILTER}))
        return rfilter or DEFAULT_RFILTER
    return existing.get("type", "?")


def _set_child(parent: ET.Element, tag: str, name: str, value: str) -> None:
    for child in parent:
        if child.get("name") == name:
            child.tag = tag
            child.set("value", value)
            return
    ET.SubElement(parent, tag, {"name": name, "value": value})


def _load_xml(xml: str, path: Path, params: dict[str, str]) -> mi.Scene:
    # Relative mesh/texture paths resolve against the scene's folder, as load_file does.
    resolver = mi.file_resolver()
    saved = [str(resolver[i]) for i in range(len(resolver))]
    resolver.prepend(str(path.parent))
    try:
        return mi.load_string(xml, **params)
    except Exception as e:  # noqa: BLE001 - Mitsuba raises RuntimeError/ValueError with context
        raise PhongkitError(f"cannot load scene {path}: {clean_mitsuba_error(e, path)}") \
            from None
    finally:
        resolver.clear()
        for entry in saved:
            resolver.append(entry)


def clean_mitsuba_error(error: Exception, path: Path | None = None) -> str:
    """Mitsuba's nested error text -> one readable line."""
    text = str(error)
    # A Python plugin's exception arrives with its traceback: keep only the message.
    if "Traceback (most recent call last):" in text:
        before, _, trace = text.partition("Traceback (most recent call last):")
        message = re.findall(r"^\w*(?:Error|Exception): (.*)$", trace, re.M)
        text = before + (message[-1] if message else trace.strip().splitlines()[-1])
    text = re.sub(r"\[[\w./-]+:\d+\]\s*", "", text)
    if path is not None:
        text = text.replace("At string", f"in {path.name}").replace(
            "while loading string", f"while loading {path.name}")
    text = " ".join(line.strip() for line in text.splitlines() if line.strip())
    return text


def _content_hash(path: Path, xml: str, params: dict[str, str]) -> str:
    """sha256 over the effective XML, its parameters and every file it references."""
    digest = hashlib.sha256(xml.encode())
    digest.update(repr(sorted(params.items())).encode())
    for filename in sorted(set(re.findall(r'name="filename"\s+value="([^"]+)"', xml))):
        referenced = (path.parent / filename)
        digest.update(filename.encode())
        if referenced.is_file():
            digest.update(hashlib.sha256(referenced.read_bytes()).digest())
    return digest.hexdigest()
