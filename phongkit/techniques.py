"""The techniques: one table of what renders each, what checks it and what it writes.

Every place that names a technique reads :data:`TECHNIQUES`: :func:`phongkit.rendering.
render` and :func:`~phongkit.rendering.integrator_dict` (how it renders), ``phongkit render
-t`` (its choices and help), :meth:`phongkit.comparison.Comparison.save` (the file it is
saved as) and the validations of metrics.json (docs/design.md 3.3, 3.5). Adding a
technique is one :func:`register` call (or one entry below).

A technique is rendered either by a Mitsuba integrator (``integrator`` and its
``properties``) or by a Python function (``renderer``, a dotted path imported on first
use: ``"phongkit.raster:render"``), called as ``renderer(scene, technique, spp=, seed=,
light=, options=)`` and returning a :class:`phongkit.rendering.Image`.

Dependency-free (no Mitsuba, no Dr.Jit, no numpy): the command line builds its choices
and help from this table before it loads anything.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from .errors import InvalidValueError

__all__ = ["TECHNIQUES", "Technique", "get", "help_text", "register", "unregister"]


@dataclass(frozen=True)
class Technique:
    """One technique of the comparison.

    Parameters
    ----------
    name
        What ``-t`` and ``pk.render(scene, name)`` call it.
    help
        One line for people: what renders it.
    integrator
        The Mitsuba integrator plugin that renders it (``None`` with ``renderer``).
    properties
        The integrator's properties this technique fixes (``{"max_depth": 2}``); the
        caller's ``options`` go on top.
    local
        It is the local model: it starts from the scene's ``local_phong`` configuration
        and may be restricted to one light. Techniques that are not local take only
        ``hide_emitters`` from that configuration.
    drop
        Prefixes of the scene's ``local_phong`` properties it leaves out (``Ia_``: the
        scene's ambient intensity).
    renderer
        ``"module:function"`` that renders it instead of an integrator (imported lazily).
    validation
        The entry of metrics.json's ``validation`` that checks this technique's render
        (``None``: no check covers it).
    file
        The EXR a comparison saves its render as (``None``: a comparison does not keep it).
    """

    name: str
    help: str
    integrator: str | None = None
    properties: Mapping[str, object] = field(default_factory=dict)
    local: bool = False
    drop: tuple[str, ...] = ()
    renderer: str | None = None
    validation: str | None = None
    file: str | None = None

    def __post_init__(self) -> None:
        if (self.integrator is None) == (self.renderer is None):
            raise ValueError(f"technique {self.name!r}: give an integrator or a renderer, "
                             "exactly one")
        object.__setattr__(self, "properties", MappingProxyType(dict(self.properties)))

    @property
    def has_paths(self) -> bool:
        """Whether it traces paths, so that ``max_depth`` applies."""
        return "max_depth" in self.properties

    @property
    def needs_jit(self) -> bool:
        """light_paths runs as a Dr.Jit loop: scalar variants would run it in Python."""
        return self.integrator == "light_paths"

    def integrator_dict(self, local_config: Mapping[str, object],
                        options: Mapping[str, object] | None = None) -> dict:
        """The integrator as a ``mi.load_dict`` mapping, from the scene's ``local_phong``
        configuration and the caller's ``options`` (on top)."""
        if self.integrator is None:
            raise ValueError(f"technique {self.name!r} is rendered by {self.renderer}, not "
                             "by an integrator")
        if self.local:
            inherited = {k: v for k, v in local_config.items()
                         if not any(k.startswith(prefix) for prefix in self.drop)}
        else:
            inherited = {"hide_emitters": bool(local_config.get("hide_emitters", False))}
        return {**inherited, "type": self.integrator, **self.properties, **dict(options or {})}

    def render_function(self) -> Callable[..., object]:
        """The function of ``renderer``, imported now."""
        if self.renderer is None:
            raise ValueError(f"technique {self.name!r} is rendered by an integrator")
        module, _, function = self.renderer.partition(":")
        return getattr(importlib.import_module(module), function)


#: name -> Technique, in the order the help lists them.
TECHNIQUES: dict[str, Technique] = {}


def register(technique: Technique) -> Technique:
    """Add ``technique`` to :data:`TECHNIQUES` (a name may be registered once)."""
    if technique.name in TECHNIQUES:
        raise ValueError(f"technique {technique.name!r} is registered already")
    TECHNIQUES[technique.name] = technique
    return technique


def unregister(name: str) -> None:
    """Remove a technique (tests that register one of their own)."""
    del TECHNIQUES[name]


def get(name: str) -> Technique:
    """The technique called ``name``, or an error that lists them."""
    technique = TECHNIQUES.get(name) if isinstance(name, str) else None
    if technique is None:
        raise InvalidValueError(f"unknown technique {name!r}; use one of "
                                f"{', '.join(TECHNIQUES)}")
    return technique


def help_text() -> str:
    """The techniques for ``-t``'s help: ``name: help`` each."""
    return "; ".join(f"{t.name}: {t.help}" for t in TECHNIQUES.values())


def validations() -> list[str]:
    """The validations the techniques name, in the table's order, each once."""
    return list(dict.fromkeys(t.validation for t in TECHNIQUES.values() if t.validation))


# ----------------------------------------------------------------------
#  The table
# ----------------------------------------------------------------------

for _technique in (
    Technique("local", "local_phong as the scene configures it, shadows off",
              integrator="local_phong", properties={"shadows": False}, local=True,
              file="local.exr"),
    Technique("local_shadowed", "local_phong with shadow rays, ambient 0",
              integrator="local_phong", properties={"shadows": True, "ambient": 0.0},
              local=True, drop=("Ia_",), validation="local_shadowed_vs_direct",
              file="local_shadowed.exr"),
    Technique("local_ao", "local_phong with shadow rays and its ambient weighted by "
              "ambient occlusion", integrator="local_phong",
              properties={"shadows": True, "ambient_occlusion": True}, local=True,
              file="local_ao.exr"),
    Technique("direct", "light_paths, max_depth=2: Mitsuba's path tracer, direct light only",
              integrator="light_paths", properties={"max_depth": 2},
              validation="local_shadowed_vs_direct", file="direct.exr"),
    Technique("global", "light_paths, max_depth=-1: the rendering equation, split by light "
              "path", integrator="light_paths", properties={"max_depth": -1},
              validation="light_paths_vs_path", file="global.exr"),
    Technique("path", "Mitsuba's own path integrator, max_depth=-1 (to check light_paths "
              "against)", integrator="path", properties={"max_depth": -1},
              validation="light_paths_vs_path"),
    Technique("mitsuba_direct", "Mitsuba's own direct integrator, one emitter sample and "
              "no BSDF sample (to check local_shadowed against where path at max_depth=2 "
              "cannot be: BSDFs with a null component)", integrator="direct",
              properties={"emitter_samples": 1, "bsdf_samples": 0},
              validation="local_shadowed_vs_direct"),

    Technique("raster", "OpenGL shaders, the pipeline model: flat, Gouraud or Phong shading, "
              "shadow maps; checked against a pixel-centre local_phong",
              renderer="phongkit.raster:render_technique", validation="raster_vs_local"),
):
    register(_technique)
del _technique
