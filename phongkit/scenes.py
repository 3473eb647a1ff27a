"""Loading scenes: bundled names or Mitsuba XML files, with overrides.

A scene is loaded once and rendered with several integrators (one per
technique), so :class:`Scene` keeps the loaded ``mi.Scene`` together with what
the techniques need: the ``local_phong`` settings the file declares, the
resolution, the default spp and a hash of everything the image depends on.

Loading goes through Mitsuba's own parser (``mitsuba.parser``): the file and its
``<include>``s are parsed with the overrides as loader parameters (the file's
``<default>``s), the film size, sample count and reconstruction filter are set on the
parsed nodes, and Mitsuba instantiates the result. Only ``--materials phong`` edits the
XML text first (:mod:`phongkit.materials`; Mitsuba has no such transform).

The content hash (provenance: what every image records) is taken on what Mitsuba loaded:
every file it read, by content (the XML, its includes, and every file a string property
names -- meshes, textures, environment maps, ``$param`` file names included), and the
loaded scene's parameters (``mi.traverse``), plus the settings phongkit applied. The
reference hash (the reference cache's key, :func:`reference_hash`) leaves the scene's
integrator out: what only the local renders read (``ambient``, ``form``, ``Ia_KEY``, a
``$param`` used only there) does not make a new path-traced reference.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib.resources
import json
import numbers
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import mitsuba as mi
import numpy as np

from . import backend
from .arguments import check_spp
from .errors import InvalidTypeError, InvalidValueError, PhongkitError
from .files import file_sha256
from .materials import MATERIAL_MODES, replace_materials

__all__ = ["DEFAULT_SCENE", "SCENES_DIR", "Scene", "bundled_scenes", "bundled_scenes_dir",
           "check_scene", "check_spp", "load_scene", "parse_resolution", "resolve_scene_path",
           "scene_description"]

#: The package the bundled scenes are installed as (pyproject.toml maps the repository's
#: top-level ``scenes/`` folder onto it, meshes included).
SCENES_PACKAGE = "phongkit.scene_files"
DEFAULT_SCENE = "cornell_box"
#: Comparisons use a box filter unless the scene's film names another one: the
#: gaussian default makes cheap renders 2.5x slower and correlates neighbouring
#: pixels, which the per-pixel z-test assumes independent.
DEFAULT_RFILTER = "box"
#: Emitter parameters (``mi.traverse`` key parts) that hold emitted light: never negative.
EMISSION_KEYS = ("intensity", "radiance", "irradiance", "data", "scale", "value")
#: local_phong settings that are light intensities (``Ia_KEY`` and friends are prefixed).
LOCAL_INTENSITY_KEYS = ("ambient", "Ia_", "Id_", "Is_")
#: load_scene's own keywords: a scene parameter of one of these names goes in ``params=``.
LOAD_KEYWORDS = ("res", "spp", "rfilter", "variant", "materials", "sensor", "params")
#: The settings of an ``<integrator type="light_paths">`` that ``-t global`` honours.
LIGHT_PATHS_SETTINGS = ("max_depth", "rr_depth", "hide_emitters", "bounces", "light_groups",
                        "channels")
#: Mitsuba's messages for plugins that exist only in other variants -> the variant family
#: that loads them (phongkit itself runs in RGB variants only: docs/design.md 2).
VARIANT_MESSAGES = (
    ("only be used in polarized mode", "spectral_polarized"),
    ("In non-spectral modes, the measured polarized", "spectral_polarized"),
    ("variants that perform a spectral simulation", "spectral"),
    ("Not implemented for non-spectral modes", "spectral"),
)


def bundled_scenes_dir() -> Path:
    """Where the bundled scenes are: ``$PHONGKIT_SCENES``, else the installed package data."""
    override = os.environ.get("PHONGKIT_SCENES")
    if override:
        return Path(override)
    try:
        return Path(str(importlib.resources.files(SCENES_PACKAGE)))
    except ModuleNotFoundError:  # a source checkout installed before the scenes were packaged
        return Path(__file__).resolve().parent.parent / "scenes"


SCENES_DIR = bundled_scenes_dir()


@dataclass
class Scene:
    """A loaded scene and what every technique needs to render it.

    Made by :func:`load_scene`, not by hand.

    Parameters
    ----------
    name
        The scene file's stem (``cornell_box``).
    path
        The resolved path of the scene file.
    mi_scene
        The loaded ``mi.Scene``.
    resolution
        The chosen sensor's film size, (W, H).
    spp
        The chosen sensor's sample count.
    rfilter
        The reconstruction filter renders use.
    local_config
        The settings of the scene's ``local_phong`` integrator (``{}`` without one).
    params
        The file parameters it was loaded with (``-D name=value``).
    content_hash
        sha256 over the files Mitsuba read, the loaded scene's parameters and the
        settings phongkit applied: what every render of it depends on.
    """

    name: str
    path: Path
    mi_scene: mi.Scene
    resolution: tuple[int, int]
    spp: int
    rfilter: str
    local_config: dict
    params: dict = field(default_factory=dict)
    content_hash: str = ""
    #: What the path-traced reference depends on: the scene without its integrator.
    reference_hash: str = ""
    variant: str = ""
    materials: str = "original"
    #: Which of the scene's sensors renders (its index in ``mi_scene.sensors()``).
    sensor: int = 0
    #: The ``mi.Sensor`` renders use (default: ``mi_scene.sensors()[sensor]``); a
    #: box-filtered copy in :meth:`box_filtered`.
    camera: object = None
    #: The chosen sensor with a box reconstruction filter, for the validations.
    box_camera: object = None
    #: The settings of the scene's own ``<integrator type="light_paths">`` (``-t global``).
    global_config: dict = field(default_factory=dict)

    @property
    def mi_sensor(self) -> mi.Sensor:
        """The sensor every render of this scene uses."""
        return self.camera if self.camera is not None else self.mi_scene.sensors()[self.sensor]

    def box_filtered(self) -> Scene:
        """This scene seen through a box-filtered copy of its sensor (same camera, film
        size, sampler and seed): every sample lands in one pixel, so two renders that
        agree sample by sample agree bitwise, whatever the scene's own filter."""
        if self.rfilter == "box" or self.box_camera is None:
            return self
        return dataclasses.replace(self, camera=self.box_camera, rfilter="box")
    #: ``--materials phong``: the BSDFs kept as they are, ``{"id", "type", "why"}`` each.
    materials_kept: list = field(default_factory=list)

    @property
    def has_single_delta_light(self) -> bool:
        emitters = self.mi_scene.emitters()
        return len(emitters) == 1 and mi.has_flag(emitters[0].flags(), mi.EmitterFlags.Delta)

    @property
    def null_bsdfs(self) -> list[str]:
        """The ids of the BSDFs with a null component (``mask``, ``null``,
        ``thindielectric``...), which light can pass straight through."""
        return sorted({shape.bsdf().id() or shape.bsdf().class_name()
                       for shape in self.mi_scene.shapes() if shape.bsdf() is not None
                       and mi.has_flag(shape.bsdf().flags(), mi.BSDFFlags.Null)})



def check_scene(scene: object, function: str = "render") -> Scene:
    """A loaded :class:`Scene` (not a name or a path), for ``function``'s message."""
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (str, os.PathLike)):
        raise InvalidTypeError(f"{function}() needs a loaded Scene, got the "
                               f"{type(scene).__name__} {str(scene)!r}; load it first: "
                               f"pk.{function}(pk.load_scene({str(scene)!r}), ...)")
    raise InvalidTypeError(f"{function}() needs a Scene from pk.load_scene(), got "
                           f"{type(scene).__name__}")


# ----------------------------------------------------------------------
#  Bundled scenes
# ----------------------------------------------------------------------

def bundled_scenes() -> dict[str, str]:
    """Bundled scene names and the one-line description each file opens with.

    Returns
    -------
    dict[str, str]
        Scene name -> the first line of the comment its XML file opens with.
    """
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


def _looks_like_a_path(name_or_path: str | os.PathLike) -> bool:
    text = str(name_or_path)
    return (isinstance(name_or_path, os.PathLike) or text.endswith(".xml") or os.sep in text
            or bool(os.altsep and os.altsep in text))


def resolve_scene_path(name_or_path: str | os.PathLike) -> Path:
    """A bundled scene name or a path to a Mitsuba XML file -> the file's path.

    A bare name (no ``.xml``, no folder) is a bundled scene first, so a folder called
    ``cornell_box`` in the working directory does not hide the bundled one; write
    ``./cornell_box`` for a file of that name.

    Parameters
    ----------
    name_or_path
        A bundled scene name (``phongkit scenes`` lists them) or a path to an XML file.

    Returns
    -------
    Path
        The scene file's path (resolved, for a file that is not bundled).

    Raises
    ------
    PhongkitError
        The path is a folder or does not exist, or the name is not a bundled scene.
    """
    text = str(name_or_path)
    is_path = _looks_like_a_path(name_or_path)
    if not is_path:
        bundled = SCENES_DIR / f"{text}.xml"
        if bundled.is_file():
            return bundled
    candidate = Path(text)
    if candidate.is_dir():
        inside = sorted(p.name for p in candidate.glob("*.xml"))
        hint = (f"give one of the XML files in it ({', '.join(inside[:3])}"
                f"{', ...' if len(inside) > 3 else ''})" if inside
                else "give the path of a Mitsuba XML file")
        raise PhongkitError(f"scene {text} is a folder, not a scene file; {hint}")
    if candidate.is_file():
        return candidate.resolve()
    if is_path:
        raise PhongkitError(f"scene file {text} does not exist; give a path to a Mitsuba "
                            "XML file or a bundled name (phongkit scenes lists them)")
    names = ", ".join(bundled_scenes()) or "(none found in " + str(SCENES_DIR) + ")"
    raise PhongkitError(f"unknown scene {text!r}; bundled scenes: {names}")


# ----------------------------------------------------------------------
#  Loading
# ----------------------------------------------------------------------

def load_scene(name_or_path: str | os.PathLike = DEFAULT_SCENE, *,
               res: int | tuple[int, int] | None = None, spp: int | None = None,
               rfilter: str | None = None, variant: str | None = None,
               materials: str = "original", sensor: int = 0,
               params: Mapping[str, object] | None = None, **overrides: object) -> Scene:
    """Load a bundled scene or a Mitsuba XML file.

    Parameters
    ----------
    name_or_path
        A bundled scene name or a path to a Mitsuba XML file
        (see :func:`resolve_scene_path`).
    res
        N or (W, H): overrides the chosen sensor's film size.
    spp
        Overrides the chosen sensor's sampler's sample count.
    rfilter
        Forces a reconstruction filter (default: the file's, else box).
    variant
        The Mitsuba variant to load it in (default: keep the active one if phongkit
        supports it, else the best; :func:`phongkit.backend.init`).
    materials
        ``"phong"`` replaces every BSDF by its Phong stand-in
        (:mod:`phongkit.materials`), for the local and the global renders alike.
    sensor
        Which of the scene's sensors renders (default: the first).
    params
        The file's parameters, for names that are keywords here, e.g.
        ``params={"spp": 8}`` for a ``$spp``.
    **overrides
        Set the file's parameters, as Mitsuba's ``-D name=value``: a ``<default>`` or a
        ``$name`` the file uses without one.

    Returns
    -------
    Scene
        The loaded scene.

    Raises
    ------
    PhongkitError
        Refused here, before any render, with one line: emitters with negative or NaN
        intensities, participating media, plugins that need another Mitsuba variant;
        also bad arguments (an unknown scene, ``materials`` or parameter, ``res=0``).
    """
    backend.init(variant)
    if materials not in MATERIAL_MODES:
        raise PhongkitError(f"materials must be one of {', '.join(MATERIAL_MODES)}, "
                            f"got {materials!r}")
    path = resolve_scene_path(name_or_path)
    resolution = None if res is None else parse_resolution(res)
    spp = None if spp is None else check_spp(spp)
    text = _read_scene_file(path)
    params = _loader_parameters(dict(params or {}), overrides)

    with _resolving_relative_to(path.parent):
        _check_parameters_used(path, text, params)
        state, conversion = _parse(path, text, params, materials)
        _check_media(state, path)
        sensors = _sensor_nodes(state, path)
        index = _check_sensor(sensor, len(sensors), path)
        chosen_filter = _configure_sensor(state, sensors[index], resolution, spp, rfilter)
        # Before instantiating: that replaces the parsed references by the objects.
        box_camera = (None if chosen_filter == "box"
                      else _box_filtered_sensor(state, sensors[index], path))
        global_config = _light_paths_settings(state)
        tree = reference_tree(state)
        mi_scene = _instantiate(state, path)
        settings = {"parameters": params, "rfilter": chosen_filter, "materials": materials,
                    "sensor": index}
        if conversion is not None and conversion.included:  # inlined: not in state.files
            settings["included"] = [file_sha256(f) for f in conversion.included]
        digests = _object_digests(mi_scene)  # (both hashes take them)
        content_hash = _content_hash(state, path, digests, settings)
        reference = reference_hash(tree, digests)

    _check_light_intensities(mi_scene, path)
    _check_material_values(mi_scene, path)
    camera = mi_scene.sensors()[index]
    size = camera.film().size()
    integrator = mi_scene.integrator()
    local_config = dict(integrator.config) if hasattr(integrator, "config") else {}
    _check_local_intensities(local_config, path)
    _check_light_overrides(integrator, mi_scene, path)
    return Scene(
        name=path.stem, path=path, mi_scene=mi_scene,
        resolution=(int(size[0]), int(size[1])),
        spp=int(camera.sampler().sample_count()),
        rfilter=chosen_filter, local_config=local_config, params=params,
        content_hash=content_hash, reference_hash=reference, variant=mi.variant(),
        materials=materials, sensor=index, camera=camera, box_camera=box_camera,
        global_config=global_config,
        materials_kept=conversion.kept if conversion is not None else [],
    )


def parse_resolution(res: int | str | tuple[int, int]) -> tuple[int, int]:
    """N, (W, H) or 'WxH' -> (W, H), both positive.

    A bad value (``0``, ``"big"``) raises :class:`~phongkit.errors.InvalidValueError`, a
    bad type (``1.5``) :class:`~phongkit.errors.InvalidTypeError`, as the other argument
    checks do (:mod:`phongkit.arguments`).
    """
    try:
        if isinstance(res, str):
            parts = res.lower().split("x")
            w, h = (int(parts[0]), int(parts[0])) if len(parts) == 1 else map(int, parts)
        elif isinstance(res, int):
            w = h = res
        else:
            w, h = (int(v) for v in res)
    except ValueError:
        raise InvalidValueError(f"resolution {res!r} is not N or WxH; give e.g. 64 or "
                                "128x96") from None
    except TypeError:
        raise InvalidTypeError(f"resolution {res!r} is not N or WxH; give e.g. 64 or "
                               "128x96") from None
    if w <= 0 or h <= 0 or w > 16384 or h > 16384:
        raise InvalidValueError(f"resolution {w}x{h} is out of range; give 1..16384 per side")
    return w, h


def _xml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ", ".join(str(v) for v in value)
    return str(value)


def _read_scene_file(path: Path) -> str:
    """The file's text, checked to be a well-formed Mitsuba scene (friendlier messages
    than the parser's for the two commonest mistakes)."""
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
    return text


def _loader_parameters(params: dict[object, object],
                       overrides: dict[str, object]) -> dict[str, str]:
    """Scene parameters (``params`` and keywords) -> Mitsuba loader parameters (text)."""
    for key in params:
        if key in overrides:
            raise PhongkitError(f"scene parameter {key!r} is given twice (as a keyword and "
                                "in params=); give it once")
        if not isinstance(key, str) or not re.fullmatch(r"[A-Za-z_][\w.-]*", key):
            raise PhongkitError(f"scene parameter name {key!r} is not one Mitsuba takes; "
                                "give a name like spp or light_scale")
    return {key: _xml_value(value) for key, value in {**params, **overrides}.items()}


def _parameter_hint(name: str) -> str:
    python = (f"load_scene(..., params={{{name!r}: ...}})" if name in LOAD_KEYWORDS
              else f"load_scene(..., {name}=...)")
    return f"use -D {name}=VALUE (or {python})"


def _check_parameters_used(path: Path, text: str, params: dict[str, str]) -> None:
    """Every parameter given is one the scene has: a ``<default>`` or a ``$name`` in the
    file or its includes (Mitsuba itself ignores the others, so a typo would go unseen)."""
    declared: dict[str, None] = {}
    used: dict[str, None] = {}
    for body in _scene_texts(path, text):
        declared.update(dict.fromkeys(re.findall(r"<default\s+name\s*=\s*[\"']([^\"']+)",
                                                 body)))
        used.update(dict.fromkeys(re.findall(r"\$([A-Za-z_][\w.-]*)", body)))
    unknown = [key for key in params if key not in declared and key not in used]
    if unknown:
        undeclared = [name for name in used if name not in declared]
        more = f"; without a <default>: {', '.join(undeclared)}" if undeclared else ""
        raise PhongkitError(f"scene {path.name} has no parameter {unknown[0]!r}; its "
                            f"<default> parameters: {', '.join(declared) or 'none'}{more}")


def _scene_texts(path: Path, text: str) -> list[str]:
    """The file's text and its ``<include>``s' (followed as the file resolver finds them;
    one that is missing is Mitsuba's to report)."""
    texts, queue, seen = [text], [text], {path}
    resolver = mi.file_resolver()
    while queue:
        for name in re.findall(r"<include\s+filename\s*=\s*[\"']([^\"']+)", queue.pop()):
            included = Path(str(resolver.resolve(name)))
            if included not in seen and included.is_file():
                seen.add(included)
                texts.append(_text_of(included))
                queue.append(texts[-1])
    return texts


def _text_of(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


@contextlib.contextmanager
def _resolving_relative_to(folder: Path) -> Iterator[None]:
    """Relative file names resolve against the scene's folder first, as ``mi.load_file``
    does: a copy of the thread's file resolver with the folder in front, the original
    put back afterwards (other entries a caller added survive)."""
    original = mi.file_resolver()
    resolver = mi.FileResolver(original)
    resolver.prepend(str(folder))
    mi.set_file_resolver(resolver)
    try:
        yield
    finally:
        mi.set_file_resolver(original)


def _parser_config() -> mi.parser.ParserConfig:
    # What mi.load_file uses by default (optimize=True, parallel=True): the same scene
    # object, hence the same pixels, as loading the file directly.
    config = mi.parser.ParserConfig(mi.variant())
    config.merge_equivalent = True
    config.merge_meshes = True
    config.parallel = True
    return config


def _parse(path: Path, text: str, params: dict[str, str], materials: str):  # noqa: ANN202
    """Parse the file and its includes with the loader parameters; Mitsuba's transforms
    (upgrade, references, merges) applied; with ``materials="phong"`` also what
    :func:`replace_materials` did (else None)."""
    config = _parser_config()
    conversion = root = None
    if materials == "phong":
        root = ET.fromstring(text)
        conversion = replace_materials(root, path.name, params)
    try:
        if root is not None:
            state = mi.parser.parse_string(config, ET.tostring(root, encoding="unicode"),
                                           **params)
        else:
            state = mi.parser.parse_file(config, str(path), **params)
        mi.parser.transform_all(config, state)
    except Exception as e:  # noqa: BLE001 - Mitsuba raises RuntimeError/ValueError with context
        undefined = re.search(r"undefined parameter: \$([\w.-]+)", str(e))
        if undefined:
            name = undefined.group(1)
            raise PhongkitError(f"scene {path.name} uses ${name} and gives it no <default>; "
                                f"{_parameter_hint(name)}") from None
        raise PhongkitError(f"cannot load scene {path}: {clean_mitsuba_error(e, path)}") \
            from None
    return state, conversion


def _instantiate(state, path: Path) -> mi.Scene:  # noqa: ANN001 - a mitsuba.parser.ParserState
    try:
        scene = mi.parser.instantiate(_parser_config(), state)
    except Exception as e:  # noqa: BLE001 - as in _parse
        raise PhongkitError(f"cannot load scene {path}: {_variant_hint(e, path)}") from None
    if not isinstance(scene, mi.Scene):
        raise PhongkitError(f"scene file {path} does not describe a scene; give a Mitsuba 3 "
                            "scene file")
    return scene


def _variant_hint(error: Exception, path: Path) -> str:
    """Mitsuba's message, and for a plugin that only another variant has, which one."""
    message = clean_mitsuba_error(error, path)
    family = next((v for text, v in VARIANT_MESSAGES if text in str(error)), None)
    if family is None:
        return message
    plugin = re.search(r'plugin of type "(\w+)"', message)
    what = f"its {plugin.group(1)} plugin" if plugin else "it"
    return (f"{what} loads only in a {family.replace('_', ' ')} variant of Mitsuba "
            f"(llvm_ad_{family} or cuda_ad_{family}), and phongkit runs in RGB variants "
            f"(llvm_ad_rgb, cuda_ad_rgb): render it with Mitsuba in that variant, or "
            f"replace the plugin to compare it here ({message})")


# ----------------------------------------------------------------------
#  The sensor: film size, sample count, reconstruction filter
# ----------------------------------------------------------------------

# Parsed nodes are addressed by index: ``state.nodes`` is a C++ vector, and a node object
# taken from it dangles once the vector grows (measured: a bus error).

def _children(state, parent: int) -> dict[object, int]:  # noqa: ANN001 - a ParserState
    """ObjectType -> index of the nested plugins of parsed node ``parent``."""
    props = state.nodes[parent].props
    return {state.nodes[props[key].index()].type: props[key].index() for key in props.keys()
            if props.type(key) == mi.Properties.Type.ResolvedReference}


def _add_node(state, parent: int, key: str, kind: object, plugin: str) -> int:  # noqa: ANN001
    """Nest a new parsed plugin ``plugin`` of ObjectType ``kind`` in node ``parent``."""
    node = mi.parser.SceneNode()
    node.type = kind
    node.props.set_plugin_name(plugin)
    node.file_index = state.nodes[parent].file_index
    state.nodes.append(node)
    index = len(state.nodes) - 1
    state.nodes[parent].props[key] = mi.Properties.ResolvedReference(index)
    return index


def _sensor_nodes(state, path: Path) -> list[int]:  # noqa: ANN001 - a ParserState
    """The parsed sensors of the scene itself, in file order: the first entries of
    ``mi.Scene.sensors()`` (which lists sensors nested in shapes, such as an
    irradiancemeter, after them)."""
    # (Mitsuba's merge transform nests the scene's children in a "merge" shape: not one.)
    in_shapes = {child for i, node in enumerate(state.nodes)
                 if node.type == mi.ObjectType.Shape and node.props.plugin_name() != "merge"
                 for child in _children_by_key(state, i).values()}
    sensors = [i for i, node in enumerate(state.nodes)
               if node.type == mi.ObjectType.Sensor and i not in in_shapes]
    if not sensors:
        raise PhongkitError(f"scene file {path} has no <sensor>; add a camera to render it")
    return sensors


def _check_sensor(sensor: object, count: int, path: Path) -> int:
    if isinstance(sensor, bool) or not isinstance(sensor, numbers.Integral):
        raise PhongkitError(f"sensor must be a sensor's index (an integer), got {sensor!r}")
    if not 0 <= sensor < count:
        which = "1 sensor (--sensor 0)" if count == 1 else \
            f"{count} sensors (--sensor 0 to {count - 1})"
        raise PhongkitError(f"scene {path.name} has {which}; there is no sensor {sensor}")
    return int(sensor)


def _configure_sensor(state, sensor: int, resolution: tuple[int, int] | None,  # noqa: ANN001
                      spp: int | None, rfilter: str | None) -> str:
    """Apply res/spp overrides and the reconstruction filter to the chosen sensor's
    parsed film and sampler; returns the filter's name."""
    film = _children(state, sensor).get(mi.ObjectType.Film)
    if film is None:
        film = _add_node(state, sensor, "film", mi.ObjectType.Film, "hdrfilm")
    if resolution is not None:
        state.nodes[film].props["width"] = resolution[0]
        state.nodes[film].props["height"] = resolution[1]
    if spp is not None:
        sampler = _children(state, sensor).get(mi.ObjectType.Sampler)
        if sampler is None:
            sampler = _add_node(state, sensor, "sampler", mi.ObjectType.Sampler, "independent")
        state.nodes[sampler].props["sample_count"] = spp
    existing = _children(state, film).get(mi.ObjectType.ReconstructionFilter)
    if existing is not None and rfilter is None:
        return state.nodes[existing].props.plugin_name()
    _set_filter(state, film, rfilter or DEFAULT_RFILTER)
    return rfilter or DEFAULT_RFILTER


def _set_filter(state, film: int, name: str) -> None:  # noqa: ANN001 - a ParserState
    """Give parsed film ``film`` a new reconstruction filter ``name``: a new node, the
    film's reference moved to it."""
    existing = _children(state, film).get(mi.ObjectType.ReconstructionFilter)
    if existing is not None:
        props = state.nodes[film].props
        for key in list(props.keys()):
            if (props.type(key) == mi.Properties.Type.ResolvedReference
                    and props[key].index() == existing):
                del props[key]
    _add_node(state, film, "rfilter", mi.ObjectType.ReconstructionFilter, name)


def _box_filtered_sensor(state, sensor: int, path: Path) -> mi.Sensor:  # noqa: ANN001
    """A copy of parsed sensor ``sensor`` with a box filter, instantiated on its own: a
    new parser state holding the sensor's subtree (film, sampler), its film's filter
    replaced. The scene itself is not touched."""
    copy = mi.parser.ParserState()
    for name in state.files:
        copy.files.append(name)

    def clone(index: int) -> int:
        node, new = state.nodes[index], mi.parser.SceneNode()
        new.type, new.file_index = node.type, node.file_index
        new.props = mi.Properties(node.props)
        copy.nodes.append(new)
        at = len(copy.nodes) - 1
        for key, child in _children_by_key(state, index).items():
            copy.nodes[at].props[key] = mi.Properties.ResolvedReference(clone(child))
        return at

    clone(sensor)
    film = _children(copy, 0).get(mi.ObjectType.Film)
    _set_filter(copy, film, "box")
    try:
        return mi.parser.instantiate(_parser_config(), copy)
    except Exception as e:  # noqa: BLE001 - as in _parse
        raise PhongkitError(f"cannot make a box-filtered copy of the sensor of {path}: "
                            f"{clean_mitsuba_error(e, path)}") from None


def _children_by_key(state, parent: int) -> dict[str, int]:  # noqa: ANN001 - a ParserState
    props = state.nodes[parent].props
    return {key: props[key].index() for key in props.keys()
            if props.type(key) == mi.Properties.Type.ResolvedReference}


def _light_paths_settings(state) -> dict:  # noqa: ANN001 - a ParserState
    """The settings of the scene's ``<integrator type="light_paths">``, if it has one."""
    for node in state.nodes:
        if node.type == mi.ObjectType.Integrator and node.props.plugin_name() == "light_paths":
            return {key: node.props[key] for key in node.props.keys()
                    if key in LIGHT_PATHS_SETTINGS}
    return {}


# ----------------------------------------------------------------------
#  What a scene may not contain
# ----------------------------------------------------------------------

def _check_media(state, path: Path) -> None:  # noqa: ANN001 - a ParserState
    """Participating media are refused: the reference (light_paths) is Mitsuba's ``path``
    operation for operation, and ``path`` ignores media, so every number would be that of
    the scene without them (docs/design.md 3.5)."""
    for index, node in enumerate(state.nodes):
        for key, child in _children_by_key(state, index).items():
            medium = state.nodes[child]
            if medium.type != mi.ObjectType.Medium:
                continue
            owner = (f"{node.props.plugin_name()} '{node.props.id()}'" if node.props.id()
                     else f"a {node.props.plugin_name()}")
            name = f" '{medium.props.id()}'" if medium.props.id() else ""
            # A sensor's medium comes unnamed (Mitsuba keys it "_arg_N").
            role = "the medium" if key.startswith("_arg") else f"the {key}"
            raise PhongkitError(
                f"scene {path.name} has a participating medium ({medium.props.plugin_name()}"
                f"{name}, {role} of {owner}): phongkit's reference mirrors Mitsuba's path "
                "integrator, which ignores media, so its numbers would be wrong; remove the "
                "medium to compare the surfaces (render it with Mitsuba's volpath)")


def _bad_values(values: np.ndarray) -> str | None:
    if np.isnan(values).any():
        return "NaN"
    if (values < 0).any():
        return "negative"
    return None


def _check_light_intensities(mi_scene: mi.Scene, path: Path) -> None:
    """Negative or NaN emission makes every fraction of the comparison meaningless."""
    for index, emitter in enumerate(mi_scene.emitters()):
        params = mi.traverse(emitter)
        for key in params.keys():
            if not any(part in EMISSION_KEYS for part in key.split(".")):
                continue
            problem = _bad_values(_as_array(params[key]))
            if problem:
                name = f"'{emitter.id()}'" if emitter.id() else f"#{index}"
                raise PhongkitError(f"light {name} in {path.name} has a {problem} {key}; "
                                    "light intensities must be >= 0: fix the scene or its "
                                    "parameter")


def _check_material_values(mi_scene: mi.Scene, path: Path) -> None:
    """A NaN or infinite BSDF parameter: Mitsuba's range checks pass NaN (a comparison
    with NaN is false), and it would turn the pixels it touches into NaN."""
    seen: set[int] = set()
    for index, shape in enumerate(mi_scene.shapes()):
        bsdf = shape.bsdf()
        if bsdf is None or id(bsdf) in seen:
            continue
        seen.add(id(bsdf))
        params = mi.traverse(bsdf)
        for key in params.keys():
            try:
                values = _as_array(params[key])
            except (TypeError, ValueError):
                continue  # a parameter Mitsuba cannot read back (the hair BSDF has one)
            if values.dtype.kind == "f" and not np.isfinite(values).all():
                problem = "NaN" if np.isnan(values).any() else "infinite"
                owner = (f"'{bsdf.id()}'" if bsdf.id() else
                         f"of shape '{shape.id()}'" if shape.id() else f"of shape #{index}")
                raise PhongkitError(f"the BSDF {owner} in {path.name} has a {problem} {key}; "
                                    "give it a finite value (reflectances in [0, 1]): fix "
                                    "the scene or its parameter")


def _check_local_intensities(config: dict, path: Path) -> None:
    for key, value in config.items():
        if not key.startswith(LOCAL_INTENSITY_KEYS):
            continue
        raw = value.get("value", value) if isinstance(value, dict) else value
        try:
            values = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            continue
        problem = _bad_values(values)
        if problem:
            raise PhongkitError(f"local_phong's {key} in {path.name} is {problem} "
                                f"({raw}); intensities must be >= 0: fix the scene or its "
                                "parameter")


def _check_light_overrides(integrator: mi.Integrator, mi_scene: mi.Scene, path: Path) -> None:
    """local_phong's Ia_/Id_/Is_KEY must each name an emitter (a typo is not ignored)."""
    if hasattr(integrator, "bind_overrides"):
        try:
            integrator.bind_overrides(list(mi_scene.emitters()))
        except ValueError as e:
            raise PhongkitError(f"{path.name}: {e}; fix the name in the scene") from None


# ----------------------------------------------------------------------
#  The content hash
# ----------------------------------------------------------------------

def _as_array(value: object) -> np.ndarray:
    """A traversed parameter (Dr.Jit array, transform, scalar) as a numpy array."""
    # A transform's matrix: a member of its class. (Not hasattr(value, "matrix"): Dr.Jit
    # reads that of a vector or colour as a swizzle, six copies of its first component.)
    if hasattr(type(value), "matrix"):
        value = value.matrix
    try:
        array = np.asarray(value)
    except Exception:  # noqa: BLE001 - something numpy cannot view: hash its text
        return np.frombuffer(repr(value).encode(), dtype=np.uint8)
    if array.dtype == object:
        return np.frombuffer(repr(value).encode(), dtype=np.uint8)
    return array


def _named_files(nodes: Iterable[object]) -> list[Path]:
    """Every existing file that a string property of ``nodes`` names (meshes, textures,
    environment maps), as the resolver finds it."""
    resolver = mi.file_resolver()
    named = []
    for node in nodes:
        props = node.props
        named += [props[key] for key in props.keys()
                  if props.type(key) == mi.Properties.Type.String and 0 < len(props[key]) < 4096]
    files = (Path(str(resolver.resolve(name))) for name in named)
    return list(dict.fromkeys(f for f in files if f.is_file()))


def _files_read(state, path: Path) -> list[Path]:  # noqa: ANN001 - a parser.ParserState
    """The files the parser read (the scene, its includes) and every file its nodes name."""
    resolver = mi.file_resolver()
    parsed = (Path(str(resolver.resolve(str(f)))) for f in state.files)
    return list(dict.fromkeys(f for f in (path, *parsed, *_named_files(state.nodes))
                              if f.is_file()))


def _content_hash(state, path: Path, digests: dict[str, list[str]],  # noqa: ANN001
                  settings: dict) -> str:
    """sha256 over the files Mitsuba read (by content), the loaded objects' parameters
    (``digests``, :func:`_object_digests`; the integrator's too) and the settings
    phongkit applied (loader parameters, filter, materials)."""
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
    for read in _files_read(state, path):
        digest.update(f"file\0{file_sha256(read)}\0".encode())
    _hash_objects(digest, digests, integrator=True)
    return digest.hexdigest()


def _object_digests(mi_scene: mi.Scene) -> dict[str, list[str]]:
    """The parameters of the loaded shapes (with their BSDFs), emitters, sensors (with
    their films) and the integrator: one digest per object, sorted, by kind. (Mitsuba's
    parallel loader lists shapes in varying order: one traversal of the whole scene
    hashed a Cornell box three ways in eight processes, measured.)"""
    objects = {"shape": mi_scene.shapes(), "emitter": mi_scene.emitters(),
               "sensor": mi_scene.sensors(),
               "integrator": [i for i in [mi_scene.integrator()] if i is not None]}
    return {kind: sorted(_object_digest(obj) for obj in loaded)
            for kind, loaded in objects.items()}


def _hash_objects(digest: hashlib._Hash, digests: dict[str, list[str]], *,
                  integrator: bool) -> None:
    """Feed :func:`_object_digests` into ``digest``; the integrator's with ``integrator``."""
    for kind, each_sorted in digests.items():
        if kind != "integrator" or integrator:
            for each in each_sorted:
                digest.update(f"{kind}\0{each}\0".encode())


def _hash_parameters(digest: hashlib._Hash, params: mi.SceneParameters) -> None:
    """Feed ``mi.traverse``'s parameters (in traversal order, objects without an id
    numbered) into ``digest``."""
    anonymous: dict[str, str] = {}
    for key in params.keys():
        # Objects without an id are keyed by their address: number them instead.
        stable = re.sub(r"object_\d+", lambda m: anonymous.setdefault(
            m.group(0), f"object#{len(anonymous)}"), key)
        try:
            value = params[key]
        except TypeError:  # a parameter without a value (hair's sigma_a, set by pigments)
            digest.update(f"{stable}\0unset\0".encode())
            continue
        array = _as_array(value)
        digest.update(f"{stable}\0{array.dtype.str}{array.shape}\0".encode())
        digest.update(np.ascontiguousarray(array).tobytes())


#: Parsed properties the reference does not read, by node type: it renders its own spp.
NOT_IN_REFERENCE = {"Sampler": ("sample_count",)}


def reference_tree(state) -> tuple[str, list[Path]]:  # noqa: ANN001 - a ParserState
    """The parsed scene without its integrator, as text, and the files its nodes name.

    Every node from the root down but the integrator's, with its type, plugin, id and
    properties (loader parameters already substituted), each reference replaced by the
    node it refers to (node indices shift when the integrator element changes: the tree
    does not). Taken before instantiation, which replaces the references by objects.
    """
    kept: list[object] = []
    tree = _describe(state, 0, kept)  # node 0 is the root, <scene>
    return tree, _named_files(kept)


def _describe(state, index: int, kept: list[object]) -> str:  # noqa: ANN001 - a ParserState
    """Node ``index`` of ``state`` as :func:`reference_tree` writes it (appending the nodes
    it visits to ``kept``). A function of the module, not a closure: a closure calling
    itself is a reference cycle, which kept the parser state, and with it the scene's
    objects, alive until the next garbage collection; the next scene then got other
    instance ids, and Dr.Jit compiled its kernels again for the new call-data layout."""
    node = state.nodes[index]
    props, skip = node.props, NOT_IN_REFERENCE.get(node.type.name, ())
    kept.append(node)
    parts = [f"{node.type.name}:{props.plugin_name()}:{props.id()}"]
    for key in sorted(props.keys()):
        kind = props.type(key)
        if key in skip:
            continue
        if kind == mi.Properties.Type.ResolvedReference:
            child = props[key].index()
            if state.nodes[child].type != mi.ObjectType.Integrator:
                parts.append(f"{key}=({_describe(state, child, kept)})")
        elif kind == mi.Properties.Type.String:
            parts.append(f"{key}={props[key]!r}")
        else:
            array = _as_array(props[key])
            parts.append(f"{key}:{kind.name}={array.dtype.str}{array.shape}"
                         f"{np.ascontiguousarray(array).tobytes().hex()}")
    return ";".join(parts)


def reference_hash(tree: tuple[str, list[Path]], digests: dict[str, list[str]]) -> str:
    """sha256 of what a path-traced reference of the scene depends on, and nothing else.

    ``tree`` is :func:`reference_tree` of the parsed scene (shapes, BSDFs, textures,
    emitters, sensors, films, samplers, filters: everything but the integrator); the files
    its nodes name (meshes, textures) are hashed by content, and so are the parameters
    (``mi.traverse``) of the loaded shapes (with their BSDFs), emitters and sensors (with
    their films): ``digests``, :func:`_object_digests`, without the integrator's. The XML
    text itself is not hashed: it also holds the ``local_phong`` element, which only the
    local renders read.
    """
    text, named = tree
    digest = hashlib.sha256(text.encode())
    for file in named:
        digest.update(f"file\0{file_sha256(file)}\0".encode())
    _hash_objects(digest, digests, integrator=False)
    return digest.hexdigest()


def _object_digest(obj: mi.Object) -> str:
    digest = hashlib.sha256()
    _hash_parameters(digest, mi.traverse(obj))
    return digest.hexdigest()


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
