"""The live report: the comparison as layers that are linear in the lights and the ambient.

Numpy only (the report never renders). Every image of a comparison is a linear
combination of layers that the renders already wrote (docs/design.md 3.3, 3.5), with the
scale ``s_k`` of each light ``k`` and the ambient intensity ``Ia`` (RGB) as coefficients:

    global(s)      = emission_g + sum_k s_k (light.k.direct + light.k.indirect)
    direct(s)      = emission_g + sum_k s_k light.k.direct
    local(s, Ia)   = emission_l + ka Ia + sum_k s_k local_k
    shadowed(s)    = emission_l +         sum_k s_k shadowed_k

with ``local_k`` = (diffuse + specular).k of ``local`` and ``shadowed_k`` the same of
``local_shadowed``. With the page's shadows switch on, the local model is
``shadowed(s) + ka Ia``. The terms and numbers of docs/design.md 3.3 and the ladder of 3.6
follow from these images. The ambient-occlusion rung weighs Ia by the local_ao render's
own per-pixel mean of ka AO (its ``ambient`` AOV / Ia); the best fit with occlusion by
ka AO of the means, as :mod:`phongkit.ladder` does. Path-traced channels without a
per-light split (whitted, bounce.2 ..., the lobes) follow only when every light has the
same scale ``u`` (they scale by ``u``; always for a scene with one light); otherwise the
page shows them at the rendered settings. Which rungs are which, and how the page
recomposes each, is the rung table's (:data:`phongkit.ladder.RUNGS`): the page reads it
from its embedded metadata. Emitters seen directly keep their rendered
radiance.

:class:`LiveModel` evaluates this model with numpy (:meth:`LiveModel.evaluate`): it is
the reference the page's script (``live.js``) is tested against. :func:`pack` embeds the
layers in the page as half floats (byte planes, gzip, base64) and :func:`panel` is the
context of the ``_live.html`` template.
"""

from __future__ import annotations

import base64
import gzip
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from markupsafe import Markup

from .. import metrics as mx
from ..decompose import LOBES, Fractions, best_ambient, decompose, fractions, path_fractions
from ..ladder import LadderInputs, RungSpec, fit_ambients, rung_specs, rungs
from . import images as im

if TYPE_CHECKING:  # the report only reads finished comparisons
    from ..comparison import Comparison

__all__ = ["LIVE_METRICS", "LiveModel", "LiveSettings", "LiveState", "pack", "panel"]

HERE = Path(__file__).resolve().parent
SCRIPT = HERE / "live.js"
STYLE = HERE / "live.css"

#: The live numbers of the page (``data-metric`` in its live panel), docs/design.md 4.1.
LIVE_METRICS = ("relmse", "mae", "indirect_fraction", "shadow_leak_fraction",
                "ambient_fraction")
#: The light sliders run from 0 to this scale of the rendered intensity.
MAX_LIGHT_SCALE = 4.0
#: Exposure slider range, in stops around the page's exposure.
EXPOSURE_STOPS = 5.0
#: gzip level of the embedded layers (Cornell box, 256x256, 3.7 MB of half floats:
#: level 3 takes 63 ms for 1.64 MB, level 6 148 ms for 1.61 MB, level 9 is 0.7 % smaller
#: than 6 at three times its time).
GZIP_LEVEL = 3


# ======================================================================
#  The model
# ======================================================================

@dataclass(frozen=True)
class LiveSettings:
    """What the page's controls set: light scales (missing keys: 1), the ambient
    intensity Ia (None: the rendered one) and the shadows switch."""

    light_scales: Mapping[str, float] = field(default_factory=dict)
    ambient: tuple[float, float, float] | None = None
    shadows: bool = False

    def scale(self, key: str) -> float:
        return float(self.light_scales.get(key, 1.0))


@dataclass
class LiveState:
    """The model evaluated at one setting: what the page shows, computed with numpy."""

    settings: LiveSettings
    images: dict[str, np.ndarray]
    metrics: dict[str, float | None]
    best_ambient: list[float]
    ladder: list[dict]
    per_light: dict[str, dict[str, float | None]]
    paths: dict[str, object]
    uniform_scale: float | None


@dataclass
class LiveModel:
    """A comparison's layers (float32 HxWx3), linear in the light scales and the ambient."""

    keys: list[str]
    ka: np.ndarray
    local_emission: np.ndarray
    global_emission: np.ndarray
    local: dict[str, np.ndarray]       # (diffuse + specular).KEY of local
    shadowed: dict[str, np.ndarray]    # (diffuse + specular).KEY of local_shadowed
    direct: dict[str, np.ndarray]      # light.KEY.direct of global
    indirect: dict[str, np.ndarray]    # light.KEY.indirect of global
    ao: np.ndarray                     # ambient occlusion of local_ao (equal channels)
    occlusion_weight: np.ndarray       # the weight of Ia in the local_ao render
    paths: dict[str, np.ndarray]       # whitted, bounce.k, direct.LOBE, indirect.LOBE
    bounces: int
    rendered_ambient: list[float]
    form: str = "physical"

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_comparison(cls, comparison: Comparison) -> LiveModel:
        """The layers of a finished comparison (the arrays it holds)."""
        images, m = comparison.images, comparison.metrics
        return cls.from_layers(images["local"].aovs, images["local_shadowed"].aovs,
                               images["local_ao"].aovs, images["global"].aovs,
                               keys=m["light_keys"], bounces=m["bounces"],
                               form=m.get("form", "physical"))

    @classmethod
    def from_folder(cls, folder: str | Path) -> LiveModel:
        """The layers from a saved comparison: its EXRs and metrics.json."""
        from ..exr import read_exr

        folder = Path(folder)
        m = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
        aovs = {name: read_exr(folder / f"{name}.exr").aovs
                for name in ("local", "local_shadowed", "local_ao", "global")}
        return cls.from_layers(aovs["local"], aovs["local_shadowed"], aovs["local_ao"],
                               aovs["global"], keys=m["light_keys"], bounces=m["bounces"],
                               form=m.get("form", "physical"))

    @classmethod
    def from_layers(cls, local: Mapping[str, np.ndarray], shadowed: Mapping[str, np.ndarray],
                    occluded: Mapping[str, np.ndarray], global_: Mapping[str, np.ndarray], *,
                    keys: list[str], bounces: int, form: str = "physical") -> LiveModel:
        """From the AOVs of local, local_shadowed, local_ao and global (``light_aovs``
        on for both local renders)."""
        def lights(aovs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
            return {k: (aovs[f"diffuse.{k}"] + aovs[f"specular.{k}"]).astype(np.float32)
                    for k in keys}

        ambient = rendered_ambient(local["ambient"], local["ka"])
        path_names = (["whitted"] + [f"bounce.{k}" for k in range(1, bounces + 1)]
                      + [f"{kind}.{lobe}" for kind in ("direct", "indirect") for lobe in LOBES])
        return cls(
            keys=list(keys), ka=local["ka"], local_emission=local["emission"],
            global_emission=global_["emission"], local=lights(local), shadowed=lights(shadowed),
            direct={k: global_[f"light.{k}.direct"] for k in keys},
            indirect={k: global_[f"light.{k}.indirect"] for k in keys},
            ao=occluded["ao"], paths={name: global_[name] for name in path_names},
            occlusion_weight=occlusion_weight(occluded["ambient"], local["ka"], occluded["ao"],
                                              ambient),
            bounces=bounces, rendered_ambient=ambient, form=form)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.ka.shape

    # ---------------------------------------------------------------- evaluation

    def evaluate(self, settings: LiveSettings | None = None) -> LiveState:
        """Every live image and number at ``settings``, in float64 (the page's reference)."""
        settings = settings or LiveSettings()
        if settings.ambient is None:
            settings = replace(settings, ambient=tuple(self.rendered_ambient))
        scales = {k: settings.scale(k) for k in self.keys}
        ka = self.ka.astype(np.float64)
        ambient = ka * np.asarray(settings.ambient, dtype=np.float64)
        unshadowed = self._combine(self.local, scales)
        shadowed = self.local_emission + self._combine(self.shadowed, scales)
        direct_light = self._combine(self.direct, scales)
        indirect = self._combine(self.indirect, scales)
        global_ = self.global_emission + direct_light + indirect
        direct = self.global_emission + direct_light
        local = ambient + (shadowed if settings.shadows else self.local_emission + unshadowed)
        terms = decompose(local, ambient, shadowed, direct, global_, interreflection=indirect)
        if settings.shadows:  # the model traces shadow rays: it leaks nothing (not rounding)
            terms.shadow = np.zeros_like(terms.shadow)
        numbers = {"relmse": mx.relmse(local, global_), "mae": mx.mae(local, global_),
                   **fractions(terms, local, global_)}
        uniform = _uniform_scale(scales)
        total = Fractions(global_)
        per_light = {k: {"direct": total.of(scales[k] * self.direct[k]),
                         "indirect": total.of(scales[k] * self.indirect[k]),
                         "shadow_leak": 0.0 if settings.shadows else total.of(
                             scales[k] * (self.local[k] - self.shadowed[k].astype(np.float64)))}
                    for k in self.keys}
        return LiveState(
            settings=settings,
            images={"local": local, "global": global_, **terms.as_dict()},
            metrics=numbers,
            best_ambient=best_ambient(local, ambient, ka, global_).Ia,
            ladder=self._ladder(local=self.local_emission + ambient + unshadowed,
                                ambient=ambient, Ia=settings.ambient, shadowed=shadowed,
                                direct_light=direct_light,
                                global_=global_, uniform=uniform),
            per_light=per_light, paths=self._path_fractions(global_, direct_light, uniform),
            uniform_scale=uniform)

    def _combine(self, layers: dict[str, np.ndarray], scales: dict[str, float]) -> np.ndarray:
        total = np.zeros(self.shape)
        for key in self.keys:
            total += scales[key] * layers[key].astype(np.float64)
        return total

    def _channels(self, direct_light: np.ndarray, uniform: float | None) -> dict:
        """The path channels at the current lights: bounce.1 (= sum_k s_k light.k.direct)
        always, the others scaled by the common light scale (by 1 when there is none:
        placeholders that the caller marks as not following)."""
        u = 1.0 if uniform is None else uniform
        channels = {name: u * layer.astype(np.float64) for name, layer in self.paths.items()}
        channels["bounce.1"] = direct_light
        channels["emission"] = self.global_emission.astype(np.float64)
        return channels

    def _ladder(self, *, local: np.ndarray, ambient: np.ndarray, Ia: tuple[float, ...],
                shadowed: np.ndarray, direct_light: np.ndarray, global_: np.ndarray,
                uniform: float | None) -> list[dict]:
        ka = self.ka.astype(np.float64)
        ao = self.ao.astype(np.float64)
        ladder = rungs(
            local=local, ambient=ambient, ka=ka, shadowed=shadowed,
            ambient_occlusion=shadowed + self.occlusion_weight * np.asarray(Ia), ao=ao,
            global_=global_, channels=self._channels(direct_light, uniform),
            bounces=self.bounces, fits=fit_ambients(shadowed, ka, ao, global_))
        total = Fractions(global_)
        rows = []
        for rung in ladder:  # the errors of phongkit.ladder.measure but HDR-FLIP (the
            # page cannot afford it, so neither does its reference)
            row = {"id": rung.id, "label": rung.label, "relmse": None, "mae": None,
                   "missing_fraction": None, "lights": rung.spec.follows,
                   "page": rung.spec.page, "follows": follows(rung.spec, uniform)}
            if row["follows"]:
                row.update(relmse=mx.relmse(rung.image, global_), mae=mx.mae(rung.image, global_),
                           missing_fraction=total.of(global_ - rung.image))
            rows.append(row)
        return rows

    def _path_fractions(self, global_: np.ndarray, direct_light: np.ndarray,
                        uniform: float | None) -> dict[str, object]:
        """Per bounce and per lobe: bounce 1 and the emission always follow, the rest only
        with a common light scale (None otherwise)."""
        channels = self._channels(direct_light, uniform)
        result = path_fractions(channels, global_, self.bounces)
        if uniform is None:
            result["per_bounce"] = result["per_bounce"][:1] + [None] * (self.bounces - 1)
            result["per_lobe"] = None
            result["whitted_fraction"] = None
        return result


def rendered_ambient(ambient: np.ndarray, ka: np.ndarray) -> list[float]:
    """The Ia of a render, from its ``ambient`` (= ka Ia) and ``ka`` AOVs, per channel."""
    ka = np.asarray(ka, dtype=np.float64)
    numerator = (np.asarray(ambient, dtype=np.float64) * ka).sum(axis=(0, 1))
    denominator = (ka * ka).sum(axis=(0, 1))
    return [float(n / d) if d > 0 else 0.0 for n, d in zip(numerator, denominator)]


def occlusion_weight(occluded_ambient: np.ndarray, ka: np.ndarray, ao: np.ndarray,
                     Ia: list[float]) -> np.ndarray:
    """The weight of Ia in the ambient-occlusion rung, per pixel and channel: the mean of
    ka AO over the pixel's samples, which the local_ao render's ambient AOV holds times Ia
    (where a pixel covers several surfaces it is not mean(ka) mean(AO)); for a channel it
    rendered without ambient, mean(ka) mean(AO)."""
    weight = np.asarray(ka, dtype=np.float64) * ao
    for c, intensity in enumerate(Ia):
        if intensity > 0:
            weight[..., c] = occluded_ambient[..., c] / intensity
    return weight.astype(np.float32)


def follows(spec: RungSpec, uniform: float | None) -> bool:
    """Whether a rung follows the current lights: per-light rungs always, those made of
    path channels without a per-light split (whitted, bounce_k for k >= 2) only when
    every light has one scale, rungs that are renders of their own never."""
    return spec.follows == "each" or (spec.follows == "uniform" and uniform is not None)


def _uniform_scale(scales: dict[str, float]) -> float | None:
    """The common scale of every light, or None when they differ (1 without lights)."""
    values = set(scales.values())
    if len(values) > 1:
        return None
    return values.pop() if values else 1.0


# ======================================================================
#  The page's data
# ======================================================================

@dataclass
class Packed:
    """The layers as the page embeds them: ``meta`` (JSON) and ``data`` (base64)."""

    meta: dict
    data: str

    @property
    def size(self) -> int:
        return len(self.data)


def page_layers(model: LiveModel) -> list[tuple[str, np.ndarray]]:
    """The layers the page needs, in its names.

    Per light, the terms it makes: direct and indirect, the model's residual
    (local_shadowed - direct) and the shadow leak (local - local_shadowed). For the
    ladder's path rungs, what each leaves out of the global image (``beyond.whitted``:
    every path but Whitted's; ``beyond.bounce_k``: bounces k + 1 and up); bounce_1 is
    emission + the lights' direct layers. Every difference the page measures is then a
    layer of its own or a sum of them, never the difference of two half-float images,
    which would cancel down to their rounding (11 bits).
    """
    layers = [("ka", model.ka), ("local.emission", model.local_emission),
              ("global.emission", model.global_emission), ("ao", model.ao[..., :1]),
              ("occlusion_weight", model.occlusion_weight)]
    for key in model.keys:
        direct, shadowed = model.direct[key], model.shadowed[key].astype(np.float64)
        layers += [(f"direct.{key}", direct), (f"indirect.{key}", model.indirect[key]),
                   (f"model.{key}", shadowed - direct),
                   (f"leak.{key}", model.local[key] - shadowed)]
    # global - rung at the rendered lights, for the rungs the page recomposes so
    # (rungs of path channels: global = emission + the bounce channels)
    channels = {**model.paths, "emission": model.global_emission}
    global_ = sum((model.paths[f"bounce.{k}"].astype(np.float64)
                   for k in range(1, model.bounces + 1)), model.global_emission.astype(np.float64))
    inputs = LadderInputs(channels=channels, bounces=model.bounces)
    layers += [(f"beyond.{spec.id}", global_ - spec.make(inputs).image)
               for spec in rung_specs(model.bounces)
               if spec.page and spec.page.get("add") == "beyond"]
    return layers


def pack(model: LiveModel) -> Packed:
    """Half floats, each layer as its low-byte plane then its high-byte plane (17 % smaller
    gzipped than interleaved bytes, Cornell box 256x256), all layers gzipped together,
    base64. All-zero layers travel as a flag."""
    height, width = model.shape[:2]
    entries, chunks, offset = [], [], 0
    for name, values in page_layers(model):
        half = np.ascontiguousarray(values, dtype=np.float16)
        channels = half.shape[2] if half.ndim == 3 else 1
        entry = {"name": name, "channels": channels, "zero": not half.any()}
        if not entry["zero"]:
            planes = half.view(np.uint8).reshape(-1, 2).T  # little endian: [low, high]
            chunks.append(planes.tobytes())
            entry["offset"] = offset
            offset += planes.size
        entries.append(entry)
    data = base64.b64encode(gzip.compress(b"".join(chunks), compresslevel=GZIP_LEVEL,
                                          mtime=0)).decode("ascii")
    meta = {"width": width, "height": height, "layers": entries,
            "encoding": "IEEE half floats; per layer all low bytes, then all high bytes; "
                        "gzip; base64"}
    return Packed(meta=meta, data=data)


def panel(comparison: Comparison, exposure: im.Exposure) -> dict | None:
    """The context of ``_live.html``: the controls, the numbers at the rendered settings
    (the page's static values until its script runs), the embedded data and the script.
    None for a comparison without the per-light layers."""
    if not has_live_layers(comparison):
        return None
    model = LiveModel.from_comparison(comparison)
    m = comparison.metrics
    state = model.evaluate()
    packed = pack(model)
    rendered_ladder = {row["rung"]: row for row in m.get("ladder", [])}
    meta = {
        **packed.meta,
        "keys": model.keys, "form": model.form, "bounces": model.bounces,
        "lobes": list(LOBES),
        "renderedAmbient": model.rendered_ambient,
        "exposureScale": exposure.scale,
        "relmseEps": mx.RELMSE_EPS,
        "luminance": [float(w) for w in mx.LUMINANCE_WEIGHTS],
        "percentile": im.SIGNED_PERCENTILE,
        "colourMaps": {name: colour_map(name) for name in (im.MAGNITUDE_CMAP,
                                                           im.DIVERGING_CMAP)},
        "magnitudeMap": im.MAGNITUDE_CMAP, "divergingMap": im.DIVERGING_CMAP,
        # luminance sums of the path channels at the rendered lights (per lobe, per bounce)
        "pathLuminance": {name: float(mx.luminance(layer).sum())
                          for name, layer in model.paths.items()},
        "ladder": [{"id": row["id"], "label": row["label"], "lights": row["lights"],
                    "page": row["page"],
                    "rendered": {key: rendered_ladder.get(row["id"], row)[key]
                                 for key in ("relmse", "mae", "missing_fraction")}}
                   for row in state.ladder],
        "rendered": {"perBounce": m["decomposition"]["per_bounce"],
                     "perLobe": m["decomposition"]["per_lobe"],
                     "whittedFraction": m["decomposition"]["whitted_fraction"]},
    }
    return {
        "lights": model.keys, "state": state, "form": model.form,
        "max_light_scale": MAX_LIGHT_SCALE, "exposure_stops": EXPOSURE_STOPS,
        "ambient_max": ambient_slider_max(model.rendered_ambient, m.get("best_ambient")),
        "size": packed.size,
        "meta": Markup(_script_json(meta)), "data": packed.data,
        "script": Markup(SCRIPT.read_text(encoding="utf-8")),
        "style": Markup(STYLE.read_text(encoding="utf-8")),
        "lobes": list(LOBES),
    }


def has_live_layers(comparison: Comparison) -> bool:
    """Whether the comparison has what the live panel needs: the ambient-occlusion render
    and per-light AOVs in both local renders and the global one."""
    images, keys = comparison.images, comparison.metrics.get("light_keys", [])
    if not keys or "local_ao" not in images:
        return False
    per_light = {"local": ["diffuse.{}", "specular.{}"],
                 "local_shadowed": ["diffuse.{}", "specular.{}"],
                 "global": ["light.{}.direct", "light.{}.indirect"]}
    return all(pattern.format(key) in images[name].aovs
               for name, patterns in per_light.items() for pattern in patterns for key in keys)


def ambient_slider_max(rendered: list[float], best: list[float] | None) -> float:
    """A round upper end for the ambient sliders: twice the larger of the rendered and
    the best-fit ambient (the page raises it when a fit lands beyond it)."""
    largest = max(list(rendered) + list(best or []) + [0.05])
    step = 10 ** math.floor(math.log10(2 * largest))
    return math.ceil(2 * largest / step) * step


def colour_map(name: str, entries: int = 256) -> str:
    """A matplotlib colour map as ``entries`` hex triplets (matplotlib's own lookup of
    t in [0, 1] picks entry floor(t * 256), clipped)."""
    import matplotlib

    rgba = matplotlib.colormaps[name].resampled(entries)(np.arange(entries))
    return "".join(f"{r:02x}{g:02x}{b:02x}"
                   for r, g, b in np.round(rgba[:, :3] * 255).astype(int))


def _script_json(value: object) -> str:
    """JSON that is safe inside <script>: no "<" at all, so neither "</script" (closes the
    element) nor "<!--" (puts the HTML parser into its double-escaped state, which
    swallows the rest of the data) can occur; JSON.parse reads \\u003c back as "<"."""
    return json.dumps(value, allow_nan=False).replace("<", "\\u003c")
