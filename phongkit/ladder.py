"""The ladder: how far each classic fix closes the gap to the rendering equation.

Numpy only: every rung is made from renders a comparison already has (DESIGN.md 3.6), and
each is measured against the global render. From the local model up:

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

from dataclasses import dataclass

import numpy as np

from . import metrics
from .decompose import AmbientFit, Fractions, best_ambient
from .flip import FlipReference


def rung_ids(bounces: int) -> list[str]:
    """The rung ids from the bottom of the ladder to the top, with ``bounces`` channels."""
    return (["local", "shadows", "ambient_occlusion", "best_ambient", "best_ambient_occlusion",
             "whitted"] + [f"bounce_{k}" for k in range(1, bounces)] + ["global"])


@dataclass
class Rung:
    """One step of the ladder: its id, a label for people, its image and its errors."""

    id: str
    label: str
    image: np.ndarray
    relmse: float = 0.0
    flip: float = 0.0
    mae: float = 0.0
    missing_fraction: float | None = 0.0

    def as_dict(self) -> dict[str, object]:
        return {"rung": self.id, "label": self.label, "image": f"ladder/{self.id}.exr",
                "relmse": self.relmse, "flip": self.flip, "mae": self.mae,
                "missing_fraction": self.missing_fraction}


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


def rungs(*, local: np.ndarray, ambient: np.ndarray, ka: np.ndarray, shadowed: np.ndarray,
          ambient_occlusion: np.ndarray, ao: np.ndarray, global_: np.ndarray,
          channels: dict[str, np.ndarray], bounces: int, fits: LadderFits) -> list[Rung]:
    """The rung images, from the local model to the global render (errors not yet set)."""
    shadowed64 = np.asarray(shadowed, dtype=np.float64)
    ka64 = np.asarray(ka, dtype=np.float64)
    emission = np.asarray(channels["emission"], dtype=np.float64)
    ladder = [
        Rung("local", "local (Phong, constant ambient)", local),
        Rung("shadows", "+ shadows", shadowed64 + ambient),
        Rung("ambient_occlusion", "+ ambient occlusion", ambient_occlusion),
        Rung("best_ambient", "+ best-fit ambient", shadowed64 + ka64 * fits.constant.Ia),
        Rung("best_ambient_occlusion", "+ best-fit ambient with occlusion",
             shadowed64 + ka64 * ao * fits.occlusion.Ia),
        Rung("whitted", "ray tracing (Whitted)", emission + channels["whitted"]),
    ]
    paths = emission.copy()
    for k in range(1, bounces):
        paths = paths + channels[f"bounce.{k}"]
        label = ("path traced, 1 bounce (direct light)" if k == 1 else
                 f"path traced, up to {k} bounces (+{k - 1} indirect)")
        ladder.append(Rung(f"bounce_{k}", label, paths.copy()))
    ladder.append(Rung("global", "global (the rendering equation)", global_))
    return ladder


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
        if rung.id == "global":
            rung.missing_fraction = 0.0 if fractions.defined else None
            continue
        rung.relmse = metrics.relmse(rung.image, global_)
        if rung.id not in flips and previous is not None and np.array_equal(rung.image,
                                                                           previous.image):
            flips[rung.id] = previous.flip
        if rung.id not in flips:
            if flip_reference is None:
                flip_reference = FlipReference(global_, metrics.DEFAULT_FLIP_EXPOSURE)
            flips[rung.id] = metrics.flip(rung.image, global_, reference=flip_reference)[0]
        rung.flip = flips[rung.id]
        previous = rung
        rung.mae = metrics.mae(rung.image, global_)
        lacking = fractions.of(np.asarray(global_, dtype=np.float64) - rung.image)
        rung.missing_fraction = lacking
    return ladder
