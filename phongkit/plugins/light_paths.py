"""The ``light_paths`` integrator: Mitsuba's path tracer, split by light path in one pass."""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import OTHER_KEY, film_scatter_as_without_aovs, light_keys, padded_aov_names, parse_groups

#: The channel groups, in the order their AOVs are written (docs/design.md 3.5).
GROUPS = ("emission", "lobes", "bounces", "lights", "whitted", "moments")
LOBES = ("diffuse", "glossy", "transmission")
#: ``max_depth = -1`` is "no limit": path.cpp stores it as the largest uint32.
UNLIMITED = 2**32 - 1


class LightPathsIntegrator(mi.SamplingIntegrator):
    r"""
    .. _integrator-light_paths:

    Light paths (:monosp:`light_paths`)
    -----------------------------------

    .. pluginparameters::

     * - max_depth
       - |int|
       - Longest path, as in ``path``: 1 shows emitters only, 2 direct light, -1 no
         limit. (Default: -1)
     * - rr_depth
       - |int|
       - Depth from which Russian roulette may end a path, as in ``path``. (Default: 5)
     * - hide_emitters
       - |bool|
       - Hide directly visible emitters, as in ``path``. (Default: |false|)
     * - bounces
       - |int|
       - Number of bounce channels: ``bounce.1`` ... ``bounce.N-1`` hold the paths with
         exactly that many scattering vertices, ``bounce.N`` all longer ones. (Default: 4)
     * - light_groups
       - |int|
       - Emitters with a channel pair of their own; the rest share ``light.other``.
         (Default: 8)
     * - channels
       - |string|
       - Comma-separated channel groups to write: ``emission``, ``lobes``,
         ``bounces``, ``lights``, ``whitted``, ``moments``; ``all`` or ``none``.
         (Default: ``all``)

    The image is Mitsuba's ``path`` (3.9.1, ``src/integrators/path.cpp``) operation for
    operation: the same sampler calls in the same order, the same fused multiply-adds
    and MIS weights, so it is **bitwise identical** to ``path`` at the same seed and spp
    (box filter). Beside it, in the same pass, AOVs split that radiance by light path.
    A path E X1 ... Xk L has k scattering vertices; each contribution (an emitter hit
    after k vertices, or an emitter sample at the k-th vertex) is added to:

    ===============================  ========================================================
    channel                          paths
    ===============================  ========================================================
    ``emission``                     k = 0: emitters seen directly
    ``direct.{diffuse,glossy,        k = 1, split by the lobes of the first vertex's BSDF
    transmission}``                  (Cycles' convention: the ratio of each lobe's f_r to
                                     the whole at the direction taken; a delta sample goes
                                     to glossy, a transmitted or null one to transmission)
    ``indirect.{...}``               k >= 2, split the same way at the first vertex
    ``bounce.1`` ... ``bounce.N``    by k; the last holds every k >= N
    ``light.KEY.direct/indirect``    k = 1 / k >= 2 by the emitter that ends the path (KEY:
                                     the emitter's id, escaped where it cannot be one,
                                     else its index: ``light_key``; ``light.other.*``
                                     past ``light_groups``)
    ``whitted``                      k >= 1 paths whose vertices before the last are all
                                     delta (mirror, glass): what Whitted ray tracing renders
    ``m2.image``, ``m2.direct``,     per-sample second moments of the image, of emission +
    ``m2.indirect``                  k = 1 and of k >= 2: with a box filter the variance of
                                     a pixel mean is (m2 - mean^2) / (spp - 1)
    ===============================  ========================================================

    Each of the lobes, bounces and lights groups sums to the image minus ``emission``
    (to float rounding). That is also how the integrator saves work: every channel costs
    one scatter per sample into the film, so a channel that follows from others by an
    identity true for every sample is not tallied but derived from the developed film
    (float32, when ``emission`` and ``bounces`` are written): the last bounce channel is
    the image minus emission and the other bounces; the last lobe kind the scene's BSDFs
    have, and the last light group, are the rest of their total (``bounce.1`` for direct,
    image - emission - ``bounce.1`` for indirect); lobe kinds no BSDF has are 0; and in a
    scene without delta lobes ``whitted`` is ``bounce.1``. Nor are the lobe channels
    tallied along the path: at the end of a sample the lobe weights of its first vertex
    split its k = 1 and k >= 2 light (:class:`Tally`).

    Mitsuba's AOV convention holds: after a render, :meth:`aov_names` names exactly the
    channels :meth:`render` returns after the film's own (every channel of
    :meth:`channel_names`, as ``name.R``, ``name.G``, ``name.B``), so
    ``mi.Bitmap(image, channel_names=['R', 'G', 'B'] + integrator.aov_names())`` names
    them right, and the film is left holding all of them (weight 1), so that
    ``film.bitmap()``, ``film.write()`` and ``mi.util.write_bitmap`` carry every channel
    too. The light channels take the scene's emitter ids: ask for the names after
    rendering. While rendering, the film accumulates only the tallied channels
    (:meth:`film_aov_names`), padded with zero channels so that its channel count is a
    power of two: only then does Mitsuba's film add up the samples of a pixel in order,
    which bitwise agreement with ``path`` needs (the narrow film also halves the film's
    work per sample: 32 channels on the Cornell box, not 55 padded to 64; refilling the
    film with every channel afterwards took ~0.2 s at 256x256, measured with the
    bitmap, against ~4.5 s for 16 spp).

    The moments are float32: radiance above ~1.8e19 overflows them (phongkit says so).

    .. tabs::

        .. code-tab:: xml

            <integrator type="light_paths">
                <integer name="bounces" value="3"/>
                <string name="channels" value="bounces, lights"/>
            </integrator>
    """

    def __init__(self, props: mi.Properties) -> None:
        super().__init__(props)
        max_depth = int(props.get("max_depth", -1))
        self.rr_depth = int(props.get("rr_depth", 5))
        self.bounces = int(props.get("bounces", 4))
        self.light_groups = int(props.get("light_groups", 8))
        self.groups = parse_groups(props.get("channels", "all"), GROUPS,
                                   "light_paths integrator: channels")
        if max_depth < -1:
            _reject(f"max_depth must be -1 (no limit) or >= 0, got {max_depth}")
        if self.rr_depth <= 0:
            _reject(f"rr_depth must be >= 1, got {self.rr_depth}")
        if self.bounces < 1:
            _reject(f"bounces must be >= 1, got {self.bounces}")
        if self.light_groups < 0:
            _reject(f"light_groups must be >= 0, got {self.light_groups}")
        self.max_depth = UNLIMITED if max_depth == -1 else max_depth
        # Bound to a scene by render(): the emitters with a channel pair of their own.
        self.lights: list[mi.Emitter] = []
        self.keys: list[str] = []
        self.has_other = False
        self.film_channels = 4  # R, G, B and the film's weight
        # Bound too: the channels derived from others (name -> recipe, see derivations()).
        self.derived: dict[str, Recipe] = {}
        self.kinds: set[str] = set(LOBES)  # the lobe kinds the scene's BSDFs have
        self.rendering = False

    # ------------------------------------------------------------------
    #  Channels
    # ------------------------------------------------------------------

    def render(self, scene: mi.Scene, sensor: mi.Sensor | int = 0, seed: int = 0,
               spp: int = 0, develop: bool = True, evaluate: bool = True) -> mi.TensorXf:
        """Bind the scene's emitters (the light channels), render into the narrow film
        (:meth:`film_aov_names`), then hand back, and leave in the film, every channel."""
        film = (sensor if isinstance(sensor, mi.Sensor) else scene.sensors()[sensor]).film()
        self.bind(scene, film)
        # Mitsuba's render calls this method once more from inside: the outer call, which
        # gets the film's channels back from the inner one, adds the derived channels.
        outer, self.rendering = not self.rendering, True
        try:
            with film_scatter_as_without_aovs(film, len(self.film_aov_names())):
                image = super().render(scene, sensor, seed, spp, develop, evaluate)
        finally:
            if outer:
                self.rendering = False
        if not outer:
            return image
        base = film.base_channels_count()
        every = self.with_every_channel(image if develop else film.develop(), base)
        self.fill_film(film, every, base)
        return every if develop else image

    def fill_film(self, film: mi.Film, every: mi.TensorXf, base: int) -> None:
        """Make the film hold ``every`` channel (its ``base`` ones, then
        :meth:`output_names`) with weight 1, so that ``film.bitmap()``, ``film.write()``
        and ``film.develop()`` carry the derived channels under their names too (the
        narrow film's tallied channels develop to the same numbers: x / 1 = x)."""
        names = self.output_names()
        if not self.derived and len(names) == len(self.film_aov_names()):
            return  # the narrow film holds every channel already (nothing derived or padded)
        height, width, n = every.shape
        n_film = n + 1  # the film stores its base channels, the weight, then the AOVs
        index = dr.arange(mi.UInt32, height * width * n_film)
        pixel, j = index // n_film, index % n_film
        source = dr.select(j < base, j, j - 1)
        value = dr.select(j == base, 1, dr.gather(mi.Float, every.array, pixel * n + source,
                                                  j != base))
        film.prepare(names)
        film.put_block(mi.ImageBlock(mi.TensorXf(value, (height, width, n_film)),
                                     film.crop_offset()))

    def bind(self, scene: mi.Scene, film: mi.Film) -> None:
        emitters = list(scene.emitters())
        self.lights = emitters[: self.light_groups]
        self.keys = light_keys(emitters)[: self.light_groups]
        self.has_other = len(emitters) > self.light_groups
        # The film's own channels: R, G, B (, A) and the weight.
        self.film_channels = film.base_channels_count() + 1
        self.kinds, has_delta = lobe_census(scene)
        self.derived = derivations(self.groups, self.bounces, self.light_group_keys(),
                                   self.kinds, has_delta)

    def channel_names(self) -> list[str]:
        """The RGB channels written, without padding: 'emission', 'bounce.1', ..."""
        names: list[str] = []
        if "emission" in self.groups:
            names.append("emission")
        if "lobes" in self.groups:
            names += [f"{kind}.{lobe}" for kind in ("direct", "indirect") for lobe in LOBES]
        if "bounces" in self.groups:
            names += [f"bounce.{k}" for k in range(1, self.bounces + 1)]
        if "lights" in self.groups:
            names += [f"light.{key}.{kind}" for key in self.light_group_keys()
                      for kind in ("direct", "indirect")]
        if "whitted" in self.groups:
            names.append("whitted")
        if "moments" in self.groups:
            names += ["m2.image", "m2.direct", "m2.indirect"]
        return names

    def light_group_keys(self) -> list[str]:
        return self.keys + ([OTHER_KEY] if self.has_other else [])

    def tallied_names(self) -> list[str]:
        """The channels accumulated per sample (in the film): all but the derived ones."""
        return [name for name in self.channel_names() if name not in self.derived]

    def tallied(self, *prefixes: str) -> list[str]:
        """The tallied channels whose names start with one of ``prefixes``."""
        return [name for name in self.tallied_names() if name.startswith(prefixes)]

    def film_aov_names(self) -> list[str]:
        """The AOV channels the film accumulates while rendering: the tallied ones, padded."""
        return padded_aov_names(self.tallied_names(), self.film_channels)

    def aov_names(self) -> list[str]:
        """Mitsuba's convention: the AOV channels :meth:`render` returns after the film's
        own (:meth:`output_names`); while rendering, those the film accumulates
        (:meth:`film_aov_names`). The light channels are named after the scene's
        emitters: ask after a render."""
        return self.film_aov_names() if self.rendering else self.output_names()

    def output_names(self) -> list[str]:
        """The AOV channels :meth:`render` returns after the film's: every channel."""
        return [f"{name}.{c}" for name in self.channel_names() for c in "RGB"]

    def with_every_channel(self, developed: mi.TensorXf, base: int) -> mi.TensorXf:
        """The developed film (``base`` channels, then :meth:`film_aov_names`) -> its ``base``
        channels, then every channel of :meth:`channel_names`: the tallied ones as the
        film holds them, the derived ones from their recipes (in float32, in order; a
        rest of several terms is clamped at 0). One kernel."""
        height, width, n_in = developed.shape
        if not self.derived and n_in == base + 3 * len(self.channel_names()):
            return developed  # nothing derived, no padding
        if n_in != base + len(self.film_aov_names()):
            raise RuntimeError(f"light_paths: the film returned {n_in} channels, expected "
                               f"{base} + {len(self.film_aov_names())}")
        # From the stored film: fused into the film's develop kernel, LLVM could contract
        # the division by the weight and a difference into an fma (other bits).
        dr.eval(developed)

        # Every output channel j is sum_k sign[k][j] * input[source[k][j]] (k < terms[j]):
        # as tables, so that one gather kernel writes them all.
        first = {IMAGE: 0, **{name: base + 3 * i for i, name in enumerate(self.tallied_names())}}
        recipes = [[(1, i)] for i in range(base)]
        for name in self.channel_names():
            recipe = self.derived.get(name, [(1, name)])
            recipes += [[(sign, first[source] + c) for sign, source in recipe] for c in range(3)]
        n_out, n_terms = len(recipes), max(len(recipe) for recipe in recipes)
        padded = [recipe + [(0, 0)] * (n_terms - len(recipe)) for recipe in recipes]

        index = dr.arange(mi.UInt32, height * width * n_out)
        pixel, j = index // n_out, index % n_out
        terms = dr.gather(mi.UInt32, mi.UInt32([len(r) for r in recipes]), j)
        value = mi.Float(0)
        for k in range(n_terms):
            sign = dr.gather(mi.Float, mi.Float([r[k][0] for r in padded]), j)
            source = dr.gather(mi.UInt32, mi.UInt32([r[k][1] for r in padded]), j)
            term = dr.gather(mi.Float, developed.array, pixel * n_in + source, k < terms)
            value = dr.select(k < terms, term if k == 0 else dr.fma(sign, term, value), value)
        # A rest is radiance: rounding may take a zero rest an ulp below 0.
        value = dr.select(terms > 1, dr.maximum(value, 0), value)
        return mi.TensorXf(value, (height, width, n_out))

    # ------------------------------------------------------------------
    #  The path tracer (path.cpp, operation for operation)
    # ------------------------------------------------------------------

    def sample(self, scene: mi.Scene, sampler: mi.Sampler, ray_: mi.RayDifferential3f,
               medium: mi.Medium | None = None, active: bool = True
               ) -> tuple[mi.Color3f, mi.Bool, list[mi.Float]]:
        if self.max_depth == 0:
            return mi.Color3f(0), mi.Bool(False), [mi.Float(0)] * len(self.film_aov_names())

        # ---------------- loop state ----------------
        ray = mi.Ray3f(ray_)
        s = PathState(
            ray=ray,
            throughput=mi.Color3f(1), result=mi.Color3f(0), eta=mi.Float(1),
            depth=mi.UInt32(0),
            valid_ray=mi.Bool(not self.hide_emitters and scene.environment() is not None),
            prev_si=dr.zeros(mi.Interaction3f), prev_bsdf_pdf=mi.Float(1),
            prev_bsdf_delta=mi.Bool(True), active=mi.Bool(active), sampler=sampler,
            tally=Tally.zeros(self))
        # The first bounce is usually coherent: don't reorder threads.
        s.pi = scene.ray_intersect_preliminary(s.ray, True, False, 0, 0, s.active)

        # ---------------- hide area emitters ----------------
        if self.hide_emitters:
            skip = s.pi.is_valid() & (s.pi.shape.emitter() != None) & s.active  # noqa: E711
            si = s.pi.compute_surface_interaction(s.ray, mi.RayFlags.Minimal, skip)
            after_skip = self.skip_area_emitters(scene, si.spawn_ray(s.ray.d), True, skip)
            s.pi[skip] = after_skip

        # The first vertex, peeled off the loop (it runs at most once per path): only
        # there are the lobe weights taken, so the loop itself carries no lobe work.
        s = dr.while_loop(state=(s,), cond=lambda s: s.active & (s.depth == 0),
                          body=lambda s: (self._vertex(scene, s, first=True),),
                          labels=("s",), label="light_paths_first_vertex")[0]
        s = dr.while_loop(state=(s,), cond=lambda s: s.active,
                          body=lambda s: (self._vertex(scene, s, first=False),),
                          labels=("s",), label="light_paths")[0]

        image = dr.select(s.valid_ray, s.result, 0)
        return image, s.valid_ray, s.tally.aovs(self, image, s.valid_ray)

    def _vertex(self, scene: mi.Scene, s: PathState, first: bool) -> PathState:
        """One iteration of path.cpp's loop: the surface the ray hit, its emission, an
        emitter sample there and the next direction; at the ``first`` vertex also the
        lobe weights of its two directions."""
        ctx = mi.BSDFContext()
        si = s.pi.compute_surface_interaction(s.ray, mi.RayFlags.All)

        # ---------------- direct emission (k = depth) ----------------
        ds = mi.DirectionSample3f(scene, si=si, ref=s.prev_si)
        em_pdf = scene.pdf_emitter_direction(s.prev_si, ds, ~s.prev_bsdf_delta)
        mis_bsdf = mis_weight(s.prev_bsdf_pdf, em_pdf)
        Le = ds.emitter.eval(si, s.prev_bsdf_pdf > 0) * mis_bsdf
        s.result = dr.fma(s.throughput, Le, s.result)
        s.tally.add(self, s.throughput, Le, k=s.depth, k_min=0 if first else 1, exact=first,
                    emitter=ds.emitter, whitted=s.tally.chain_before, mask=mi.Bool(True))

        # Continue tracing the path at this point?
        active_next = (s.depth + 1 < self.max_depth) & si.is_valid()
        bsdf = si.bsdf(s.ray)

        # ---------------- emitter sampling ----------------
        active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        ds, em_weight = scene.sample_emitter_direction(si, s.sampler.next_2d(), True, active_em)
        active_em &= ds.pdf != 0
        wo = si.to_local(ds.d)

        # ---------------- BSDF * cos(theta) and a sampled direction ----------------
        sample_1 = s.sampler.next_1d()
        sample_2 = s.sampler.next_2d()
        bsdf_val, bsdf_pdf, bsdf_sample, bsdf_weight = bsdf.eval_pdf_sample(
            ctx, si, wo, sample_1, sample_2)

        # ---------------- emitter sampling contribution (k = depth + 1) ----------------
        mis_em = dr.select(ds.delta, 1, mis_weight(ds.pdf, bsdf_pdf))
        L_em = bsdf_val * em_weight * mis_em
        s.result[active_em] = dr.fma(s.throughput, L_em, s.result)
        s.tally.add(self, s.throughput, L_em, k=s.depth + 1, k_min=1 if first else 2,
                    exact=first, emitter=ds.emitter, whitted=s.tally.chain, mask=active_em)

        # ---------------- BSDF sampling ----------------
        s.ray = si.spawn_ray(si.to_world(bsdf_sample.wo))
        if first and self.tallied("direct.", "indirect."):
            em_lobe_w = lobe_ratios(bsdf, si, wo, bsdf_val, active_em, self.kinds)
            # f_r cos at the sampled direction is weight * pdf: no second evaluation.
            f_sampled = bsdf_weight * bsdf_sample.pdf
            lobe_w = sampled_lobe_weights(bsdf, si, bsdf_sample, f_sampled, mi.Bool(True),
                                          self.kinds)
            s.tally.weigh_lobes(self, em_lobe_w, lobe_w,
                                dr.select(active_em, s.throughput * L_em, 0))

        # ---------------- update loop variables ----------------
        s.throughput *= bsdf_weight
        s.eta *= bsdf_sample.eta
        s.valid_ray |= s.active & si.is_valid() & ~mi.has_flag(bsdf_sample.sampled_type,
                                                                 mi.BSDFFlags.Null)
        s.prev_si = mi.Interaction3f(si)
        s.prev_bsdf_pdf = bsdf_sample.pdf
        s.prev_bsdf_delta = mi.has_flag(bsdf_sample.sampled_type, mi.BSDFFlags.Delta)
        s.tally.chain_before = s.tally.chain
        s.tally.chain = s.tally.chain & s.prev_bsdf_delta

        # ---------------- stopping criterion (Russian roulette) ----------------
        s.depth[si.is_valid()] += 1
        throughput_max = dr.max(s.throughput)
        rr_prob = dr.minimum(throughput_max * dr.square(s.eta), 0.95)
        rr_active = s.depth >= self.rr_depth
        rr_continue = s.sampler.next_1d() < rr_prob
        s.throughput[rr_active] *= dr.rcp(rr_prob)
        s.active = active_next & (~rr_active | rr_continue) & (throughput_max != 0)

        s.pi = scene.ray_intersect_preliminary(
            s.ray, False, dr.flag(dr.JitFlag.SymbolicLoops), 0, 0, s.active)
        return s

    def to_string(self) -> str:
        depth = -1 if self.max_depth == UNLIMITED else self.max_depth
        return (f"LightPathsIntegrator[max_depth={depth}, rr_depth={self.rr_depth}, "
                f"bounces={self.bounces}, channels={','.join(sorted(self.groups))}]")


# ----------------------------------------------------------------------
#  Loop state
# ----------------------------------------------------------------------

class PathState:
    """path.cpp's LoopState, plus the channel tally."""

    DRJIT_STRUCT = {
        "ray": mi.Ray3f, "pi": mi.PreliminaryIntersection3f, "throughput": mi.Color3f,
        "result": mi.Color3f, "eta": mi.Float, "depth": mi.UInt32, "valid_ray": mi.Bool,
        "prev_si": mi.Interaction3f, "prev_bsdf_pdf": mi.Float, "prev_bsdf_delta": mi.Bool,
        "active": mi.Bool, "sampler": mi.Sampler, "tally": "Tally",
    }

    def __init__(self, **fields: object) -> None:
        self.pi = dr.zeros(mi.PreliminaryIntersection3f)
        for name, value in fields.items():
            setattr(self, name, value)


class Tally:
    """The channel accumulators of one sample, and what classifies its contributions.

    ``bins[j]``: the contributions with exactly j scattering vertices (j = 0: emission),
    the last bin those with more: a bin per bounce channel and emission, at least three,
    or without the bounce channels three (k = 0, 1 and >= 2 apart: what the moments and
    the lobes need); ``lights``: the tallied channels of that group
    (``integrator.tallied("light.")``). ``chain`` says whether every vertex so far
    sampled a delta lobe, ``chain_before`` the same without the latest vertex.

    The lobes need no accumulator of their own: a path's lobe is that of its first
    vertex, so its indirect light (k >= 2) splits by the lobe weights ``lobe_w`` of the
    first sampled direction, and its direct light (k = 1) likewise but for the first
    vertex's emitter sample, which has weights of its own (``em_lobe_w``): ``direct.X``
    = ``w_X * bin_1 + (w_em_X - w_X) * L_em``, where ``lobe_correction`` holds the
    second term of each tallied direct lobe. All of it is set at the first vertex.
    """

    DRJIT_STRUCT = {"bins": list, "lights": list, "whitted": mi.Color3f,
                    "lobe_w": tuple, "lobe_correction": list, "chain": mi.Bool,
                    "chain_before": mi.Bool}

    @staticmethod
    def zeros(integrator: LightPathsIntegrator) -> Tally:
        t = Tally()
        groups = integrator.groups
        n_bins = (max(integrator.bounces, 2) + 1 if "bounces" in groups
                  else 3 if groups & {"moments", "emission", "lobes"} else 0)
        t.bins = [mi.Color3f(0) for _ in range(n_bins)]
        t.lights = [mi.Color3f(0) for _ in integrator.tallied("light.")]
        t.whitted = mi.Color3f(0)
        t.lobe_w = (mi.Color3f(0), mi.Color3f(0))
        t.lobe_correction = [mi.Color3f(0) for _ in integrator.tallied("direct.")]
        t.chain = mi.Bool(True)
        t.chain_before = mi.Bool(True)
        return t

    def add(self, integrator: LightPathsIntegrator, throughput: mi.Color3f, L: mi.Color3f, *,
            k: mi.UInt32, k_min: int, exact: bool, emitter: mi.EmitterPtr, whitted: mi.Bool,
            mask: mi.Bool) -> None:
        """File the contribution ``throughput * L`` of a path with k scattering vertices.

        ``k_min`` is the least k can be here, and ``exact`` says that it is k: known
        while tracing, they leave out the channels that the contribution cannot reach.
        Every channel adds it as the image does, ``fma(throughput, L, acc)``: where a
        path is all of one kind (one light, one bounce count) the channels then hold the
        image's very numbers.
        """
        def k_is(j: int, or_more: bool = False) -> mi.Bool | bool:
            """k == j (k >= j with ``or_more``): a Python bool where tracing knows it."""
            if exact:
                return k_min >= j if or_more else k_min == j
            if k_min > j:
                return or_more
            if or_more and k_min == j:
                return True
            return k >= j if or_more else k == j

        def added(acc: mi.Color3f, where: mi.Bool | bool) -> mi.Color3f:
            where = _both(mask, where)
            return acc if where is False else dr.select(where, dr.fma(throughput, L, acc), acc)

        last = len(self.bins) - 1
        for j in range(len(self.bins)):
            self.bins[j] = added(self.bins[j], k_is(j, or_more=j == last))
        scattered = k_is(1, or_more=True)
        if "whitted" in integrator.tallied_names():
            self.whitted = added(self.whitted, _both(scattered, whitted))
        if self.lights:
            by_kind = {"direct": k_is(1), "indirect": k_is(2, or_more=True)}
            keys = integrator.light_group_keys()
            for i, name in enumerate(integrator.tallied("light.")):
                key, kind = name[len("light."):].rsplit(".", 1)
                ours = _in_group(emitter, keys.index(key), integrator.lights)
                self.lights[i] = added(self.lights[i], _both(by_kind[kind], ours))

    def weigh_lobes(self, integrator: LightPathsIntegrator, em_lobe_w: tuple, lobe_w: tuple,
                    L_em: mi.Color3f) -> None:
        """At the first vertex: keep the lobe weights of its sampled direction
        (``lobe_w``) and, for each tallied direct lobe, the correction that its emitter
        sample (``L_em``, weights ``em_lobe_w``) needs."""
        self.lobe_w = lobe_w
        em_weights, weights = _by_lobe(em_lobe_w), _by_lobe(lobe_w)
        self.lobe_correction = [
            (em_weights[lobe] - weights[lobe]) * L_em
            for lobe in (name.split(".")[1] for name in integrator.tallied("direct."))]

    def aovs(self, integrator: LightPathsIntegrator, image: mi.Color3f,
             valid: mi.Bool) -> list[mi.Float]:
        """The tallied channels (``integrator.film_aov_names()``, padded) as a flat list."""
        values: dict[str, mi.Color3f] = {}
        if self.bins:
            n = integrator.bounces
            emission, k_1 = self.bins[0], self.bins[1]
            indirect = sum(self.bins[2:], mi.Color3f(0))
            values["emission"] = emission
            if "bounces" in integrator.groups:
                values.update({f"bounce.{k}": self.bins[k] for k in range(1, n)})
                values[f"bounce.{n}"] = self.bins[n] if n >= 2 else k_1 + indirect
            direct = emission + k_1
            values.update({"m2.image": image * image, "m2.direct": direct * direct,
                           "m2.indirect": indirect * indirect})
            weights = _by_lobe(self.lobe_w)
            for name, correction in zip(integrator.tallied("direct."), self.lobe_correction):
                values[name] = dr.fma(weights[name.split(".")[1]], k_1, correction)
            for name in integrator.tallied("indirect."):
                values[name] = weights[name.split(".")[1]] * indirect
        values.update(zip(integrator.tallied("light."), self.lights))
        values["whitted"] = self.whitted
        flat = [v for name in integrator.tallied_names() for v in dr.select(valid, values[name], 0)]
        return flat + [mi.Float(0)] * (len(integrator.film_aov_names()) - len(flat))


def _both(a: mi.Bool | bool, b: mi.Bool | bool) -> mi.Bool | bool:
    """a & b, where either may be a Python bool that tracing knows."""
    if a is False or b is False:
        return False
    if a is True:
        return b
    return a if b is True else a & b


def _by_lobe(lobe_w: tuple) -> dict[str, mi.Color3f]:
    """Lobe weights (diffuse, transmission) -> the weight of each of LOBES (glossy: the
    rest)."""
    w_diffuse, w_transmission = lobe_w
    return dict(zip(LOBES, (w_diffuse, 1 - w_diffuse - w_transmission, w_transmission)))


def _in_group(emitter: mi.EmitterPtr, group: int, lights: list[mi.Emitter]) -> mi.Bool:
    """Whether ``emitter`` is light group ``group``: lights[group], or past them 'other'."""
    if group < len(lights):
        return emitter == mi.EmitterPtr(lights[group])
    unmatched = mi.Bool(True)
    for light in lights:
        unmatched &= emitter != mi.EmitterPtr(light)
    return unmatched


# ----------------------------------------------------------------------
#  Channels that follow from others
# ----------------------------------------------------------------------

#: A recipe: channel = the sum of sign * source, in order; source IMAGE is the image, and
#: an empty recipe is 0. The first sign is always +1.
Recipe = list[tuple[int, str]]
IMAGE = "image"
#: The BSDF flag bits that put light into each lobe channel (lobe_ratios and
#: sampled_lobe_weights): a delta reflection is glossy, a null or delta transmission is
#: transmitted.
LOBE_BITS = {
    "diffuse": int(mi.BSDFFlags.DiffuseReflection),
    "glossy": int(mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection),
    "transmission": int(mi.BSDFFlags.DiffuseTransmission | mi.BSDFFlags.GlossyTransmission
                        | mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null),
}


def lobe_census(scene: mi.Scene) -> tuple[set[str], bool]:
    """The lobe kinds (of LOBES) some BSDF of the scene has, and whether one has a delta
    (or null) lobe. Every kind, and delta, where shapes are instanced (their BSDFs are
    not the scene's shapes')."""
    flags = 0
    for shape in scene.shapes():
        if shape.class_name() == "Instance":
            return set(LOBES), True
        flags |= int(shape.bsdf().flags())
    kinds = {lobe for lobe, bits in LOBE_BITS.items() if flags & bits}
    return kinds, bool(flags & int(mi.BSDFFlags.Delta))


def derivations(groups: set[str], bounces: int, light_group_keys: list[str],
                kinds: set[str], has_delta: bool) -> dict[str, Recipe]:
    """The channels that follow, for every sample, from the image and other channels.

    Needs the emission and bounce channels (N >= 2), which give the totals: direct light
    is ``bounce.1``, indirect light image - emission - ``bounce.1``. Then ``bounce.N`` is
    the indirect light minus ``bounce.2`` ... ``bounce.N-1``; of the lobe kinds the
    scene's BSDFs have, and of the light groups, the last is its total minus the others;
    a lobe kind no BSDF has is 0; without delta lobes ``whitted`` is ``bounce.1`` (no
    vertex before the last can be delta)."""
    if not {"emission", "bounces"} <= groups or bounces < 2:
        return {}
    direct: Recipe = [(1, "bounce.1")]
    indirect: Recipe = [(1, IMAGE), (-1, "emission"), (-1, "bounce.1")]

    def rest(total: Recipe, parts: list[str]) -> dict[str, Recipe]:
        *tallied, last = parts
        return {last: total + [(-1, part) for part in tallied]}

    recipes = rest(indirect, [f"bounce.{k}" for k in range(2, bounces + 1)])
    for kind, total in (("direct", direct), ("indirect", indirect)):
        if "lobes" in groups:
            recipes.update({f"{kind}.{lobe}": [] for lobe in LOBES if lobe not in kinds})
            present = [f"{kind}.{lobe}" for lobe in LOBES if lobe in kinds]
            if present:
                recipes.update(rest(total, present))
        if "lights" in groups and light_group_keys:
            recipes.update(rest(total, [f"light.{key}.{kind}" for key in light_group_keys]))
    if "whitted" in groups and not has_delta:
        recipes["whitted"] = direct
    return recipes


# ----------------------------------------------------------------------
#  Path tracing helpers (as in path.cpp)
# ----------------------------------------------------------------------

def mis_weight(pdf_a: mi.Float, pdf_b: mi.Float) -> mi.Float:
    """The power heuristic, written as path.cpp does (the same rounding)."""
    pdf_a = pdf_a * pdf_a
    pdf_b = pdf_b * pdf_b
    w = pdf_a / (pdf_a + pdf_b)
    return dr.select(dr.isfinite(w), w, 0)


def _context(bits: int) -> mi.BSDFContext:
    ctx = mi.BSDFContext()
    ctx.type_mask = bits
    return ctx


#: The smooth (evaluable) lobes' flag bits, by the channel they go to; glossy is the rest.
SMOOTH_DIFFUSE = int(mi.BSDFFlags.DiffuseReflection)
SMOOTH_TRANSMISSION = int(mi.BSDFFlags.DiffuseTransmission | mi.BSDFFlags.GlossyTransmission)
SMOOTH = int(mi.BSDFFlags.Diffuse | mi.BSDFFlags.Glossy)


def _has_any(flags: mi.UInt32, bits: int) -> mi.Bool:
    return (flags & bits) != 0


def lobe_ratios(bsdf: mi.BSDFPtr, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                f: mi.Color3f, active: mi.Bool, kinds: set[str]
                ) -> tuple[mi.Color3f, mi.Color3f]:
    """(f_diffuse / f, f_transmission / f) per channel at ``wo``; f = the whole f_r cos.

    A BSDF whose smooth lobes are all of one kind weighs exactly 1 for it and 0 for the
    others, without evaluating anything; a mixed one evaluates the lobe (divided, not
    multiplied by 1/f, so that the weights of a lobe that is all of f_r are exactly 1).
    A kind that no BSDF of the scene has (``kinds``, see :func:`lobe_census`) is 0
    without a trace of its evaluation in the kernel."""
    return tuple(_ratio(bsdf, si, wo, f, active, bits) if kind in kinds else mi.Color3f(0)
                 for kind, bits in (("diffuse", SMOOTH_DIFFUSE),
                                    ("transmission", SMOOTH_TRANSMISSION)))


def _ratio(bsdf: mi.BSDFPtr, si: mi.SurfaceInteraction3f, wo: mi.Vector3f, f: mi.Color3f,
           active: mi.Bool, lobe: int) -> mi.Color3f:
    flags = bsdf.flags()
    has = _has_any(flags, lobe)
    others = _has_any(flags, SMOOTH & ~lobe)
    f_lobe = bsdf.eval(_context(lobe), si, wo, active & has & others)
    positive = f > 0
    # At most 1: f may come from weight * pdf, a rounding away from the sum of its lobes.
    ratio = dr.select(positive, dr.minimum(f_lobe / dr.select(positive, f, 1), 1), 0)
    return dr.select(has, dr.select(others, ratio, 1), 0)


def sampled_lobe_weights(bsdf: mi.BSDFPtr, si: mi.SurfaceInteraction3f,
                         bs: mi.BSDFSample3f, f: mi.Color3f, active: mi.Bool,
                         kinds: set[str]) -> tuple[mi.Color3f, mi.Color3f]:
    """Lobe weights of a sampled direction (``f``: f_r cos there): the f_r ratios for a
    smooth sample; a delta sample counts as glossy when reflected, as transmission when
    transmitted or null."""
    w_diffuse, w_transmission = lobe_ratios(bsdf, si, bs.wo, f, active, kinds)
    delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)  # Delta includes Null
    passed = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Transmission)  # includes Null
    w_diffuse = dr.select(delta, 0, w_diffuse)
    w_transmission = dr.select(delta, dr.select(passed, 1, 0), w_transmission)
    return w_diffuse, w_transmission


def _reject(problem: str) -> None:
    raise ValueError(f"light_paths integrator: {problem}")


def register() -> None:
    mi.register_integrator("light_paths", LightPathsIntegrator)
