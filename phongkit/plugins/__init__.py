"""phongkit's Mitsuba plugins: the ``phong`` BSDF, the ``local_phong`` and ``light_paths``
integrators, and ``rgb_moments`` (a nested integrator's per-channel second moments).

They know nothing of the comparison built on them. Their classes derive from
the *active* variant's ``mi.BSDF`` / ``mi.SamplingIntegrator``, so the modules
are (re)imported for each variant by :func:`register_all`, which
``phongkit.init`` calls after every variant switch.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import sys
from collections.abc import Iterator

#: The local_phong integrator's Phong-term AOVs (group ``terms``), each an RGB triple:
#: they sum to the image.
AOV_TERMS = ("ambient", "diffuse", "specular", "emission")
FORMS = ("physical", "classic", "flat")
AREA_LIGHT_MODES = ("sample", "point")
#: The phong BSDF's specular lobes (its ``lobe`` parameter); not the light-path lobe kinds
#: of :data:`phongkit.decompose.LOBES`.
SPECULAR_LOBES = ("phong", "blinn")

def blinn_lobe_max_albedo(alpha: float) -> float:
    """Largest directional albedo of the Blinn lobe ``(alpha+8)/(8 pi) (n.h)^alpha``.

    The (alpha+8)/(8 pi) factor only approximates the true normalisation, so
    the lobe reflects slightly more than it receives near normal incidence
    (up to ~7.5 % at alpha ~ 10). The maximum is at normal incidence, where
    v = n, n.h = cos(theta/2) and, with u = cos(theta/2),

        A = (alpha+8) * [2 u^(alpha+4)/(alpha+4) - u^(alpha+2)/(alpha+2)]  for u in [1/sqrt 2, 1]
    """

    def antiderivative(u: float) -> float:
        return 2 * u ** (alpha + 4) / (alpha + 4) - u ** (alpha + 2) / (alpha + 2)

    return (alpha + 8) * (antiderivative(1.0) - antiderivative(math.sqrt(0.5)))


def rgb_values(value: object) -> list[float]:
    """Three Python floats from a colour of any variant (scalar, or the first SIMD lane)."""
    import numpy as np

    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        return [float(array)] * 3
    array = array.reshape(array.shape[0], -1)[:, 0]
    return [float(v) for v in (array if array.size == 3 else np.repeat(array[:1], 3))]


def parse_groups(text: object, groups: tuple[str, ...], what: str) -> set[str]:
    """A comma-separated list of output groups (``all`` and ``none`` allowed) -> a set."""
    words = {w.strip() for w in str(text).replace(" ", ",").split(",") if w.strip()}
    if words == {"all"}:
        return set(groups)
    if words in (set(), {"none"}):
        return set()
    unknown = words - set(groups)
    if unknown:
        raise ValueError(f"{what}: unknown groups {sorted(unknown)}; use "
                         f"{', '.join(groups)}, all or none")
    return words


#: The key of the lights past ``light_groups``: they share one group of channels.
OTHER_KEY = "other"
#: Characters an emitter id cannot keep in a key: a dot splits a channel name into
#: layers, and ``%`` starts an escape.
KEY_ESCAPED = ".%"


def light_key(emitter_id: str, index: int) -> str:
    """The channel key of the emitter with id ``emitter_id`` at ``index`` in
    ``scene.emitters()``.

    * an emitter without an id: its index (``"3"``);
    * an id without ``.`` or ``%`` that is neither ``other`` nor a number: the id itself;
    * any other id: ``.`` becomes ``%2E`` and ``%`` becomes ``%25``; if the result is still
      ``other`` or a number, its first character is escaped too (``%6Fther``, ``%37``).

    Exact ids keep their key; every escaped key contains ``%``, which no exact id does,
    and undoing the escapes gives the id back, so no two emitters share a key.
    """
    if not emitter_id:
        return str(index)
    key = "".join(f"%{ord(c):02X}" if c in KEY_ESCAPED else c for c in emitter_id)
    if key == OTHER_KEY or key.isdigit():
        key = f"%{ord(key[0]):02X}{key[1:]}"
    return key


def light_keys(emitters: list) -> list[str]:
    """The channel key of each emitter (:func:`light_key`): its id where the id can be one."""
    return [light_key(emitter.id(), index) for index, emitter in enumerate(emitters)]


def light_group_keys(emitters: list, light_groups: int) -> list[str]:
    """The keys of the light groups: the first ``light_groups`` emitters, then
    :data:`OTHER_KEY` for the rest, if any."""
    keys = light_keys(emitters)
    return keys[:light_groups] + ([OTHER_KEY] if len(keys) > light_groups else [])


def resolve_light_names(names: list[str], emitters: list, what: str) -> dict[str, int]:
    """Light names (keys, or ids with an id of their own) -> index in ``emitters``.

    A name is an emitter's key first (what phongkit writes), else an emitter's id (what a
    scene may write: ``Is_a.b`` for the light ``a.b``, whose key is ``a%2Eb``). A name of
    no emitter is an error naming the ones there are.
    """
    keys = light_keys(emitters)
    by_name = {emitter.id(): i for i, emitter in enumerate(emitters) if emitter.id()}
    by_name.update({key: i for i, key in enumerate(keys)})
    unknown = [name for name in names if name not in by_name]
    if unknown:
        named = ", ".join(repr(e.id()) for e in emitters if e.id()) or "none"
        raise ValueError(f"{what} {', '.join(repr(n) for n in unknown)} names no emitter of "
                         f"the scene; its emitter ids: {named}")
    return {name: by_name[name] for name in names}


def padded_aov_names(rgb_names: list[str], film_channels: int) -> list[str]:
    """``name.R``, ``name.G``, ``name.B`` for each name, then zero ``pad.N`` channels, so that
    the film's total channel count is a power of two exactly when its own
    ``film_channels`` (R, G, B, [A,] weight) are.

    Mitsuba's film adds up the samples of a pixel in one order when its channel count is
    a power of two (a packet scatter) and in another otherwise (measured, Mitsuba 3.9.1):
    an image rendered with AOVs is bitwise the one rendered without them only when both
    counts are on the same side (rgb films have 4 channels, rgba films 5).
    """
    names = [f"{name}.{c}" for name in rgb_names for c in "RGB"]
    if not names:
        return names
    total = film_channels + len(names)
    if _is_power_of_two(film_channels):
        padding = (1 << (total - 1).bit_length()) - total
    else:
        padding = 1 if _is_power_of_two(total) else 0
    return names + [f"pad.{i}" for i in range(padding)]


def _is_power_of_two(n: int) -> bool:
    return n > 0 and n & (n - 1) == 0


#: Most memory the expanded scatter of a film with AOVs may take (all threads' copies).
EXPAND_BUDGET_BYTES = 2 << 30


@contextlib.contextmanager
def film_scatter_as_without_aovs(film: object, n_aov_channels: int) -> Iterator[None]:
    """Let the film add up samples the way it would without the AOVs.

    Dr.Jit's LLVM backend adds samples into an image block of at most
    ``dr.expand_threshold()`` entries (1M) through per-thread copies, in sample order,
    and into larger ones with atomics, in another order. A film with AOVs is larger than
    the same film without, so a 256x256 render with AOVs would round its image
    differently from Mitsuba's ``path`` (measured: up to 2e-6). Within this block the
    threshold is raised to the film's size when the film alone is under it, unless the
    copies would take more than EXPAND_BUDGET_BYTES (then the image may differ from a
    render without AOVs by float rounding).
    """
    import drjit as dr

    width, height = (int(v) for v in film.crop_size())
    film_channels = film.base_channels_count() + 1
    alone = width * height * film_channels
    ours = alone + width * height * n_aov_channels
    default = dr.expand_threshold()
    raise_to = (alone <= default < ours
                and ours * 4 * dr.thread_count() <= EXPAND_BUDGET_BYTES)
    if raise_to:
        dr.set_expand_threshold(ours)
    try:
        yield
    finally:
        if raise_to:
            dr.set_expand_threshold(default)


_MODULES = ("phong_bsdf", "local_phong", "light_paths", "rgb_moments")  # dependency order


def register_all() -> None:
    """(Re)define the plugin classes for the active variant and register them."""
    for name in _MODULES:
        qualified = f"{__name__}.{name}"
        module = sys.modules.get(qualified)
        module = importlib.reload(module) if module else importlib.import_module(qualified)
        module.register()
