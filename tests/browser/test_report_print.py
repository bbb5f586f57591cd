"""The report printed to PDF from a laptop's and a desktop's window: every figure fits the
printable width of A4, and every bearing's marker (every box, every point) is inside its plot."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Browser, Page

from tests.browser.helpers import LiveServer, save_report

pytestmark = pytest.mark.browser

MM_PX = 96 / 25.4
PRINTABLE_WIDTH_PX = (210 - 2 * 12) * MM_PX  # A4 less report.css's @page margins: 703 px
FIGURES = ("box", "shift", "feature", "roc")

# Every data point of every trace in pixels of its plot area (Plotly's own axis maps),
# with the plot area's size; markers with no value (null) are skipped.
POINTS_JS = """(sel) => {
  const gd = document.querySelector(sel);
  const out = {svg: gd.querySelector('.main-svg').getBoundingClientRect().width, points: []};
  gd._fullData.forEach((t, i) => {
    const xa = gd._fullLayout[(t.xaxis || 'x').replace('x', 'xaxis')];
    const ya = gd._fullLayout[(t.yaxis || 'y').replace('y', 'yaxis')];
    const xs = t.x || [], ys = t.y || [];
    for (let k = 0; k < Math.max(xs.length, ys.length); k++) {
      const x = xs[k], y = ys[k];
      if (x === null || y === null || x === undefined || y === undefined) continue;
      out.points.push({trace: t.name || String(i), px: xa.l2p(xa.d2l(x)), py: ya.l2p(ya.d2l(y)),
                       w: xa._length, h: ya._length, left: xa._offset, top: ya._offset});
    }
  });
  return out;
}"""


def _figure_report(page: Page, selector: str) -> dict[str, Any]:
    page.wait_for_function(
        "(sel) => { const d = document.querySelector(sel); return d && d._fullLayout; }",
        arg=selector,
        timeout=20_000,
    )
    report: dict[str, Any] = page.evaluate(POINTS_JS, selector)
    return report


@pytest.mark.parametrize("width", [1366, 1920])
def test_report_prints_every_figure_whole(
    page: Page,
    browser: Browser,
    live_server: LiveServer,
    tmp_path: Path,
    artifacts: Path,
    width: int,
) -> None:
    report = save_report(page, live_server, tmp_path / "report.html")
    context = browser.new_context(viewport={"width": width, "height": 1000})
    printing = context.new_page()
    printing.goto(report.as_uri())
    printing.emulate_media(media="print")
    names = [n for n in FIGURES if printing.locator(f"#report-{n}").count()]
    assert names[:3] == ["box", "shift", "feature"]
    measured = {}
    for name in names:
        fig = _figure_report(printing, f"#report-{name}")
        measured[name] = round(fig["svg"])
        assert fig["svg"] <= PRINTABLE_WIDTH_PX, (name, fig["svg"], PRINTABLE_WIDTH_PX)
        outside = [
            p
            for p in fig["points"]
            if not (-0.5 <= p["px"] <= p["w"] + 0.5 and -0.5 <= p["py"] <= p["h"] + 0.5)
        ]
        assert not outside, (name, outside[:5])
        assert all(p["left"] + p["w"] <= fig["svg"] for p in fig["points"]), name
    # Every bearing with an R is a marker of the R chart.
    results = page.request.get(f"{live_server.url}/api/v1/lots/{live_server.lot_code}/results")
    with_r = [b for b in results.json()["bearings"] if b["ratio"] is not None]
    feature = _figure_report(printing, "#report-feature")
    serial_points = {
        (p["trace"], round(p["px"], 3)) for p in feature["points"] if p["trace"] != "threshold"
    }
    assert len(serial_points) >= len(with_r)
    printing.locator("#figures").screenshot(path=str(artifacts / f"report-print-{width}px.png"))
    pdf = artifacts / f"report-{width}px.pdf"
    printing.pdf(path=str(pdf), format="A4", print_background=True)
    assert pdf.stat().st_size > 50_000
    print(
        f"\nprint at {width} px: figure widths {measured} px, printable {PRINTABLE_WIDTH_PX:.0f} px"
    )
    context.close()
