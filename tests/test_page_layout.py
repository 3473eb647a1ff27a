"""The report page's layout: no two pieces of text overlap at common window widths.

Every visible text node of the page (tables, captions, colour-bar ticks, the live panel)
is measured line by line with ``Range.getClientRects`` in a real browser (Playwright
driving the system chromium; skipped without it), and no two of those boxes may
intersect by more than a pixel either way."""

from __future__ import annotations

from pathlib import Path

import pytest

import phongkit as pk
from phongkit.report import write_report

WIDTHS = (1024, 1400, 1920)

#: Every line box of every visible text node, and the pairs that intersect.
TEXT_OVERLAPS = """() => {
  const boxes = [];
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let node = walker.nextNode(); node; node = walker.nextNode()) {
    if (!node.textContent.trim()) continue;
    const parent = node.parentElement;
    if (parent.closest("script, style, noscript, [hidden]")) continue;
    const style = getComputedStyle(parent);
    if (style.visibility === "hidden" || style.display === "none") continue;
    const range = document.createRange();
    range.selectNodeContents(node);
    for (const r of range.getClientRects()) {
      if (r.width < 0.5 || r.height < 0.5) continue;
      boxes.push({ text: node.textContent.trim().slice(0, 50),
                   x0: r.left + scrollX, y0: r.top + scrollY,
                   x1: r.right + scrollX, y1: r.bottom + scrollY });
    }
  }
  const overlaps = [];
  for (let i = 0; i < boxes.length; i++) {
    for (let j = i + 1; j < boxes.length; j++) {
      const a = boxes[i], b = boxes[j];
      const w = Math.min(a.x1, b.x1) - Math.max(a.x0, b.x0);
      const h = Math.min(a.y1, b.y1) - Math.max(a.y0, b.y0);
      if (w > 1 && h > 1) overlaps.push(`${JSON.stringify(a.text)} / ${JSON.stringify(b.text)}`);
    }
  }
  return { boxes: boxes.length, overlaps };
}"""


# (the browser fixture: conftest.py)


@pytest.fixture(scope="module")
def scene_page(tmp_path_factory):
    comparison = pk.compare(pk.load_scene("cornell_box", res=16), spp=2, global_spp=4)
    return write_report([comparison], tmp_path_factory.mktemp("layout") / "report")


def measure_page(browser, path: Path, width: int, script: str) -> dict:  # noqa: ANN001
    """``script``'s result on the page at ``path`` in a window ``width`` px wide, once its
    live panel is ready."""
    context = browser.new_context(viewport={"width": width, "height": 900})
    try:
        page = context.new_page()
        page.goto(path.resolve().as_uri())
        page.wait_for_selector("#live[data-live='ready']", timeout=30_000)
        return page.evaluate(script)
    finally:
        context.close()


@pytest.mark.browser
@pytest.mark.parametrize("width", WIDTHS)
def test_no_text_overlaps_on_the_scene_page(browser, scene_page, width):
    found = measure_page(browser, scene_page, width, TEXT_OVERLAPS)
    assert found["boxes"] > 300  # the page's text was measured, not an empty page
    assert found["overlaps"] == [], f"at {width} px: {found['overlaps'][:10]}"


#: Where a page is wider than its window: the outermost elements that reach past it.
TOO_WIDE = """() => {
  const width = document.documentElement.clientWidth, out = [];
  for (const el of document.querySelectorAll("body *")) {
    const r = el.getBoundingClientRect();
    if (r.width === 0 || r.right <= width + 1) continue;
    const parent = el.parentElement;
    if (parent && parent !== document.body && parent.getBoundingClientRect().right > width + 1)
      continue;  // its parent is reported
    out.push(`${el.tagName.toLowerCase()}#${el.id} .${el.className} ends at ${Math.round(r.right)}`);
  }
  return { width, scroll: document.documentElement.scrollWidth, out };
}"""


@pytest.fixture(scope="module")
def nine_lights_page(tmp_path_factory):
    """Nine lights (one named ``other``): the per-light tables at their longest."""
    scene = pk.load_scene(Path(__file__).parent / "corpus" / "lights_nine_with_other.xml",
                          res=16)
    comparison = pk.compare(scene, spp=2, global_spp=4)
    return write_report([comparison], tmp_path_factory.mktemp("nine") / "report")


@pytest.mark.browser
@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("which", ["scene_page", "nine_lights_page"])
def test_no_page_is_wider_than_its_window(browser, request, which, width):
    """Nothing scrolls the page sideways (a table's nowrap cell once widened it)."""
    found = measure_page(browser, request.getfixturevalue(which), width, TOO_WIDE)
    assert found["scroll"] <= found["width"], f"at {width} px: {found['out'][:5]}"
