"""The ``phongkit`` command line.

Exit codes: 0 ok, 1 a comparison over its threshold, 2 bad input or usage (one
line on stderr starting ``phongkit: error:``), 130 interrupted. ``phongkit
diff`` follows idiff's codes instead. Nothing is half-written: every file is
written to a temporary name and renamed into place.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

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
              help="local | local_shadowed | direct | global")
@click.option("--spp", type=int, default=None, help="Samples per pixel (default: the scene's).")
@click.option("--seed", type=int, default=0, show_default=True, help="Sampler seed.")
@click.option("--res", default=None, metavar="WxH", help="Resolution, e.g. 128 or 320x240.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output EXR (default: SCENE_TECHNIQUE.exr).")
@click.option("--variant", default=None, help="Mitsuba variant (default: cuda, else llvm).")
def render_command(scene: str, technique: str, spp: int | None, seed: int, res: str | None,
                   output: str | None, variant: str | None) -> None:
    """Render SCENE with one TECHNIQUE and write a float32 EXR."""
    from .render import TECHNIQUES, render
    from .scenes import check_spp, load_scene

    if technique not in TECHNIQUES:
        raise PhongkitError(f"unknown technique {technique!r}; use one of "
                            f"{', '.join(TECHNIQUES)}")
    if spp is not None:
        check_spp(spp)
    resolution = _resolution(res)
    out = Path(output) if output else Path(f"{Path(scene).stem}_{technique}.exr")
    _check_writable(out)
    loaded = load_scene(scene, res=resolution, variant=variant)
    image = render(loaded, technique, spp=spp, seed=seed)
    written = image.save(out)
    click.echo(f"{written}  ({technique}, {image.resolution[0]}x{image.resolution[1]}, "
               f"{image.spp} spp, {image.time_s:.2f} s)")


def _check_writable(path: Path) -> None:
    """Fail before rendering if the output cannot be written."""
    parent = path.parent if str(path.parent) else Path(".")
    existing = parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise PhongkitError(f"cannot write {path}: {existing} is not a folder; "
                            "choose another output path")
    if not os.access(existing, os.W_OK):
        raise PhongkitError(f"cannot write {path}: {existing} is not writable; "
                            "choose another output path")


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
