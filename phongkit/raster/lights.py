"""The scene's lights and local_phong settings, as the shaders' uniforms.

Point, spot and directional lights as Mitsuba defines them (E_l = I/d^2, times the spot's
falloff; the directional light's irradiance); planar area lights collapsed to a point at
their centre with intensity L_e A cos(theta_e), as local_phong's ``area_lights=point``
(docs/design.md 3.2). Environment lights and area lights on curved shapes have no
pipeline counterpart: they are refused, by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import PhongkitError

#: Light codes the shaders know.
POINT, SPOT, DIRECTIONAL, AREA = 0, 1, 2, 3
#: Most lights one draw shades (uniform arrays in the shaders).
MAX_LIGHTS = 16
FORM_CODES = {"physical": 0, "classic": 1, "flat": 2}


@dataclass
class Light:
    kind: int
    position: np.ndarray                 # point, spot, area: where; directional: unused
    direction: np.ndarray                # spot: its axis; directional: where light travels;
                                         # area: the emitter's normal
    intensity: tuple[float, float, float]  # I (point, spot), E (directional), L_e A (area)
    spot: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    # (cos cutoff, cutoff, cos beam width, 1 / (cutoff - beam width)), radians
    diffuse_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)   # Id_l / I_l (classic)
    specular_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)  # Is_l / I_l (classic)
    name: str = ""
    #: spot: world -> light space (Mitsuba's float32 inverse of to_world, 3x3), so the
    #: falloff's cos(theta) rounds as Mitsuba's does (its cone edge is ill-conditioned)
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))


@dataclass
class Shading:
    """local_phong's settings as the scene configures them."""

    form: str
    ambient: tuple[float, float, float]
    kc: float
    kl: float
    kq: float
    hide_emitters: bool
    lights: list[Light] = field(default_factory=list)


def _values(value: object) -> list[float]:
    raw = value.get("value", value) if isinstance(value, dict) else value
    array = np.asarray(raw, dtype=np.float64).ravel()
    return [float(v) for v in (np.repeat(array[:1], 3) if array.size == 1 else array[:3])]


def _emitter_name(emitter: object, index: int) -> str:
    return f"'{emitter.id()}'" if emitter.id() else f"#{index}"


def _is_planar(shape: object) -> bool:
    import mitsuba as mi

    kind = shape.shape_type()
    if kind in (mi.ShapeType.Rectangle, mi.ShapeType.Disk):
        return True
    if not shape.is_mesh():
        return False
    pos = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
    faces = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
    n = np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    return bool(np.all(n @ n[0] > 1 - 1e-6))


def _area_light(emitter: object, name: str) -> Light:
    """local_phong's ``_area_light_as_point``: centre of the bbox, normal at uv (0.5, 0.5)."""
    import drjit as dr
    import mitsuba as mi

    from ..plugins import rgb_values

    shape = emitter.get_shape()
    if not _is_planar(shape):
        raise PhongkitError(f"-t raster cannot draw area light {name}: its shape is not "
                            "planar, and only planar area lights collapse to a point light "
                            "(area_lights=point); render it with -t local")
    area = float(dr.slice(shape.surface_area()))
    centre = np.array(shape.bbox().center(), dtype=np.float64).ravel()
    at_centre = shape.sample_position(0.0, mi.Point2f(0.5, 0.5))
    normal = np.array(at_centre.n, dtype=np.float64).ravel()
    Le = rgb_values(mi.traverse(emitter)["radiance.value"])
    return Light(AREA, centre, normal / np.linalg.norm(normal),
                 tuple(v * area for v in Le), name=name)


def scene_lights(mi_scene: object, local_config: dict) -> list[Light]:
    """Every emitter of the scene as a pipeline light (refusing the ones it cannot draw)."""
    import mitsuba as mi

    from ..plugins import rgb_values

    lights = []
    for index, emitter in enumerate(mi_scene.emitters()):
        name = _emitter_name(emitter, index)
        kind = str(emitter).split("[", 1)[0]
        params = mi.traverse(emitter)
        if kind == "PointLight":
            light = Light(POINT, np.array(params["position"], dtype=np.float64).ravel(),
                          np.zeros(3), tuple(rgb_values(params["intensity.value"])), name=name)
        elif kind == "SpotLight":
            to_world = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
            axis = to_world[:3, 2] / np.linalg.norm(to_world[:3, 2])
            cutoff = float(np.asarray(params["cutoff_angle"]).ravel()[0])
            beam = float(np.asarray(params["beam_width"]).ravel()[0])
            if cutoff > math.pi:  # degrees (traverse gives radians in Mitsuba 3.9)
                cutoff, beam = math.radians(cutoff), math.radians(beam)
            spot = (math.cos(cutoff), cutoff, math.cos(beam), 1.0 / (cutoff - beam))
            inverse = np.array(params["to_world"].inverse().matrix,
                               dtype=np.float64).reshape(4, 4)[:3, :3]
            light = Light(SPOT, to_world[:3, 3].copy(), axis,
                          tuple(rgb_values(params["intensity.value"])), spot, name=name,
                          frame=inverse)
        elif kind == "DirectionalEmitter":
            to_world = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
            d = to_world[:3, 2] / np.linalg.norm(to_world[:3, 2])
            light = Light(DIRECTIONAL, np.zeros(3), d,
                          tuple(rgb_values(params["irradiance.value"])), name=name)
        elif kind == "AreaLight":
            light = _area_light(emitter, name)
        else:
            raise PhongkitError(f"-t raster cannot draw light {name}: it is a {kind} (an "
                                "environment or textured light has no pipeline counterpart); "
                                "the pipeline draws point, spot, directional and planar area "
                                "lights (render it with -t local)")
        light.diffuse_scale = _override_scale(local_config, "Id_", emitter, light.intensity)
        light.specular_scale = _override_scale(local_config, "Is_", emitter, light.intensity)
        lights.append(light)
    if len(lights) > MAX_LIGHTS:
        raise PhongkitError(f"-t raster shades at most {MAX_LIGHTS} lights; the scene has "
                            f"{len(lights)}")
    return lights


def _override_scale(config: dict, prefix: str, emitter: object,
                    own: tuple[float, float, float]) -> tuple[float, float, float]:
    """Id_l / I_l (or Is_l / I_l): the classic form's per-light overrides."""
    key = prefix + (emitter.id() or "")
    if not emitter.id() or key not in config:
        return (1.0, 1.0, 1.0)
    return tuple(o / c if c > 0 else 0.0 for o, c in zip(_values(config[key]), own))


def scene_shading(mi_scene: object, local_config: dict) -> Shading:
    """local_phong's form, ambient (I_a plus every Ia_KEY), attenuation and lights."""
    ambient = np.array(_values(local_config.get("ambient", 0.0)))
    for key, value in local_config.items():
        if key.startswith("Ia_"):
            ambient = ambient + np.array(_values(value))
    return Shading(
        form=str(local_config.get("form", "physical")),
        ambient=tuple(float(v) for v in ambient),
        kc=float(local_config.get("kc", 0.0)), kl=float(local_config.get("kl", 0.0)),
        kq=float(local_config.get("kq", 1.0)),
        hide_emitters=bool(local_config.get("hide_emitters", False)),
        lights=scene_lights(mi_scene, local_config))
