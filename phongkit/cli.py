"""The ``phongkit`` command line.

Exit codes: 0 ok, 1 a comparison over its threshold, 2 bad input or usage (one
line on stderr starting ``phongkit: error:``), 130 interrupted (Ctrl-C), 143
terminated (SIGTERM). ``phongkit diff`` follows idiff's codes instead (its file and
usage errors are 4). Nothing is half-written: every file is written to a temporary
name and renamed into place, a tree of files from a staging folder; the output is
checked before the first render. Results go to stdout (``--json``: nothing else),
progress, warnings and Mitsuba's log to stderr.

Nothing heavy is imported before :func:`main` has installed its signal handlers:
Ctrl-C while Mitsuba loads is an interruption like any other.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import click

from . import interrupts, metric_registry
from .errors import PhongkitError

EXIT_OK, EXIT_OVER_THRESHOLD, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
#: ``phongkit diff``'s codes (OpenImageIO idiff).
DIFF_EXIT = {"ok": 0, "warning": 1, "failure": 2, "mismatch": 3, "file": 4}


def fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    """Print one ``phongkit: error:`` line and exit."""
    click.echo(f"phongkit: error: {message}", err=True)
    sys.exit(code)


def _resolution(value: str | None) -> tuple[int, int] | None:
    from .scenes import parse_resolution

    return None if value is None else parse_resolution(value)


def scene_parameters(defines: tuple[str, ...]) -> dict[str, str]:
    """``-D NAME=VALUE`` options (Mitsuba's convention) -> the scene's parameters."""
    params: dict[str, str] = {}
    for text in defines:
        name, equals, value = text.partition("=")
        name = name.strip()
        if not equals or not name:
            raise PhongkitError(f"-D {text} is not NAME=VALUE; give e.g. -D spp=16")
        if name in params:
            raise PhongkitError(f"-D {name} is given twice; give each parameter once")
        params[name] = value
    return params


#: The options that set the scene's parameters and pick its sensor (every command that
#: renders has them).
DEFINE_OPTION = click.option(
    "-D", "--define", "define", multiple=True, metavar="NAME=VALUE",
    help="Set the scene's parameter $NAME (a <default>, or one it has no default for), "
         "as Mitsuba's -D. Repeat for several.")
SENSOR_OPTION = click.option(
    "--sensor", type=int, default=0, show_default=True,
    help="Which of the scene's sensors renders (its index, in file order).")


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


# ----------------------------------------------------------------------
#  Messages: progress, warnings and Mitsuba's log on stderr
# ----------------------------------------------------------------------

class TerminalProgress:
    """The progress/log facility the CLI hands down: one updating line on stderr."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet
        self.interactive = sys.stderr.isatty()
        #: With several scenes, every progress line names its scene.
        self.scene = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.quiet:
            return
        stage = f"{self.scene}: {stage}" if self.scene else stage
        bar = "#" * int(20 * done / max(total, 1))
        line = f"  {stage:<34} [{bar:<20}] {done}/{total}"
        if self.interactive:
            click.echo("\r" + line + ("\n" if done >= total else ""), err=True, nl=False)
        elif done >= total:
            click.echo(line, err=True)

    def warn(self, message: str) -> None:
        click.echo(f"phongkit: warning: {message}", err=True)


def _route_messages(progress: TerminalProgress) -> None:
    """phongkit's warnings become one 'phongkit: warning:' line each; Mitsuba's log goes
    to stderr (it would print on stdout, into --json output)."""
    import warnings

    from . import backend
    from .errors import PhongkitWarning

    def show(message, category, *args, **kwargs):  # noqa: ANN001 - warnings' own signature
        if issubclass(category, PhongkitWarning):
            progress.warn(str(message))

    warnings.showwarning = show
    warnings.simplefilter("always", PhongkitWarning)
    backend.send_log_to(lambda line: click.echo(line, err=True))


# ----------------------------------------------------------------------
#  render
# ----------------------------------------------------------------------

class TechniqueChoice(click.Choice):
    """``-t``'s choices: the techniques registered when the command runs (the registry,
    :mod:`phongkit.techniques`, needs no Mitsuba)."""

    def __init__(self) -> None:
        super().__init__([])

    @property
    def choices(self) -> tuple[str, ...]:  # type: ignore[override]
        from .techniques import TECHNIQUES

        return tuple(TECHNIQUES)

    @choices.setter
    def choices(self, value: object) -> None:  # click's __init__ sets it; the registry rules
        pass

    def get_missing_message(self, param: click.Parameter,
                            ctx: click.Context | None) -> str:
        return "Choose one of " + ", ".join(self.choices)  # one line, as every error

    def convert(self, value: object, param: click.Parameter | None,
                ctx: click.Context | None) -> object:
        from .techniques import TECHNIQUES, get

        if value in TECHNIQUES:
            return value
        try:
            get(value)  # type: ignore[arg-type]
        except PhongkitError as e:
            self.fail(str(e), param, ctx)
        return value


class TechniqueOption(click.Option):
    """``-t``: its help lists every registered technique with its help line."""

    @property
    def help(self) -> str:  # type: ignore[override]
        from .techniques import help_text

        return "What renders the image: " + help_text() + "."

    @help.setter
    def help(self, value: object) -> None:
        pass


class MaxDepthOption(click.Option):
    """``--max-depth``: its help names the techniques that trace paths."""

    @property
    def help(self) -> str:  # type: ignore[override]
        return f"Longest path of {_path_techniques('or')} (-1: no limit)."

    @help.setter
    def help(self, value: object) -> None:
        pass


def _path_techniques(last: str = "and") -> str:
    """The techniques that take ``max_depth``, as a list in words."""
    from .techniques import TECHNIQUES

    names = [t.name for t in TECHNIQUES.values() if t.has_paths]
    return ", ".join(names[:-1]) + f" {last} " + names[-1] if len(names) > 1 else names[0]


@cli.command("render")
@click.argument("scene")
@click.option("-t", "--technique", required=True, type=TechniqueChoice(), cls=TechniqueOption)
@click.option("--max-depth", type=int, default=None, cls=MaxDepthOption)
@click.option("--spp", type=int, default=None, help="Samples per pixel (default: the scene's).")
@click.option("--seed", type=int, default=0, show_default=True, help="Sampler seed.")
@click.option("--res", default=None, metavar="WxH", help="Resolution, e.g. 128 or 320x240.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output EXR (default: SCENE_TECHNIQUE.exr).")
@click.option("--variant", default=None, help="Mitsuba variant (default: cuda, else llvm).")
@click.option("--materials", type=click.Choice(["original", "phong"]), default="original",
              show_default=True, help="Keep the scene's BSDFs or use Phong stand-ins.")
@click.option("--shading", type=click.Choice(["flat", "gouraud", "phong"]), default=None,
              help="-t raster: per face, per vertex or per fragment (default: phong).")
@click.option("--shadows", is_flag=True, help="-t raster: shadow maps.")
@click.option("--tessellation", type=int, default=None,
              help="-t raster: segments around a sphere, disk or cylinder (default: 64).")
@click.option("--shadow-map", type=int, default=None,
              help="-t raster: texels a side of each shadow-map face (default: 1024).")
@click.option("--shader", type=click.Path(dir_okay=False), default=None,
              help="-t raster: your GLSL fragment shader, graded against local_phong.")
@DEFINE_OPTION
@SENSOR_OPTION
def render_command(scene: str, technique: str, max_depth: int | None, spp: int | None,
                   seed: int, res: str | None, output: str | None, variant: str | None,
                   materials: str, define: tuple[str, ...], sensor: int,
                   **raster_options: object) -> None:
    """Render SCENE with one TECHNIQUE and write a float32 EXR.

    `-t global` is light_paths (its channels as EXR layers, its variance from second
    moments); `-t path` is Mitsuba's own path tracer, bitwise the same image at the same
    seed and spp. `-t raster` draws the scene with OpenGL shaders and checks the frame
    against a pixel-centre local_phong render (exit 1 when the check fails).
    """
    from . import backend, techniques
    from .arguments import check_seed, check_spp
    from .files import check_output_tree
    from .rendering import render
    from .scenes import load_scene

    given = {k: v for k, v in raster_options.items() if v not in (None, False)}
    if technique == "raster":
        if max_depth is not None or spp is not None:
            raise PhongkitError("-t raster draws one deterministic frame: it takes no "
                                "--max-depth or --spp")
        _render_raster(scene, res, output, given, variant=variant, materials=materials,
                       sensor=sensor, params=scene_parameters(define))
        return
    if given:
        raise PhongkitError(f"--{', --'.join(k.replace('_', '-') for k in given)}: options "
                            f"of -t raster only, not of -t {technique}")
    options = {}
    if max_depth is not None:
        if not techniques.get(technique).has_paths:
            raise PhongkitError(f"--max-depth applies to {_path_techniques()}, not "
                                f"{technique}: it traces no paths")
        if max_depth < -1:
            raise PhongkitError(f"--max-depth must be -1 (no limit) or >= 0, got {max_depth}")
        options["max_depth"] = max_depth
    spp = None if spp is None else check_spp(spp, "--spp")
    check_seed(seed, "--seed")
    resolution = _resolution(res)
    out = Path(output) if output else Path(f"{Path(scene).stem}_{technique}.exr")
    check_output_tree(out.parent, [out.name])
    _route_messages(TerminalProgress())
    loaded = load_scene(scene, res=resolution, variant=variant, materials=materials,
                        sensor=sensor, params=scene_parameters(define))
    image = render(loaded, technique, spp=spp, seed=seed, options=options)
    backend.after_render()  # Ctrl-C in Mitsuba's render: a partial image
    written = image.save(out)
    click.echo(f"{written}  ({technique}, {image.resolution[0]}x{image.resolution[1]}, "
               f"{image.spp} spp, {image.time_s:.2f} s)")


def _render_raster(scene: str, res: str | None, output: str | None, options: dict,
                   **load: object) -> None:
    """-t raster: draw, validate, write; exit 1 when the frame fails its validation.
    ``load``: load_scene's keywords (variant, materials, sensor, params)."""
    from .files import check_output_tree
    from .raster.context import gl_context
    from .raster.frontend import DEFAULTS, check_options
    from .rendering import render
    from .scenes import load_scene

    check_options(*({**DEFAULTS, **options}[k] for k in ("shading", "shadows", "tessellation",
                                                         "shadow_map")))
    resolution = _resolution(res)
    out = Path(output) if output else Path(f"{Path(scene).stem}_raster.exr")
    check_output_tree(out.parent, [out.name])
    _route_messages(TerminalProgress())
    gl_context()  # no EGL here: one line with the fix, before the scene loads
    loaded = load_scene(scene, res=resolution, **load)
    if "shader" in options:  # a user's shader, graded: phongkit diff's verdict and code
        from .raster.user_shader import check_shader

        if options.get("shading", "phong") != "phong":
            raise PhongkitError("--shader is a fragment shader: it runs with --shading "
                                "phong (per fragment)")
        options = {k: v for k, v in options.items() if k != "shading"}
        diff_dir = out.with_name(out.stem + "_diff")
        check = check_shader(loaded, options.pop("shader"), output_dir=diff_dir, **options)
        written = check.image.save(out)
        click.echo(f"{written}  (raster, your shader, {check.image.resolution[0]}x"
                   f"{check.image.resolution[1]})")
        click.echo(check.verdict)
        sys.exit(check.exit_code)
    image = render(loaded, "raster", **options)
    written = image.save(out)
    click.echo(f"{written}  (raster, {image.extra['raster_shading']} shading, "
               f"{image.resolution[0]}x{image.resolution[1]}, "
               f"{image.extra['raster_frame_ms']:.2f} ms a frame)")
    for line in _raster_lines(image.validation):
        click.echo(f"  {line}")
    if image.validation.get("passed") is False:
        sys.exit(EXIT_OVER_THRESHOLD)


def _raster_lines(report: dict) -> Iterator[str]:
    """A raster frame's validation report in words."""
    def fmt(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.3g}"

    verdict = {True: "PASS", False: "FAIL", None: "not judged"}[report.get("passed")]
    yield (f"vs {report['reference']}: {verdict}"
           + (f" ({report['reason']})" if report.get("reason") else ""))
    yield (f"max relative error on {report['interior_pixels']} interior pixels: meshes "
           f"{fmt(report['max_rel_error_meshes'])} (tolerance {report['tolerance']:g}), "
           f"tessellated shapes {fmt(report['max_rel_error_tessellated'])} at "
           f"{report['tessellation']} segments")
    shadows = report["shadows"]
    if shadows.get("checked"):
        agreement = shadows["agreement"]
        yield (f"shadow map {shadows['shadow_map']}^2 vs shadow rays: "
               f"{fmt(None if agreement is None else 100 * agreement)} % of "
               f"{shadows['lit_pixel_lights']} lit pixels agree (need "
               f"{100 * shadows['threshold']:g} %)")


# ----------------------------------------------------------------------
#  compare and report
# ----------------------------------------------------------------------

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
        DEFINE_OPTION,
        SENSOR_OPTION,
        click.option("--no-cache", is_flag=True, help="Do not read or write the reference cache."),
        click.option("--cache-dir", default=None, help="Reference cache folder "
                     "(default: $XDG_CACHE_HOME/phongkit)."),
        click.option("--quiet", "-q", is_flag=True, help="No progress display."),
        click.option("--json", "as_json", is_flag=True, help="Print metrics.json to stdout."),
    ]):
        command = option(command)
    return command


#: Options that change nothing on disk: left out of the command that regenerates a report.
_DISPLAY_OPTIONS = ("output", "quiet", "as_json")


def comparison_files(page: bool = False) -> list[str]:
    """What :meth:`Comparison.save` writes into a comparison's folder, and with ``page``
    what its report page adds (the report's own list)."""
    from .comparison import BOUNCES, output_files

    if not page:
        return output_files()
    from .report import page_files

    return output_files() + page_files(BOUNCES)


def check_comparison_options(options: dict) -> None:
    """Every comparison option, before anything is loaded or rendered."""
    from .arguments import CLI_NAMES, check_comparison, check_seed

    check_comparison(spp=options["spp"], global_spp=options["global_spp"],
                     noise=options["noise"], names=CLI_NAMES)
    check_seed(options["seed"], "--seed")
    _resolution(options["res"])
    scene_parameters(options["define"])


def _prepare_output(out: Path, files: list[str]) -> None:
    """Check the whole output tree and clear what killed runs left there."""
    from .files import check_output_tree, clear_stale_staging

    check_output_tree(out, files)
    for folder in {out, *(out / Path(f).parts[0] for f in files if len(Path(f).parts) > 1)}:
        clear_stale_staging(folder)


def run_comparison(scene: str, options: dict, progress: TerminalProgress):  # noqa: ANN201
    """Load SCENE and compare it with the shared options; returns the Comparison."""
    from . import backend
    from .comparison import compare
    from .scenes import load_scene

    cache = _cache_from_options(options["no_cache"], options["cache_dir"])
    loaded = load_scene(scene, res=_resolution(options["res"]), variant=options["variant"],
                        materials=options["materials"], sensor=options["sensor"],
                        params=scene_parameters(options["define"]))
    comparison = compare(loaded, spp=options["spp"], global_spp=options["global_spp"],
                         noise=options["noise"], seed=options["seed"], cache=cache,
                         progress=progress)
    backend.after_render()  # Ctrl-C in one of Mitsuba's renders: partial images
    return comparison


@cli.command("compare")
@click.argument("scene")
@click.option("-o", "--output", default=None, type=click.Path(file_okay=False),
              help="Output folder (default: reports/SCENE).")
@comparison_options
def compare_command(scene: str, output: str | None, **options: object) -> None:
    """Render SCENE locally and globally; write EXRs, terms/ and metrics.json."""
    progress = TerminalProgress(quiet=bool(options["quiet"]) or bool(options["as_json"]))
    out = Path(output) if output else Path("reports") / Path(scene).stem
    check_comparison_options(options)
    _prepare_output(out, comparison_files())
    _route_messages(progress)
    comparison = run_comparison(scene, options, progress)
    comparison.save(out)
    if options["as_json"]:
        click.echo(comparison.to_json().rstrip("\n"))
    elif not options["quiet"]:
        _print_summary(comparison.metrics, out)
    if comparison.validation_passed is False:
        progress.warn("validation failed: " + _failed_validations(comparison.metrics)
                      + " (see metrics.json)")
        sys.exit(EXIT_OVER_THRESHOLD)


def _failed_validations(m: dict) -> str:
    from .report import VALIDATION_TITLES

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
    from .report import VALIDATION_TITLES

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

    Writes OUTPUT/SCENE/index.html beside the comparison's EXRs and metrics.json as soon
    as that scene is done, and with several scenes OUTPUT/index.html listing the pages
    that exist. Exit 0 ok; 1 a scene's validation failed; 2 bad input: an unwritable
    folder, or a scene that failed to load or compare (the other scenes still get their
    pages; the index lists it).
    """
    from .arguments import command_line
    from .report import ReportWriter
    from .scenes import DEFAULT_SCENE

    scenes = scenes or (DEFAULT_SCENE,)
    progress = TerminalProgress(quiet=bool(options["quiet"]) or bool(options["as_json"]))
    out = Path(output)
    check_comparison_options(options)
    files = comparison_files(page=True)
    _prepare_output(out, ["index.html", *(f"{Path(s).stem}/{f}" for s in scenes
                                          for f in files)])
    _route_messages(progress)
    writer = ReportWriter(out, n_scenes=len(scenes), command=command_line(
        "report", scenes, {"o": output, **_changed_options(click.get_current_context())}))
    for scene in scenes:
        progress.scene = Path(scene).stem if len(scenes) > 1 else ""
        try:
            writer.add(run_comparison(scene, options, progress))
        except PhongkitError as e:
            if len(scenes) == 1:
                raise
            writer.failed(scene, str(e))
            progress.warn(f"{scene}: {e}")
    progress.scene = ""
    _finish_report(writer, scenes, options, out, progress)


def _changed_options(ctx: click.Context) -> dict[str, object]:
    """The options given with other values than their defaults (display-only ones left
    out): what the command that regenerates the pages must repeat."""
    return {param.name: ctx.params[param.name] for param in ctx.command.params
            if isinstance(param, click.Option) and param.name not in _DISPLAY_OPTIONS
            and ctx.params.get(param.name) not in (None, False, param.default)}


def _finish_report(writer: object, scenes: tuple[str, ...], options: dict, out: Path,
                   progress: TerminalProgress) -> None:
    """Print the results (or the JSON), then the exit status the scenes earned."""
    comparisons, failures = writer.comparisons, writer.failures
    if not comparisons:
        messages = set(failures.values())
        raise PhongkitError(messages.pop() if len(messages) == 1 else "no scene could be "
                            "compared: " + "; ".join(f"{s}: {e}" for s, e in failures.items()))
    if options["as_json"]:
        from .comparison import metrics_json

        metrics = [c.metrics for c in comparisons]
        click.echo(metrics_json(metrics[0] if len(scenes) == 1 else metrics).rstrip("\n"))
    else:
        if not options["quiet"]:
            for comparison, page in zip(comparisons, writer.pages):
                _print_summary(comparison.metrics, page.parent)
        click.echo(writer.page.resolve().as_uri())
    if failures:
        raise PhongkitError(f"{len(failures)} of {len(scenes)} scenes failed "
                            f"({', '.join(failures)}); the others' pages and the errors are "
                            f"on {writer.page.resolve().as_uri()}")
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
@click.option("--no-pages", is_flag=True,
              help="Write no report page per point (metrics.json and the EXRs only).")
@comparison_options
def sweep_command(scenes: tuple[str, ...], params: tuple[str, ...], output: str | None,
                  workers: int | None, scheduler: str | None, no_pages: bool,
                  **options: object) -> None:
    """Compare every SCENE at every point of a parameter grid, on Dask.

    Writes OUTPUT/SCENE/NAME=VALUE,.../ (the point's EXRs, metrics.json and report page),
    OUTPUT/sweep.csv (one row per point, rewritten as points finish) and OUTPUT/index.html
    (plots against each parameter, links to the points). Run it again to resume: points
    already finished with the same settings are skipped. --json prints the rows. Exit 0
    ok; 1 a point's validation failed; 2 bad input or a point that failed (the others are
    kept); 130 interrupted, 143 terminated (the finished points are kept).
    """
    import json

    from .sweeps import CLI_NAMES, DEFAULT_OUT_DIR, SweepInterrupted, parse_param, sweep

    progress = TerminalProgress(quiet=bool(options["quiet"]) or bool(options["as_json"]))
    _route_messages(progress)
    check_comparison_options(options)
    grid: dict[str, list] = {}
    for text in params:
        name, values = parse_param(text)
        if name in grid:
            raise PhongkitError(f"--param {name} is given twice; give all its values in one "
                                f"--param, e.g. {name}=1,2,3")
        grid[name] = values
    grid.update(_fixed_sweep_parameters(options, grid))
    out = Path(output or DEFAULT_OUT_DIR)
    cache = _cache_from_options(options["no_cache"], options["cache_dir"])
    try:
        rows = sweep(list(scenes), grid, spp=options["spp"],
                     global_spp=options["global_spp"], noise=options["noise"],
                     seed=options["seed"], res=options["res"], variant=options["variant"],
                     materials=options["materials"], workers=workers, scheduler=scheduler,
                     out_dir=out, cache=cache, pages=not no_pages, progress=progress,
                     names=CLI_NAMES)
    except SweepInterrupted as e:
        interrupts.stop_listening()
        terminated = isinstance(e.signal, interrupts.Terminated)
        fail(f"{'terminated' if terminated else 'interrupted'}; {len(e.rows)} of {e.total} "
             f"points are finished and kept in {e.out_dir}/sweep.csv; run the same command "
             "again to do the rest", EXIT_TERMINATED if terminated else EXIT_INTERRUPTED)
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
    failed = [row["point"] for row in rows if row.get("validation_passed") is False]
    if failed:  # the verdict compare computed (Comparison.validation_passed)
        progress.warn(f"validation failed at {len(failed)} point(s) (first: {failed[0]}; "
                      "see the validation.* columns of sweep.csv)")
        sys.exit(EXIT_OVER_THRESHOLD)


def _fixed_sweep_parameters(options: dict, grid: dict[str, list]) -> dict[str, list]:
    """-D and --sensor for a sweep: one-value parameters of every point (the sweep loads
    each point's scene with its parameters as load_scene's keywords)."""
    from .scenes import LOAD_KEYWORDS

    fixed: dict[str, list] = {}
    for name, value in scene_parameters(options["define"]).items():
        if name in LOAD_KEYWORDS:
            raise PhongkitError(f"-D {name}=... cannot reach the scene through a sweep ({name} "
                                f"is one of load_scene's own settings there); give the scene "
                                f"a <default name=\"{name}\"> or rename the parameter")
        fixed[name] = [value]
    if options["sensor"]:
        fixed["sensor"] = [options["sensor"]]
    for name in fixed:
        if name in grid:
            raise PhongkitError(f"{name} is given both as --param and as "
                                f"{'--sensor' if name == 'sensor' else '-D'}; give it once")
    return fixed


# ----------------------------------------------------------------------
#  diff (idiff's exit codes)
# ----------------------------------------------------------------------

class DiffError(PhongkitError):
    """A ``phongkit diff`` problem with its idiff exit code (3 mismatch, 4 file/usage)."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class _MetricChoice(click.Choice):
    """``--metric``'s choices: the metric registry's names and aliases when asked (a
    metric registered after this module was imported is one too)."""

    def __init__(self) -> None:
        super().__init__([], case_sensitive=False)

    choices = property(lambda self: metric_registry.choices(), lambda self, value: None)


class _MetricOption(click.Option):
    """An option whose help lists the registry's metrics when the help is printed."""

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        self.help = (f"{metric_registry.help_text()}; see phongkit.testing (FLIP and "
                     "CIEDE2000 are computed only when asked for).")
        return super().get_help_record(ctx)


@cli.command("diff")
@click.argument("reference")
@click.argument("test")
@click.option("--metric", cls=_MetricOption, type=_MetricChoice(), default="abs",
              show_default=True, metavar="NAME")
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
@click.option("--ignore-extra-layers", is_flag=True,
              help="Ignore layers only one file has (else a channel mismatch, exit 3).")
@click.option("--all-metrics", is_flag=True,
              help="Also print HDR-FLIP and CIEDE2000 (seconds on large images).")
@click.option("-o", "--output", type=click.Path(file_okay=False), default=None,
              help="Write actual.exr, reference.exr and difference.exr into this folder.")
def diff_command(reference: str, test: str, output: str | None, ignore_extra_layers: bool,
                 all_metrics: bool, **tolerances: object) -> None:
    """Compare TEST.exr with REFERENCE.exr: print the metrics and a verdict.

    Every channel both files have is compared (R, G, B by the metric, the others to
    1e-6); NaN matches NaN and inf matches inf, as in idiff. Exit codes as OpenImageIO
    idiff: 0 pass, 1 warning, 2 failure, 3 size or channel mismatch, 4 file or usage
    error (missing, truncated, not an EXR, a folder, an unwritable -o, a bad option).
    """
    from . import testing
    from .errors import ExrFileError, ImageMismatchError
    from .files import check_output_tree

    try:
        if output is not None:
            check_output_tree(output, ["actual.exr", "reference.exr", "difference.exr"])
        result = testing.diff_images(reference, test, testing.Tolerances(**tolerances),
                                     ignore_extra_layers=ignore_extra_layers)
    except ImageMismatchError as e:
        raise DiffError(str(e), DIFF_EXIT["mismatch"]) from None
    except (ExrFileError, PhongkitError) as e:
        raise DiffError(str(e), DIFF_EXIT["file"]) from None
    for line in _diff_lines(result, reference, test, all_metrics):
        click.echo(line)
    if output is not None:
        try:
            files = testing.write_difference_images(result, output)
        except PhongkitError as e:
            raise DiffError(str(e), DIFF_EXIT["file"]) from None
        click.echo(f"  wrote {', '.join(p.name for p in files.values())} in {output}")
    click.echo({"ok": "PASS", "warning": "WARNING", "failure": "FAILURE"}[result.verdict])
    sys.exit(DIFF_EXIT[result.verdict])


def _diff_lines(result: object, reference: str, test: str, all_metrics: bool
                ) -> Iterator[str]:
    """What ``phongkit diff`` prints: the images, the metrics, the verdict's reasons."""
    import math

    import numpy as np

    height, width = result.actual.shape[:2]
    yield f"reference {reference}\ntest      {test}\n{width}x{height} pixels"
    values = result.values(costly=all_metrics)
    if result.n_nonfinite:
        yield f"  {result.n_nonfinite} pixels are NaN or infinite in one image: metrics undefined"
    else:
        diff = result.pair.max_abs_map()
        y, x = np.unravel_index(int(np.argmax(diff)), diff.shape)
        width = max(len(m.label) for m, _ in values)
        for metric, value in values:
            text = "inf (identical)" if value is None else f"{value:.6g}"
            yield f"  {metric.label:<{width}}  {text}   ({metric.formula})"
        yield f"  {'max |a-r|':<{width}}  {float(diff[y, x]):.6g} at (x={x}, y={y})"
    if result.kind == "per-pixel":
        yield (f"  {result.n_over_fail} of {result.n_pixels} pixels "
               f"({result.percent_over_fail:.3g} %) have {result.metric} error > fail "
               f"{result.fail:.4g}")
    elif not math.isnan(result.value):
        yield f"  {result.metric} = {result.value:.6g} (fail threshold {result.fail:.4g})"
    if result.verdict != "ok":
        yield f"  {result.worst_pixel_text()}"
        yield from (f"  {reason}" for reason in result.reasons)


# ----------------------------------------------------------------------
#  main
# ----------------------------------------------------------------------

def _interrupted(error: BaseException) -> None:
    # Finished files (a report's pages of the scenes done) stay; nothing is half-written.
    interrupts.stop_listening()
    if isinstance(error, interrupts.Terminated) or isinstance(error.__cause__,
                                                                interrupts.Terminated):
        fail("terminated; nothing half-written was left behind", EXIT_TERMINATED)
    fail("interrupted; nothing half-written was left behind", EXIT_INTERRUPTED)


def main(argv: list[str] | None = None) -> None:
    """Entry point: turns every user-fixable problem into one line and exit code 2."""
    previous = interrupts.install()
    try:
        _run(sys.argv[1:] if argv is None else list(argv))
    finally:  # a caller that is not a terminal (a test, a notebook) keeps its own handlers
        interrupts.restore(previous)


def _run(args: list[str]) -> None:
    try:
        if not args:  # bare `phongkit`: the help, as `phongkit --help` prints it
            args = ["--help"]
        # What cli.main() does, without its handling of errors (ours is below) and the
        # empty line it prints on Ctrl-C.
        with cli.make_context("phongkit", args) as ctx:
            cli.invoke(ctx)
    except click.exceptions.Exit as e:
        sys.exit(e.exit_code)
    except click.UsageError as e:
        command = e.ctx.command_path if e.ctx else "phongkit"
        code = DIFF_EXIT["file"] if e.ctx and e.ctx.info_name == "diff" else EXIT_BAD_INPUT
        fail(f"{e.format_message().rstrip('.')}; see {command} --help", code)
    except click.Abort as e:  # click's prompts, should a command ever use one
        _interrupted(e)
    except DiffError as e:
        fail(str(e), e.code)
    except PhongkitError as e:
        fail(str(e))
    except KeyboardInterrupt as e:
        _interrupted(e)
    except OSError as e:  # one no command foresaw: name the file and what to check
        where = f" {e.filename}" if e.filename else ""
        fail(f"cannot use{where} ({e.strerror or e}); check the path, its folder and their "
             "permissions")
    except Exception as e:
        interrupt = interrupts.interrupt_in(e)
        if interrupt is None:
            raise  # a bug: its traceback is what a report needs
        _interrupted(interrupt)
    sys.exit(EXIT_OK)


if __name__ == "__main__":
    main()
