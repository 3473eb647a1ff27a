"""The ``phongkit`` command line.

Exit codes: 0 ok, 1 a comparison over its threshold, 2 bad input or usage (one
line on stderr starting ``phongkit: error:``), 130 interrupted. ``phongkit
diff`` follows idiff's codes instead. Nothing is half-written: every file is
written to a temporary name and renamed into place.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from .compare import check_output_folder
from .errors import PhongkitError

EXIT_OK, EXIT_OVER_THRESHOLD, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
# click >= 8.2 raises this when a group is called without a command (help was shown).
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", click.exceptions.Exit)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    """Print one ``phongkit: error:`` line and exit."""
    click.echo(f"phongkit: error: {message}", err=True)
    sys.exit(code)


def _resolution(value: str | None) -> tuple[int, int] | None:
    from .scenes import parse_resolution

    return None if value is None else parse_resolution(value)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="phongkit", prog_name="phongkit")
def cli() -> None:
    """What does the local Phong model leave out of the rendering equation?

    Renders a scene with a local Phong integrator (a Mitsuba 3 plugin) and with
    Mitsuba's path tracer, and measures the shadows and interreflection the
    local model misses. SCENE is a bundled name (see `phongkit scenes`) or a
    path to a Mitsuba 3 XML file.
    """


@cli.command("scenes")
def scenes_command() -> None:
    """List the bundled scenes and what each one shows."""
    from .scenes import bundled_scenes

    scenes = bundled_scenes()
    width = max((len(name) for name in scenes), default=0)
    for name, description in scenes.items():
        click.echo(f"{name:<{width}}  {description}")


@cli.command("render")
@click.argument("scene")
@click.option("-t", "--technique", required=True,
              help="local | local_shadowed | direct | global (light_paths) | path "
                   "(Mitsuba's own path tracer)")
@click.option("--max-depth", type=int, default=None,
              help="Longest path of direct, global or path (-1: no limit).")
@click.option("--spp", type=int, default=None, help="Samples per pixel (default: the scene's).")
@click.option("--seed", type=int, default=0, show_default=True, help="Sampler seed.")
@click.option("--res", default=None, metavar="WxH", help="Resolution, e.g. 128 or 320x240.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output EXR (default: SCENE_TECHNIQUE.exr).")
@click.option("--variant", default=None, help="Mitsuba variant (default: cuda, else llvm).")
@click.option("--materials", type=click.Choice(["original", "phong"]), default="original",
              show_default=True, help="Keep the scene's BSDFs or use Phong stand-ins.")
def render_command(scene: str, technique: str, max_depth: int | None, spp: int | None,
                   seed: int, res: str | None, output: str | None, variant: str | None,
                   materials: str) -> None:
    """Render SCENE with one TECHNIQUE and write a float32 EXR.

    `-t global` is light_paths (its channels as EXR layers, its variance from second
    moments); `-t path` is Mitsuba's own path tracer, bitwise the same image at the same
    seed and spp.
    """
    from .render import LOCAL_TECHNIQUES, TECHNIQUES, render
    from .scenes import check_spp, load_scene

    if technique not in TECHNIQUES:
        raise PhongkitError(f"unknown technique {technique!r}; use one of "
                            f"{', '.join(TECHNIQUES)}")
    options = {}
    if max_depth is not None:
        if technique in LOCAL_TECHNIQUES:
            raise PhongkitError(f"--max-depth applies to direct, global and path, not "
                                f"{technique}: the local model has no paths")
        if max_depth < -1:
            raise PhongkitError(f"--max-depth must be -1 (no limit) or >= 0, got {max_depth}")
        options["max_depth"] = max_depth
    if spp is not None:
        check_spp(spp)
    resolution = _resolution(res)
    out = Path(output) if output else Path(f"{Path(scene).stem}_{technique}.exr")
    check_output_folder(out.parent if str(out.parent) else Path("."))
    loaded = load_scene(scene, res=resolution, variant=variant, materials=materials)
    image = render(loaded, technique, spp=spp, seed=seed, options=options)
    written = image.save(out)
    click.echo(f"{written}  ({technique}, {image.resolution[0]}x{image.resolution[1]}, "
               f"{image.spp} spp, {image.time_s:.2f} s)")


class TerminalProgress:
    """The progress/log facility the CLI hands down: one updating line on stderr."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet
        self.interactive = sys.stderr.isatty()

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.quiet:
            return
        bar = "#" * int(20 * done / max(total, 1))
        line = f"  {stage:<34} [{bar:<20}] {done}/{total}"
        if self.interactive:
            click.echo("\r" + line + ("\n" if done >= total else ""), err=True, nl=False)
        elif done >= total:
            click.echo(line, err=True)

    def warn(self, message: str) -> None:
        click.echo(f"phongkit: warning: {message}", err=True)


def _route_warnings(progress: TerminalProgress) -> None:
    """phongkit's warnings become one 'phongkit: warning:' line each."""
    import warnings

    from .cache import PhongkitWarning

    def show(message, category, *args, **kwargs):  # noqa: ANN001 - warnings' own signature
        if issubclass(category, PhongkitWarning):
            progress.warn(str(message))

    warnings.showwarning = show
    warnings.simplefilter("always", PhongkitWarning)


def _cache_from_options(no_cache: bool, cache_dir: str | None):  # noqa: ANN202
    from .cache import ReferenceCache

    return None if no_cache else ReferenceCache(cache_dir)


def comparison_options(command):  # noqa: ANN001, ANN201 - a click decorator
    """The options shared by `compare` and `report`."""
    for option in reversed([
        click.option("--spp", type=int, default=None,
                     help="Samples per pixel of the local renders (default: the scene's)."),
        click.option("--global-spp", type=int, default=None,
                     help="Samples per pixel of the path-traced references (default 16x spp)."),
        click.option("--noise", type=float, default=None, metavar="REL",
                     help="Render the global reference until its mean relative standard "
                          "error is at most REL (e.g. 0.02)."),
        click.option("--seed", type=int, default=0, show_default=True),
        click.option("--res", default=None, metavar="WxH", help="Resolution override."),
        click.option("--materials", type=click.Choice(["original", "phong"]),
                     default="original", show_default=True,
                     help="Keep the scene's BSDFs or replace them by Phong stand-ins."),
        click.option("--variant", default=None, help="Mitsuba variant."),
        click.option("--no-cache", is_flag=True, help="Do not read or write the reference cache."),
        click.option("--cache-dir", default=None, help="Reference cache folder "
                     "(default: $XDG_CACHE_HOME/phongkit)."),
        click.option("--quiet", "-q", is_flag=True, help="No progress display."),
        click.option("--json", "as_json", is_flag=True, help="Print metrics.json to stdout."),
    ]):
        command = option(command)
    return command


def check_comparison_options(options: dict) -> None:
    """The sample-count and noise options make sense (before anything renders)."""
    from .scenes import check_spp

    for name in ("spp", "global_spp"):
        if options[name] is not None:
            check_spp(options[name], f"--{name.replace('_', '-')}")
    if options["global_spp"] is not None and options["noise"] is not None:
        raise PhongkitError("give either --global-spp or --noise, not both")
    if options["noise"] is not None and not 0 < options["noise"] < 1:
        raise PhongkitError(f"--noise must be a relative standard error in (0, 1), got "
                            f"{options['noise']}; e.g. --noise 0.02 for 2 %")


def run_comparison(scene: str, options: dict, progress: TerminalProgress):  # noqa: ANN201
    """Load SCENE and compare it with the shared options; returns the Comparison."""
    from .compare import compare
    from .scenes import load_scene

    check_comparison_options(options)
    cache = _cache_from_options(options["no_cache"], options["cache_dir"])
    loaded = load_scene(scene, res=_resolution(options["res"]), variant=options["variant"],
                        materials=options["materials"])
    return compare(loaded, spp=options["spp"], global_spp=options["global_spp"],
                   noise=options["noise"], seed=options["seed"], cache=cache,
                   progress=progress)


@cli.command("compare")
@click.argument("scene")
@click.option("-o", "--output", default=None, type=click.Path(file_okay=False),
              help="Output folder (default: reports/SCENE).")
@comparison_options
def compare_command(scene: str, output: str | None, **options: object) -> None:
    """Render SCENE locally and globally; write EXRs, terms/ and metrics.json."""
    import json

    progress = TerminalProgress(quiet=bool(options["quiet"]) or bool(options["as_json"]))
    _route_warnings(progress)
    out = Path(output) if output else Path("reports") / Path(scene).stem
    check_output_folder(out)
    comparison = run_comparison(scene, options, progress)
    comparison.save(out)
    if options["as_json"]:
        click.echo(json.dumps(comparison.metrics, indent=2))
    elif not options["quiet"]:
        _print_summary(comparison.metrics, out)
    if comparison.validation_passed is False:
        progress.warn("validation failed: " + _failed_validations(comparison.metrics)
                      + " (see metrics.json)")
        sys.exit(EXIT_OVER_THRESHOLD)


VALIDATION_TITLES = {"local_shadowed_vs_direct": "local_shadowed vs Mitsuba direct",
                     "light_paths_vs_path": "light_paths vs Mitsuba path"}


def _failed_validations(m: dict) -> str:
    return ", ".join(VALIDATION_TITLES.get(name, name) for name, v in m["validation"].items()
                     if v.get("passed") is False)


def _percent(value: float | None) -> str:
    return "undefined" if value is None else f"{100 * value:.1f} %"


def _largest_missing_piece(d: dict) -> str:
    """Where most of the interreflection comes from: its bounce, lobe and light."""
    bounces = d.get("per_bounce") or []
    if len(bounces) < 2 or any(b is None for b in bounces):
        return ""
    k = max(range(1, len(bounces)), key=lambda i: bounces[i])
    last = k == len(bounces) - 1
    pieces = [f"{_percent(bounces[k])} after {k + 1}{'+' if last else ''} bounces"]
    lobes = d["per_lobe"]["indirect"]
    lobe = max(lobes, key=lambda name: lobes[name])
    pieces.append(f"{_percent(lobes[lobe])} {lobe}")
    lights = d.get("per_light") or {}
    if len(lights) > 1:
        key = max(lights, key=lambda name: lights[name]["indirect"])
        pieces.append(f"{_percent(lights[key]['indirect'])} from light '{key}'")
    return " (largest pieces: " + "; ".join(pieces) + ")"


def _print_ladder(ladder: list[dict]) -> None:
    """The ladder as a compact table: each rung's error against global."""
    if not ladder:
        return
    width = max(len(row["label"]) for row in ladder)
    click.echo(f"  ladder: {'rung':<{width}}  relMSE   missing")
    for row in ladder:
        click.echo(f"          {row['label']:<{width}}  {row['relmse']:.4f}  "
                   f"{_percent(row['missing_fraction']):>8}")


def _print_summary(m: dict, out: Path) -> None:
    d = m["decomposition"]
    if d.get("undefined"):
        click.echo(f"{m['scene']}: fractions undefined: {d['undefined']}")
    else:
        click.echo(f"{m['scene']}: the local model leaves out {_percent(d['indirect_fraction'])} "
                   f"of the light as interreflection{_largest_missing_piece(d)} and leaks "
                   f"{_percent(d['shadow_leak_fraction'])} through shadows")
    for name, v in m["validation"].items():
        status = {True: "passed", False: "FAILED", None: "not applicable"}[v["passed"]]
        click.echo(f"  validation {VALIDATION_TITLES.get(name, name)}: {status} "
                   f"({v['method']})")
    lg = m["local_vs_global"]
    _print_ladder(m.get("ladder", []))
    click.echo(f"  local vs global: relMSE {lg['relmse']:.4f}, FLIP {lg['flip']:.3f}, "
               f"CIEDE2000 {lg['delta_e2000_mean']:.2f}; best ambient "
               f"{', '.join(f'{c:.3f}' for c in m['best_ambient'])}")
    click.echo(f"  wrote {out}/")


@cli.command("report")
@click.argument("scenes", nargs=-1)
@click.option("-o", "--output", default="reports", show_default=True,
              type=click.Path(file_okay=False),
              help="Output folder: one page per scene in OUTPUT/SCENE/, an index with several.")
@comparison_options
def report_command(scenes: tuple[str, ...], output: str, **options: object) -> None:
    """Compare each SCENE (default: cornell_box) and write an HTML report.

    Writes OUTPUT/SCENE/index.html beside the comparison's EXRs and metrics.json, and
    with several scenes OUTPUT/index.html linking them. Exit 0 ok; 1 a scene's
    validation failed; 2 bad input: an unwritable folder, or a scene that failed to
    load or compare (the other scenes still get their pages; the index lists it).
    """
    import json
    import shlex

    from .report import write_report
    from .scenes import DEFAULT_SCENE

    ctx = click.get_current_context()
    scenes = scenes or (DEFAULT_SCENE,)
    progress = TerminalProgress(quiet=bool(options["quiet"]) or bool(options["as_json"]))
    _route_warnings(progress)
    out = Path(output)
    check_output_folder(out)

    # The command line that regenerates these pages: every option that differs from its
    # default (display-only flags left out), the output folder always.
    args = ["phongkit", "report", *scenes, "-o", output]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if (isinstance(param, click.Argument) or param.name in ("output", "quiet", "as_json")
                or value is None or value == param.default or value is False):
            continue
        flag = max(param.opts, key=len)
        args += [flag] if value is True else [flag, str(value)]
    command = shlex.join(args)

    class SceneProgress(TerminalProgress):
        """With several scenes, every progress line names its scene."""

        scene = ""

        def __call__(self, stage: str, done: int, total: int) -> None:
            super().__call__(f"{self.scene}: {stage}" if self.scene else stage, done, total)

    progress = SceneProgress(quiet=progress.quiet)
    comparisons, failures = [], {}
    for scene in scenes:
        progress.scene = Path(scene).stem if len(scenes) > 1 else ""
        try:
            comparisons.append(run_comparison(scene, options, progress))
        except PhongkitError as e:
            if len(scenes) == 1:
                raise
            failures[scene] = str(e)
            progress.warn(f"{scene}: {e}")
    if not comparisons:
        messages = set(failures.values())
        raise PhongkitError(messages.pop() if len(messages) == 1 else "no scene could be "
                            "compared: " + "; ".join(f"{s}: {e}" for s, e in failures.items()))
    progress.scene = ""
    page = write_report(comparisons, out, failures=failures, command=command, progress=progress)

    if options["as_json"]:
        metrics = [c.metrics for c in comparisons]
        click.echo(json.dumps(metrics[0] if len(scenes) == 1 else metrics, indent=2))
    else:
        if not options["quiet"]:
            for comparison in comparisons:
                _print_summary(comparison.metrics, out / comparison.scene.name)
        click.echo(page.resolve().as_uri())
    if failures:
        raise PhongkitError(f"{len(failures)} of {len(scenes)} scenes failed "
                            f"({', '.join(failures)}); the others' pages and the errors are "
                            f"on {page.resolve().as_uri()}")
    failed = [c for c in comparisons if c.validation_passed is False]
    if failed:
        progress.warn("validation failed: " + "; ".join(
            f"{c.scene.name}: {_failed_validations(c.metrics)}" for c in failed)
            + " (see the report)")
        sys.exit(EXIT_OVER_THRESHOLD)


@cli.command("sweep")
@click.argument("scenes", nargs=-1, required=True)
@click.option("--param", "params", multiple=True, metavar="NAME=V1,V2,...|NAME=START:STOP:N",
              help="A swept parameter: a <default> of the scene files, or res or spp. "
                   "Repeat for a grid (the cartesian product). An rgb value is written "
                   "with spaces: light=1 1 1,2 2 2.")
@click.option("-o", "--output", default=None, type=click.Path(file_okay=False),
              help="Output folder (default: reports/sweep).")
@click.option("--workers", type=int, default=None,
              help="Process workers of the local Dask cluster (default: one per core).")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
              help="Run on this Dask cluster instead of a local one (its workers need "
                   "phongkit and must see the output folder and the scene files).")
@comparison_options
def sweep_command(scenes: tuple[str, ...], params: tuple[str, ...], output: str | None,
                  workers: int | None, scheduler: str | None, **options: object) -> None:
    """Compare every SCENE at every point of a parameter grid, on Dask.

    Writes OUTPUT/SCENE/NAME=VALUE,.../ (the point's EXRs, metrics.json and report page),
    OUTPUT/sweep.csv (one row per point, rewritten as points finish) and OUTPUT/index.html
    (plots against each parameter, links to the points). Run it again to resume: points
    already finished with the same settings are skipped. --json prints the rows. Exit 0
    ok; 1 a point's validation failed; 2 bad input or a point that failed (the others are
    kept); 130 interrupted (the finished points are kept).
    """
    import json

    from .scenes import check_spp
    from .sweep import DEFAULT_OUT_DIR, SweepInterrupted, parse_param, sweep

    progress = TerminalProgress(quiet=bool(options["quiet"]) or bool(options["as_json"]))
    _route_warnings(progress)
    check_comparison_options(options)
    grid: dict[str, list] = {}
    for text in params:
        name, values = parse_param(text)
        if name in grid:
            raise PhongkitError(f"--param {name} is given twice; give all its values in one "
                                f"--param, e.g. {name}=1,2,3")
        grid[name] = values
    if workers is not None:
        check_spp(workers, "--workers")
    if workers is not None and scheduler is not None:
        raise PhongkitError("--workers sizes the local cluster; with --scheduler the "
                            "cluster's own workers run the points: drop --workers")
    out = Path(output or DEFAULT_OUT_DIR)
    cache = _cache_from_options(options["no_cache"], options["cache_dir"])
    try:
        with _sigterm_as_interrupt():
            rows = sweep(list(scenes), grid, spp=options["spp"],
                         global_spp=options["global_spp"], noise=options["noise"],
                         seed=options["seed"], res=options["res"], variant=options["variant"],
                         materials=options["materials"], workers=workers, scheduler=scheduler,
                         out_dir=out, cache=cache, progress=progress)
    except SweepInterrupted as e:
        fail(f"interrupted; {len(e.rows)} of {e.total} points are finished and kept in "
             f"{e.out_dir}/sweep.csv; run the same command again to do the rest",
             EXIT_INTERRUPTED)
    failed = [row for row in rows if "error" in row]
    if options["as_json"]:
        click.echo(json.dumps(rows, indent=2))
    elif not options["quiet"]:
        click.echo(f"{len(rows) - len(failed)} of {len(rows)} points in {out}/sweep.csv")
    click.echo((out / "index.html").resolve().as_uri())
    if failed:
        raise PhongkitError(f"{len(failed)} of {len(rows)} points failed (first: "
                            f"{failed[0]['point']}: {failed[0]['error']}); the others are "
                            f"kept in {out}/sweep.csv")
    if any(row.get("validation.local_shadowed_vs_direct.passed") is False for row in rows):
        progress.warn("validation failed at some points: local_shadowed does not match "
                      "Mitsuba's direct illumination (see sweep.csv)")
        sys.exit(EXIT_OVER_THRESHOLD)


class _sigterm_as_interrupt:
    """SIGTERM stops a sweep the way Ctrl-C does (finished points kept, cluster closed)."""

    def __enter__(self) -> None:
        import signal

        def interrupt(signum, frame):  # noqa: ANN001 - signal's own signature
            raise KeyboardInterrupt

        self.previous = signal.signal(signal.SIGTERM, interrupt)

    def __exit__(self, *exc: object) -> None:
        import signal

        signal.signal(signal.SIGTERM, self.previous)


@cli.command("diff")
@click.argument("reference", type=click.Path(dir_okay=False))
@click.argument("test", type=click.Path(dir_okay=False))
@click.option("--metric", default="abs", show_default=True,
              help="abs | rel | relmse (per pixel) or mean_relmse | mae | rmse | psnr | flip "
                   "| delta_e (global); see phongkit.testing.")
@click.option("--fail", type=float, default=None,
              help="Failure threshold (default: the metric's, 1e-6 for abs as idiff).")
@click.option("--failpercent", type=float, default=0.0, show_default=True,
              help="Allow this % of pixels over --fail (per-pixel metrics).")
@click.option("--hardfail", type=float, default=None,
              help="Fail if any pixel's error exceeds this (per-pixel metrics).")
@click.option("--warn", type=float, default=None,
              help="Warning threshold (default: 1e-6 for per-pixel metrics as idiff, none "
                   "for global ones).")
@click.option("--warnpercent", type=float, default=0.0, show_default=True,
              help="Allow this % of pixels over --warn.")
@click.option("--hardwarn", type=float, default=None,
              help="Warn if any pixel's error exceeds this.")
@click.option("-o", "--output", type=click.Path(file_okay=False), default=None,
              help="Write actual.exr, reference.exr and difference.exr into this folder.")
def diff_command(reference: str, test: str, metric: str, fail: float | None,
                 failpercent: float, hardfail: float | None, warn: float | None,
                 warnpercent: float, hardwarn: float | None, output: str | None) -> None:
    """Compare TEST.exr with REFERENCE.exr: print the metrics and a verdict.

    Exit codes as OpenImageIO idiff: 0 pass, 1 warning, 2 failure, 3 size or channel
    mismatch, 4 file error (missing, truncated, not an EXR).
    """
    import math

    import numpy as np

    from . import metrics as m
    from . import testing
    from .errors import ExrFileError, ImageMismatchError
    from .exr import read_exr

    try:
        ref_image, test_image = read_exr(reference), read_exr(test)
        name = testing._resolve_metric(metric)
        if warn is None and name in testing.PER_PIXEL_METRICS:
            warn = testing.PER_PIXEL_METRICS["abs"][1]
        result = testing.compare_images(test_image, ref_image, metric=name, fail=fail,
                                        failpercent=failpercent, hardfail=hardfail,
                                        warn=warn, warnpercent=warnpercent,
                                        hardwarn=hardwarn)
    except ExrFileError as e:
        click.echo(f"phongkit: error: {e}", err=True)
        sys.exit(4)
    except ImageMismatchError as e:
        click.echo(f"phongkit: error: {e}", err=True)
        sys.exit(3)

    height, width = result.actual.shape[:2]
    click.echo(f"reference {reference}\ntest      {test}\n{width}x{height} pixels")
    a, r = result.actual, result.reference
    if result.n_nonfinite:
        click.echo(f"  {result.n_nonfinite} pixels are NaN or infinite: metrics undefined")
    else:
        s = m.summary(a, r)
        psnr = "inf (identical)" if s["psnr_db"] is None else f"{s['psnr_db']:.2f} dB"
        diff = np.abs(a - r).max(axis=2)
        y, x = np.unravel_index(int(np.argmax(diff)), diff.shape)
        rows = [("relMSE", f"{s['relmse']:.6g}   (eps {m.RELMSE_EPS:g})"),
                ("MAE", f"{s['mae']:.6g}"), ("RMSE", f"{s['rmse']:.6g}"),
                ("PSNR", f"{psnr}   (sRGB-encoded, clamped)"),
                ("FLIP", f"{s['flip']:.6g}   (HDR, mean)"),
                ("CIEDE2000", f"{s['delta_e2000_mean']:.4g} mean, "
                              f"{s['delta_e2000_p95']:.4g} p95"),
                ("max |a-r|", f"{float(diff[y, x]):.6g} at (x={x}, y={y})")]
        for label, value in rows:
            click.echo(f"  {label:<10} {value}")
    if result.kind == "per-pixel":
        click.echo(f"  {result.n_over_fail} of {result.n_pixels} pixels "
                   f"({result.percent_over_fail:.3g} %) have {result.metric} error > fail "
                   f"{result.fail:.4g}")
    elif not math.isnan(result.value):
        click.echo(f"  {result.metric} = {result.value:.6g} (fail threshold {result.fail:.4g})")
    if result.verdict != "ok":
        click.echo(f"  {result.worst_pixel_text()}")
    for reason in result.reasons if result.verdict != "ok" else ():
        click.echo(f"  {reason}")
    if output is not None:
        files = testing.write_difference_images(result, output)
        click.echo(f"  wrote {', '.join(p.name for p in files.values())} in {output}")
    verdict = {"ok": "PASS", "warning": "WARNING", "failure": "FAILURE"}[result.verdict]
    click.echo(verdict)
    sys.exit({"ok": 0, "warning": 1, "failure": 2}[result.verdict])


def main(argv: list[str] | None = None) -> None:
    """Entry point: turns every user-fixable problem into one line and exit code 2."""
    try:
        cli.main(args=argv, prog_name="phongkit", standalone_mode=False)
    except _NO_ARGS_IS_HELP:
        sys.exit(EXIT_OK)
    except click.UsageError as e:
        command = e.ctx.command_path if e.ctx else "phongkit"
        fail(f"{e.format_message().rstrip('.')}; see {command} --help")
    except click.Abort:
        fail("interrupted; nothing was written", EXIT_INTERRUPTED)
    except click.exceptions.Exit as e:
        sys.exit(e.exit_code)
    except PhongkitError as e:
        fail(str(e))
    except KeyboardInterrupt:
        fail("interrupted; nothing was written", EXIT_INTERRUPTED)
    except OSError as e:
        fail(f"{e.strerror or e}: {e.filename or ''}".rstrip(": "))
    sys.exit(EXIT_OK)


if __name__ == "__main__":
    main()
