"""Where a render's time goes, kernel by kernel: Mitsuba's ``path`` against ``light_paths``
with all channels and with none, from Dr.Jit's kernel history.

    python benchmarks/bench_kernels.py [SCENE] [--res 256] [--spp 256] [--runs 3]

Each render is launched with ``JitFlag.KernelHistory`` on, after a first render that
compiles its kernels. Its kernels are put in phases by what they do: ``sample`` is the
megakernel that traces the paths and splats the samples into the film (operation count
in the thousands), ``develop`` the film's normalisation (weight division, channel
gathers), ``derive`` light_paths' derived channels and the refilled film (the kernels
that run after develop). Printed per integrator: the median over ``--runs`` of each
phase's kernel time (ms), its share of the wall time, the sampling kernel's operation
count and the film's bytes per sample (channels x 4), and the Python-side remainder
(wall time minus kernel time: tracing, compilation-cache lookups, the film's setup).

The film's accumulation runs inside the sampling megakernel, so a fourth row splits it
from the channels' arithmetic: ``light_paths (film only)`` traces as with no channels
but writes the film of all channels (the image's colours in every one of them). Then

* film accumulation = film only - no channels (the wider film's scatters per sample);
* the channels' arithmetic = all channels - film only (tallies in the path loop, the
  wider loop state, the moments);
* develop and derive: their own kernels.

Each ratio is given as the median's and as the fastest run's (on a machine shared with
other jobs the fastest run is the less disturbed one).
"""

from __future__ import annotations

import statistics
import time

import drjit as dr
import mitsuba as mi
import timing

import phongkit as pk
from phongkit.rendering import integrator_dict

#: A kernel with at least this many operations is the sampling megakernel.
MEGAKERNEL_OPS = 1000


def profile(scene: pk.Scene, integrator: mi.Integrator, spp: int, seed: int) -> dict:
    """One render's wall time and its kernels' time by phase (ms)."""
    dr.kernel_history_clear() if hasattr(dr, "kernel_history_clear") else dr.kernel_history()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    start = time.perf_counter()
    image = mi.render(scene.mi_scene, integrator=integrator, spp=spp, seed=seed)
    dr.eval(image)
    dr.sync_thread()
    wall = 1e3 * (time.perf_counter() - start)
    history = dr.kernel_history()
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    phases = {"sample": 0.0, "develop": 0.0, "derive": 0.0}
    ops = 0
    seen_sample = seen_develop = False
    for kernel in history:
        if str(kernel.get("type", "")).lower().find("jit") < 0:
            continue  # memory copies and reductions: counted in the remainder
        t = float(kernel.get("execution_time", 0.0))
        n = int(kernel.get("operation_count", 0))
        if n >= MEGAKERNEL_OPS and not seen_sample:
            phases["sample"] += t
            ops = n
            seen_sample = True
        elif seen_sample and not seen_develop:
            phases["develop"] += t
            seen_develop = True
        elif seen_develop:
            phases["derive"] += t
        else:
            phases["develop"] += t  # set-up kernels before sampling (rare)
    return {"wall": wall, **phases, "ops": ops,
            "rest": wall - sum(phases.values())}


def film_only_integrator() -> type:
    """light_paths that tallies nothing but fills the film of all its channels."""
    from phongkit.plugins.light_paths import LightPathsIntegrator

    class FilmOnly(LightPathsIntegrator):
        def sample(self, scene, sampler, ray, medium=None, active=True):  # noqa: ANN001, ANN201
            width = len(self.film_aov_names())  # all channels' film, bound by render()
            groups, self.groups = self.groups, set()
            try:
                image, valid, _ = super().sample(scene, sampler, ray, medium, active)
            finally:
                self.groups = groups
            return image, valid, [image[i % 3] for i in range(width)]

    return FilmOnly


def main() -> None:
    args = timing.parser(__doc__, spp=256).parse_args()
    pk.init()
    scene = pk.load_scene(args.scene, res=args.res)
    scene = scene.box_filtered()
    mi.register_integrator("bench_film_only", film_only_integrator())
    integrators = {
        "path": integrator_dict(scene, "path"),
        "light_paths (all channels)": integrator_dict(scene, "global"),
        "light_paths (no channels)": integrator_dict(scene, "global",
                                                     options={"channels": "none"}),
        "light_paths (film only)": {**integrator_dict(scene, "global"),
                                    "type": "bench_film_only"},
    }
    loaded = {name: mi.load_dict(config) for name, config in integrators.items()}
    for integrator in loaded.values():
        profile(scene, integrator, args.spp, 0)  # compile
    runs: dict[str, list[dict]] = {name: [] for name in loaded}
    for run in range(args.runs):
        for name, integrator in loaded.items():
            runs[name].append(profile(scene, integrator, args.spp, run + 1))
    path_wall = statistics.median(r["wall"] for r in runs["path"])
    path_fastest = min(r["wall"] for r in runs["path"])
    print(f"{args.scene} {args.res}x{args.res}, {args.spp} spp, {dr.thread_count()} threads, "
          f"median of {args.runs}; times in ms")
    print(f"{'integrator':28s} {'wall':>8s} {'x path':>7s} {'fastest':>8s} {'sample':>8s} "
          f"{'develop':>8s} {'derive':>8s} {'rest':>7s} {'ops':>6s} {'film B/sample':>13s}")
    for name, records in runs.items():
        m = {k: statistics.median(r[k] for r in records)
             for k in ("wall", "sample", "develop", "derive", "rest", "ops")}
        fastest = min(r["wall"] for r in records) / path_fastest
        channels = (4 if name == "path" else
                    loaded[name].film_channels + len(loaded[name].film_aov_names()))
        print(f"{name:28s} {m['wall']:8.0f} {m['wall'] / path_wall:7.3f} {fastest:8.3f} "
              f"{m['sample']:8.0f} "
              f"{m['develop']:8.1f} {m['derive']:8.1f} {m['rest']:7.0f} {m['ops']:6.0f} "
              f"{4 * channels:13d}")


if __name__ == "__main__":
    main()
