"""How long the live report takes to relight a comparison and re-tune its ambient.

    python benchmarks/bench_live_update.py [SCENE] [--res 256] [--updates 11]

Compares SCENE (default cornell_box) at ``--res`` with few samples (only the page's size
matters), writes its report, opens it in the system Chromium (Playwright, headless) and
moves the live controls: each light's intensity, then the ambient, ``--updates`` times in
all. The page times each update itself (``#live[data-update-ms]``: recompose the images
and every number, redraw). Target (issue 12): the fastest update under 100 ms at 256x256,
the fastest because it is what the code costs, without the other processes of a busy
machine. Exit status 1 if it is missed, 2 without Chromium or Playwright.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

import phongkit as pk
from phongkit.report import write_report

TARGET_MS = 100.0


def update_times(page_path: Path, updates: int) -> list[float]:
    """The page's own time (ms) of each of ``updates`` moves of its controls."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium"),
                                             args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 1000})
            page.goto(page_path.resolve().as_uri())
            page.wait_for_selector("#live[data-live='ready']", timeout=60_000)
            lights = page.eval_on_selector_all(
                "#live [data-param^='light.']", "els => els.map(e => e.dataset.param)")
            controls = [*lights, "ambient"]
            values = (2.0, 0.5, 3.0, 1.5, 0.25, 4.0, 1.0, 2.5)
            times = []
            for i in range(updates):
                control = controls[i % len(controls)]
                value = values[i % len(values)] * (0.05 if control == "ambient" else 1.0)
                page.fill(f"#live [data-param='{control}']", str(value))
                times.append(float(page.get_attribute("#live", "data-update-ms")))
            return times
        finally:
            browser.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default="cornell_box")
    parser.add_argument("--res", type=int, default=256)
    parser.add_argument("--updates", type=int, default=11)
    args = parser.parse_args()
    try:
        import playwright  # noqa: F401
    except ImportError:
        print("needs Playwright (pip install playwright) and the system chromium")
        return 2
    if shutil.which("chromium") is None:
        print("needs the system chromium (apt-get install chromium)")
        return 2
    comparison = pk.compare(pk.load_scene(args.scene, res=args.res), spp=1, global_spp=4)
    with tempfile.TemporaryDirectory() as tmp:
        page = write_report([comparison], Path(tmp) / "report")
        times = update_times(page, args.updates)
    fastest = min(times)
    verdict = "ok" if fastest < TARGET_MS else "MISSED"
    print(f"{comparison.scene.name}, {args.res}x{args.res}, {len(times)} updates: fastest "
          f"{fastest:.1f} ms, median {statistics.median(times):.1f} ms, slowest "
          f"{max(times):.1f} ms (target: fastest < {TARGET_MS:g} ms) {verdict}")
    return 0 if fastest < TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
