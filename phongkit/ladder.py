"""The ladder: how far each classic fix closes the gap to the rendering equation.

Numpy only: every rung is made from renders a comparison already has (docs/design.md 3.6),
and each is measured against the global render. The rungs are one table, :data:`RUNGS`
(adding one is one entry, or one :func:`register`); from the local model up:

    local                    local (Phong, constant ambient A = ka Ia)
    shadows                  local_shadowed + A
    ambient_occlusion        local_shadowed + ka Ia AO          (the local_ao render)
    best_ambient             local_shadowed + ka Ia*            (Ia* fitted in closed form)
    best_ambient_occlusion   local_shadowed + ka AO Ia**        (Ia** fitted likewise)
    whitted                  emission + whitted                 (delta chains, then direct)
    bounce_k                 emission + bounce.1 + ... + bounce.k   (k < N)
    global                   the global render itself

``missing_fraction`` is the share of the global image's luminance a rung still lacks,
(sum Y(global) - sum Y(rung)) / sum Y(global): negative where a rung is too bright.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from . import metrics
from .decompose import AmbientFit, Fractions, best_ambient
from .errors import InvalidValueError
from .flip import FlipReference

# ----------------------------------------------------------------------
#  The rungs: one table (docs/design.md 3.6)
# ----------------------------------------------------------------------

#: How a rung follows the page's light sliders: ``each`` light (it is made of per-light
#: layers), only a ``uniform`` scale of all of them (path channels without a per-light
#: split), or ``fixed`` (a render of its own: the page shows its rendered values).
FOLLOWS = ("each", "uniform", "fixed")


@dataclass(frozen=True)
class LadderInputs:
    """What the rungs are made of: the comparison's images (float, HxWx3).

    ``local`` is the local render (constant ambient ``ambient`` = ka Ia), ``shadowed`` the
    shadowed one without ambient, ``ambient_occlusion`` the local_ao render, ``ao`` its
    occlusion, ``channels`` the light_paths channels of the global render (``emission``,
    ``whitted``, ``bounce.k``), ``fits`` the ambients fitted by :func:`fit_ambients`, and
    ``renders`` the comparison's renders by technique (for rungs that are a render of
    their own; each with ``rgb`` and ``time_s``).
    """

    local: np.ndarray | None = None
    ambient: np.ndarray | None = None
    ka: np.ndarray | None = None
    shadowed: np.ndarray | None = None
    ambient_occlusion: np.ndarray | None = None
    ao: np.ndarray | None = None
    global_: np.ndarray | None = None
    channels: Mapping[str, np.ndarray] = field(default_factory=dict)
    bounces: int = 0
    fits: LadderFits | None = None
    renders: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class RungSpec:
    """One rung of the ladder, as the table holds it.

    Parameters
    ----------
    id
        Its name in metrics.json (``ladder/ID.exr``); ``bounce_{k}`` with ``per_bounce``.
    label
        For people; ``{k}`` and ``{indirect}`` (k - 1) with ``per_bounce``.
    image
        ``image(inputs)`` (``image(inputs, k)`` with ``per_bounce``): the rung's image
        from :class:`LadderInputs`. None with ``technique``.
    follows
        How it follows the page's light sliders: one of :data:`FOLLOWS`.
    page
        How the live page recomposes it from its layers (``live.js``): ``base`` (one of
        the page's images: ``unshadowed``, ``shadowed``, ``direct``, ``global``), and
        optionally ``add`` (a layer: ``ka``, ``ka_ao``, ``occlusion_weight``, or
        ``beyond``: global - the rung at the rendered lights) times ``times`` (``ambient``:
        the Ia sliders; ``fit``: the least-squares Ia of base + add Ia against global;
        ``-uniform``: minus the common light scale). None: the page cannot recompose it.
    per_bounce
        One rung for each bounce channel k = 2 .. bounces - 1.
    technique
        The rung is this technique's render (``inputs.renders``), with its time per frame.
    """

    id: str
    label: str
    image: Callable[..., np.ndarray] | None = None
    follows: str = "each"
    page: Mapping[str, str] | None = None
    per_bounce: bool = False
    technique: str | None = None

    def __post_init__(self) -> None:
        if self.follows not in FOLLOWS:
            raise ValueError(f"rung {self.id!r}: follows must be one of {FOLLOWS}")
        if (self.image is None) == (self.technique is None):
            raise ValueError(f"rung {self.id!r}: give an image or a technique, exactly one")

    def expand(self, bounces: int) -> list[RungSpec]:
        """The concrete rungs of this entry (one, or one per bounce channel)."""
        if not self.per_bounce:
            return [self]
        return [dataclasses.replace(self, id=self.id.format(k=k),
                                    label=self.label.format(k=k, indirect=k - 1),
                                    image=_bound(self.image, k), per_bounce=False)
                for k in range(2, bounces)]

    def make(self, inputs: LadderInputs) -> Rung:
        """The rung's image (errors not yet measured)."""
        if self.technique is not None:
            render = inputs.renders[self.technique]
            return Rung(self.id, self.label, render.rgb, spec=self,  # type: ignore[attr-defined]
                        time_ms=1000.0 * float(render.time_s))  # type: ignore[attr-defined]
        return Rung(self.id, self.label, self.image(inputs), spec=self)


def _bound(image: Callable[..., np.ndarray], k: int) -> Callable[[LadderInputs], np.ndarray]:
    return lambda inputs: image(inputs, k)


def _paths(inputs: LadderInputs, k: int) -> np.ndarray:
    """emission + bounce.1 + ... + bounce.k (float64, added in that order)."""
    total = np.asarray(inputs.channels["emission"], dtype=np.float64)
    for j in range(1, k + 1):
        total = total + inputs.channels[f"bounce.{j}"]
    return total


def _f64(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


#: The pipeline's rungs: rung (the key of its frame in ``LadderInputs.renders``) ->
#: (label, the raster technique's options). Each is one OpenGL frame, with its time.
RASTER_RUNGS: dict[str, tuple[str, dict[str, object]]] = {
    "raster_flat": ("pipeline: flat shading (one colour per polygon)", {"shading": "flat"}),
    "raster_gouraud": ("pipeline: Gouraud shading (colours per vertex)",
                       {"shading": "gouraud"}),
    "raster_phong": ("pipeline: Phong shading (normals per fragment)", {"shading": "phong"}),
    "raster_shadow_map": ("pipeline: Phong shading + shadow map",
                          {"shading": "phong", "shadows": True}),
}

#: The ladder from the local model up. Adding a rung is one entry (or one :func:`register`).
RUNGS: list[RungSpec] = [
    # The pipeline (docs/design.md 3.7): raster frames, each beside its ray-cast twin.
    *(RungSpec(rung, label, technique=rung, follows="fixed")
      for rung, (label, _) in RASTER_RUNGS.items() if rung != "raster_shadow_map"),
    RungSpec("local", "local (Phong, constant ambient)", lambda r: r.local,
             page={"base": "unshadowed", "add": "ka", "times": "ambient"}),
    RungSpec("raster_shadow_map", RASTER_RUNGS["raster_shadow_map"][0],
             technique="raster_shadow_map", follows="fixed"),
    RungSpec("shadows", "+ shadows", lambda r: _f64(r.shadowed) + r.ambient,
             page={"base": "shadowed", "add": "ka", "times": "ambient"}),
    RungSpec("ambient_occlusion", "+ ambient occlusion", lambda r: r.ambient_occlusion,
             page={"base": "shadowed", "add": "occlusion_weight", "times": "ambient"}),
    RungSpec("best_ambient", "+ best-fit ambient",
             lambda r: _f64(r.shadowed) + _f64(r.ka) * r.fits.constant.Ia,
             page={"base": "shadowed", "add": "ka", "times": "fit"}),
    RungSpec("best_ambient_occlusion", "+ best-fit ambient with occlusion",
             lambda r: _f64(r.shadowed) + _f64(r.ka) * r.ao * r.fits.occlusion.Ia,
             page={"base": "shadowed", "add": "ka_ao", "times": "fit"}),
    RungSpec("whitted", "ray tracing (Whitted)",
             lambda r: _f64(r.channels["emission"]) + r.channels["whitted"], follows="uniform",
             page={"base": "global", "add": "beyond", "times": "-uniform"}),
    RungSpec("bounce_1", "path traced, 1 bounce (direct light)", lambda r: _paths(r, 1),
             page={"base": "direct"}),
    RungSpec("bounce_{k}", "path traced, up to {k} bounces (+{indirect} indirect)", _paths,
             follows="uniform", per_bounce=True,
             page={"base": "global", "add": "beyond", "times": "-uniform"}),
    RungSpec("global", "global (the rendering equation)", lambda r: r.global_,
             page={"base": "global"}),
]


def register(spec: RungSpec, before: str = "global") -> RungSpec:
    """Add a rung to :data:`RUNGS`, just below the rung ``before`` (default: the top).

    Parameters
    ----------
    spec
        The new rung.
    before
        The id of the rung it goes below.

    Returns
    -------
    RungSpec
        ``spec``.

    Raises
    ------
    InvalidValueError
        A rung with its id is registered already, or ``before`` names no rung.
    """
    ids = [s.id for s in RUNGS]
    if spec.id in ids:
        raise InvalidValueError(f"rung {spec.id!r} is registered already; choose another id")
    if before not in ids:
        raise InvalidValueError(f"no rung {before!r} to register {spec.id!r} below; use one "
                                f"of {', '.join(ids)}")
    RUNGS.insert(ids.index(before), spec)
    return spec


def unregister(rung_id: str) -> None:
    """Remove a rung (tests that register one of their own)."""
    RUNGS[:] = [s for s in RUNGS if s.id != rung_id]


def rung_specs(bounces: int, renders: Mapping[str, object] | None = None) -> list[RungSpec]:
    """The concrete rungs from the bottom of the ladder to the top, with ``bounces``
    channels; with ``renders``, only the rungs whose technique was rendered."""
    specs = [c for spec in RUNGS for c in spec.expand(bounces)]
    if renders is None:
        return specs
    return [s for s in specs if s.technique is None or s.technique in renders]


def rung_ids(bounces: int) -> list[str]:
    """The rung ids from the bottom of the ladder to the top, with ``bounces`` channels."""
    return [spec.id for spec in rung_specs(bounces)]


@dataclass
class Rung:
    """One step of the ladder: its id, a label for people, its image and its errors
    (and, for a rung that is a render of its own, that render's time per frame)."""

    id: str
    label: str
    image: np.ndarray
    relmse: float = 0.0
    flip: float = 0.0
    mae: float = 0.0
    missing_fraction: float | None = 0.0
    spec: RungSpec | None = field(default=None, repr=False, compare=False)
    time_ms: float | None = None

    def as_dict(self) -> dict[str, object]:
        row = {"rung": self.id, "label": self.label, "image": f"ladder/{self.id}.exr",
               "relmse": self.relmse, "flip": self.flip, "mae": self.mae,
               "missing_fraction": self.missing_fraction}
        return row if self.time_ms is None else {**row, "time_ms": self.time_ms}


@dataclass
class LadderFits:
    """The two ambient intensities the ladder fits on the shadowed local render."""

    constant: AmbientFit
    occlusion: AmbientFit


def fit_ambients(shadowed: np.ndarray, ka: np.ndarray, ao: np.ndarray,
                 global_: np.ndarray) -> LadderFits:
    """Least-squares ambient for ``shadowed + ka Ia`` and for ``shadowed + ka AO Ia``."""
    zero = np.zeros_like(shadowed)
    return LadderFits(constant=best_ambient(shadowed, zero, ka, global_),
                      occlusion=best_ambient(shadowed, zero, ka * ao, global_))


def rungs(*, renders: Mapping[str, object] | None = None, **inputs: object) -> list[Rung]:
    """The rung images, from the local model to the global render (errors not yet set):
    every rung of :data:`RUNGS` made from ``inputs`` (the fields of
    :class:`LadderInputs`)."""
    made = LadderInputs(renders=dict(renders or {}), **inputs)  # type: ignore[arg-type]
    return [spec.make(made) for spec in rung_specs(made.bounces, made.renders)]


def measure(ladder: list[Rung], global_: np.ndarray,
            known_flip: dict[str, float] | None = None,
            flip_reference: FlipReference | None = None) -> list[Rung]:
    """Each rung's relMSE, HDR-FLIP and MAE against the global render and the luminance
    it still misses (the global rung is the global image: all exactly 0).

    HDR-FLIP is the costly one: every rung is scored against one preprocessed global
    image, ``flip_reference`` (a :class:`~phongkit.flip.FlipReference` of ``global_`` at
    the default exposures, e.g. the comparison's :attr:`~phongkit.metrics.ImagePair.
    flip_reference`; made here when not given and needed). ``known_flip`` gives the
    values already computed by rung id, and a rung whose image equals the one before it
    (Whitted ray tracing of a scene without delta surfaces is its direct light) takes
    that rung's value."""
    fractions = Fractions(global_)
    flips = dict(known_flip or {})
    previous: Rung | None = None
    for rung in ladder:
        if rung.image is global_:  # the top rung: the global image itself
            rung.missing_fraction = 0.0 if fractions.defined else None
            continue
        rung.relmse = metrics.relmse(rung.image, global_)
        if rung.id not in flips and previous is not None and np.array_equal(rung.image,
                                                                           previous.image):
            flips[rung.id] = previous.flip
        if rung.id not in flips:
            if flip_reference is None:
                flip_reference = FlipReference.of(global_, metrics.DEFAULT_FLIP_EXPOSURE)
            flips[rung.id] = metrics.flip(rung.image, global_, reference=flip_reference)[0]
        rung.flip = flips[rung.id]
        previous = rung
        rung.mae = metrics.mae(rung.image, global_)
        lacking = fractions.of(np.asarray(global_, dtype=np.float64) - rung.image)
        rung.missing_fraction = lacking
    return ladder
