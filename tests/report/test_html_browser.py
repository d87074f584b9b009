"""report.html in a real headless Chromium: no console errors, the 3-D view draws and reacts.

Skipped (with the reason) only when chromium or chromedriver is not installed;
the suite installs nothing itself. The screenshot goes to test-artifacts/report.png.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest

CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium") or "",
                             shutil.which("chromium-browser") or "") if p and Path(p).exists()),
                None)
DRIVER = next((p for p in ("/usr/bin/chromedriver", shutil.which("chromedriver") or "")
               if p and Path(p).exists()), None)

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason=f"needs chromium and chromedriver (found chromium={CHROMIUM}, chromedriver={DRIVER}); "
           "on Debian: apt-get install chromium chromium-driver")

# JavaScript: count the canvas pixels that are not background white
_PIXELS = """
const c = document.getElementById('viewer');
const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
let n = 0, h = 0;
for (let i = 0; i < d.length; i += 4) {
  if (d[i] < 250 || d[i + 1] < 250 || d[i + 2] < 250) { n++; h = (h * 31 + i) % 1000000007; }
}
return [n, h, c.width, c.height];
"""

# JavaScript: what each inline SVG plot shows once laid out
_PLOTS = """
return Array.from(document.querySelectorAll('svg.plot')).map(svg => {
  const r = svg.getBoundingClientRect();
  const series = Array.from(svg.querySelectorAll('path.series'));
  const boxes = series.map(p => p.getBBox());
  return {
    width: r.width, height: r.height, series: series.length,
    emptySeries: series.filter(p => (p.getAttribute('d') || '').length < 10).length,
    seriesWidth: Math.max(0, ...boxes.map(b => b.width)),
    seriesHeight: Math.max(0, ...boxes.map(b => b.height)),
    axes: svg.querySelectorAll('g.axes').length,
    ticklabels: svg.querySelectorAll('g.ticklabels text').length,
    text: Array.from(svg.querySelectorAll('text')).map(t => t.textContent).join(' | '),
  };
});
"""


@pytest.fixture(scope="module")
def browser():
    import selenium
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="surfid-chrome-")
    opts = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
                "--window-size=1280,2000"):
        opts.add_argument(arg)
    opts.binary_location = CHROMIUM
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)
    del selenium


def test_report_page_draws_and_reacts(fitted, browser, repo_dir):
    from selenium.webdriver.common.action_chains import ActionChains

    result, _report, _ = fitted
    page = result.outdir / "report.html"
    browser.get(page.resolve().as_uri())
    browser.execute_script("window.scrollTo(0, 0)")
    assert "surfid report" in browser.title
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert errors == [], errors
    assert browser.execute_script("return window.surfidViewer.draws") >= 1
    n0, h0, w, h = browser.execute_script(_PIXELS)
    assert n0 > 500, f"the 3-D canvas looks blank ({n0} non-white pixels of {w}x{h})"

    canvas = browser.find_element("id", "viewer")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", canvas)
    yaw0 = browser.execute_script("return window.surfidViewer.state.yaw")
    ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(120, 40) \
        .release().perform()
    yaw1 = browser.execute_script("return window.surfidViewer.state.yaw")
    assert yaw1 != pytest.approx(yaw0), "dragging did not rotate the view"
    n1, h1, _, _ = browser.execute_script(_PIXELS)
    assert n1 > 500 and h1 != h0, "the canvas did not change after the drag"
    # wheel zoom
    zoom0 = browser.execute_script("return window.surfidViewer.state.zoom")
    browser.execute_script(
        "arguments[0].dispatchEvent(new WheelEvent('wheel', {deltaY: -300, bubbles: true,"
        " cancelable: true}))", canvas)
    assert browser.execute_script("return window.surfidViewer.state.zoom") > zoom0
    # every plot is inline SVG, laid out, with drawn data, axes and labels
    plots = browser.execute_script(_PLOTS)
    assert len(plots) == 1 + len(_report["surfaces"]), plots
    for p in plots:
        assert p["width"] > 300 and p["height"] > 100, p
        assert p["series"] >= 1 and p["emptySeries"] == 0, p
        assert p["seriesWidth"] > 100 and p["seriesHeight"] > 20, p
        assert p["axes"] >= 1 and p["ticklabels"] >= 4, p
    texts = " ".join(p["text"] for p in plots)
    for label in ("normal force [N]", "time [s]", "filtered -Fz", "contact segment",
                  "orthogonal distance residual [mm]", "normal deviation [deg]", "points"):
        assert label in texts, label
    assert browser.execute_script("return document.images.length") == 0
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert errors == [], errors

    out = repo_dir / "test-artifacts"
    out.mkdir(exist_ok=True)
    browser.execute_script("window.scrollTo(0, 0)")
    assert browser.save_screenshot(str(out / "report.png"))
    assert (out / "report.png").stat().st_size > 10_000
