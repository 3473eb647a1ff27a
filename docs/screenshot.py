"""Make docs/report.png and docs/live.png, the README's screenshots of a real report on the
default scene.

    phongkit report                      # reports/cornell_box/index.html, default settings
    python docs/screenshot.py            # headless chromium -> docs/report.png (< 400 KB)
    python docs/screenshot.py --live --set light.light=1.6 --set shadows=on --click fit-ambient \
        -o docs/live.png                 # the live panel, after moving its controls

A development tool, not part of the package: it needs Debian's chromium and Pillow
(a dependency of matplotlib); ``--live`` drives chromium with Playwright.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parent.parent


def balanced_palette(image: Image.Image, colours: int, tile: int = 64,
                     per_tile: int = 16) -> Image.Image:
    """A palette from the distinct colours of every tile of the image, each counted once."""
    import numpy as np

    pixels = np.asarray(image)
    pool = []
    for y in range(0, pixels.shape[0], tile):
        for x in range(0, pixels.shape[1], tile):
            part = Image.fromarray(pixels[y:y + tile, x:x + tile]).quantize(
                per_tile, method=Image.Quantize.MEDIANCUT)
            palette = np.array(part.getpalette()[:3 * per_tile]).reshape(-1, 3)
            used = np.unique(np.asarray(part))
            pool.append(palette[used[used < len(palette)]])
    distinct = np.unique(np.concatenate(pool), axis=0).astype(np.uint8)
    return Image.fromarray(distinct[None]).quantize(colours, method=Image.Quantize.MEDIANCUT)


def whole_page(page: Path, window: str) -> Image.Image:
    """A screenshot of the page as chromium's --screenshot takes it (no script waits)."""
    profile = tempfile.mkdtemp(prefix="phongkit-chromium-")
    shot = Path(profile) / "shot.png"
    try:
        subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                        "--disable-quic", "--no-first-run", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync", "--hide-scrollbars",
                        f"--user-data-dir={profile}", f"--window-size={window}",
                        f"--screenshot={shot}", page.resolve().as_uri()],
                       check=True, timeout=120, capture_output=True)
        image = Image.open(shot)
        image.load()
        return image
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def live_panel(page: Path, window: str, settings: list[str], clicks: list[str]) -> Image.Image:
    """A screenshot of the page's live panel after setting its controls (PARAM=VALUE, as
    their data-param; on/off for the shadows switch) and clicking its buttons (data-action)."""
    import io

    from playwright.sync_api import sync_playwright

    width, height = (int(v) for v in window.split(","))
    with sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=shutil.which("chromium"), args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--hide-scrollbars"])
        tab = browser.new_page(viewport={"width": width, "height": height})
        tab.goto(page.resolve().as_uri())
        tab.wait_for_selector("#live[data-live='ready']", timeout=60_000)
        for setting in settings:
            param, value = setting.split("=", 1)
            control = f"#live [data-param='{param}']"
            if value in ("on", "off"):
                tab.set_checked(control, value == "on")
            else:
                tab.fill(control, value)
        for action in clicks:
            tab.click(f"#live [data-action='{action}']")
        shot = tab.locator("#live").screenshot()
        browser.close()
    return Image.open(io.BytesIO(shot))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("page", nargs="?", default=ROOT / "reports/cornell_box/index.html",
                        type=Path)
    parser.add_argument("-o", "--output", default=ROOT / "docs/report.png", type=Path)
    parser.add_argument("--window", default="1280,2400", help="browser window W,H")
    parser.add_argument("--crop", type=int, default=1860, help="keep the top N pixels")
    parser.add_argument("--width", type=int, default=1000, help="width of the PNG")
    parser.add_argument("--colours", type=int, default=256, help="palette size")
    parser.add_argument("--live", action="store_true", help="the live panel (Playwright)")
    parser.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                        help="with --live: set a control first (repeatable)")
    parser.add_argument("--click", action="append", default=[], metavar="ACTION",
                        help="with --live: then click a button, e.g. fit-ambient")
    args = parser.parse_args()

    if args.live:
        image = live_panel(args.page, args.window, args.set, args.click)
    else:
        image = whole_page(args.page, args.window)
    image = image.convert("RGB")
    image = image.crop((0, 0, image.width, min(args.crop, image.height)))
    height = round(image.height * args.width / image.width)
    image = image.resize((args.width, height), Image.LANCZOS)
    # A palette PNG keeps it small; a palette drawn from every part of the page (not
    # dominated by the white background) and dithering keep the renders free of bands.
    image = image.quantize(palette=balanced_palette(image, args.colours),
                           dither=Image.Dither.FLOYDSTEINBERG)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    image.save(args.output, optimize=True)
    print(f"{args.output}  {args.width}x{height}  {args.output.stat().st_size // 1024} KB")


if __name__ == "__main__":
    main()
