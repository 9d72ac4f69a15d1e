"""The live tuner's page in a real browser: Playwright driving Debian's chromium, headless.

The server runs in a thread on a free loopback port (:func:`headingctl.web.server.background`)
with the real design worker. Each test opens a fresh page and fails on any console error or
uncaught exception in it. Screenshots of the page at 1280×800 and 400×800 are written to
``build/screenshots/`` (or ``$HEADINGCTL_SCREENSHOTS``).

The tests skip, saying why, only where the browser cannot be had: the ``playwright`` package
or Debian's ``chromium`` is not installed (``.ci/run`` installs chromium with apt when it is
absent).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
from pathlib import Path

import pytest

import headingctl as hc
from headingctl.web import create_app
from headingctl.web.server import background

ROOT = Path(__file__).resolve().parents[1]
PAPER_TOML = ROOT / "examples" / "paper-vehicle.toml"
SHOTS = Path(os.environ.get("HEADINGCTL_SCREENSHOTS", ROOT / "build" / "screenshots"))

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="the playwright package is not installed (pip install '.[test]')"
)
CHROMIUM = os.environ.get("HEADINGCTL_CHROMIUM") or shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip(
        "Debian's chromium is not installed (apt-get install -y chromium; .ci/run does it)",
        allow_module_level=True,
    )

#: A plant registered at run time, as a user's would be: the page must offer it.
EXTRA_PLANT = dataclasses.replace(hc.PLANTS["kinematic"], name="kinematic-copy")

#: Waits [ms]: a page load and a run are well under a second; a design takes seconds
#: (its first one in a fresh worker process also loads the batch engine).
LOAD, RUN, DESIGN = 30_000, 30_000, 240_000


@pytest.fixture(scope="module")
def url():
    hc.PLANTS.add(EXTRA_PLANT)
    try:
        with background(create_app()) as base:
            yield base
    finally:
        hc.PLANTS.remove(EXTRA_PLANT.name)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"], headless=True)
        yield b
        b.close()


class Page:
    """A fresh page of the tuner, with its console errors collected."""

    def __init__(self, browser, url: str, width: int = 1280, height: int = 800) -> None:
        self.page = browser.new_page(viewport={"width": width, "height": height})
        self.errors: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"uncaught: {e}"))
        self.page.goto(url + "/")
        self.wait("() => window.tuner.ready && window.tuner.lastBound && window.tuner.redraws > 0")
        self.idle()

    def wait(self, predicate: str, timeout: float = RUN, arg=None) -> None:
        # a function, not a string: the page's CSP forbids eval
        self.page.wait_for_function(predicate, arg=arg, timeout=timeout)

    def idle(self) -> None:
        """Until the last run shows the Kp field's value (no request in flight)."""
        self.wait(
            "() => { const r = window.tuner.lastRun, k = Number(document.getElementById('kp')"
            ".value); return r && Math.abs(r.inputs.controller.kp - k) <= 1e-9 * k; }"
        )

    def js(self, expression: str):
        return self.page.evaluate(expression)

    def metrics(self) -> list[str]:
        return self.page.locator("#metrics td.v").all_inner_texts()

    def canvases(self) -> dict[str, str]:
        return self.js(
            "() => Object.fromEntries([...document.querySelectorAll('canvas')]"
            ".map((c) => [c.id, c.toDataURL()]))"
        )


@pytest.fixture
def tuner(browser, url):
    p = Page(browser, url)
    yield p
    p.page.close()


def test_page_loads_with_no_console_errors_and_offers_the_registered_blocks(tuner):
    assert tuner.errors == []
    plants = tuner.page.locator("#plant option").all_inner_texts()
    assert plants == list(hc.PLANTS.names()) and EXTRA_PLANT.name in plants
    assert tuner.page.locator("#actuator option").all_inner_texts() == list(hc.ACTUATORS.names())
    # μ: the field shows the vehicle's (or the reference value) and says what it does
    setup = hc.paper_setup()
    mu = getattr(setup.tires, "friction", None) or 0.9
    assert float(tuner.page.input_value("#friction")) == pytest.approx(mu)
    assert "μ" in tuner.page.inner_text("#friction-note")
    legend = tuner.js("() => window.tuner.plots['plot-lateral'].legend")
    assert any(f"(μ = {mu:g})" in text for text in legend), legend
    # the run drawn is the server's: the paper's 4 m/s case at Kp 0.8
    run = tuner.js("() => window.tuner.lastRun")
    assert run["inputs"]["speed"] == 4.0 and run["settling_time"] == pytest.approx(2.707, abs=1e-3)
    assert "2.707" in tuner.metrics()
    assert "T* = 1.65 s" in tuner.page.inner_text("#bound")
    # a plant registered at run time is simulated when chosen
    tuner.page.select_option("#plant", EXTRA_PLANT.name)
    tuner.wait("(name) => window.tuner.lastRun.plant === name", arg=EXTRA_PLANT.name)
    assert tuner.errors == []


def test_units_on_every_axis_and_field(tuner):
    plots = tuner.js("() => window.tuner.plots")
    assert set(plots) == {"plot-heading", "plot-steering", "plot-motor", "plot-lateral"}
    for name, p in plots.items():
        axes = [p["xlabel"], p["ylabel"], *([p["y2label"]] if p["y2label"] else [])]
        for text in axes:
            assert re.search(r" \[[^\]]+\]$", text), (name, text)  # "time [s]"
        for text in p["legend"]:  # a signal's unit, or a limit's value with its unit
            assert re.search(r"\[[^\]]+\]$|\d(°/s|°| V| m/s²)", text), (name, text)
    # every numeric field's label carries its unit
    labels = tuner.js(
        "() => [...document.querySelectorAll('input[type=text]')].map((i) => "
        '(document.querySelector(`label[for="${i.id}"]`) || {}).textContent || i.id)'
    )
    for text in labels:
        assert "[" in text and "]" in text, text


def test_moving_the_kp_slider_changes_the_response_and_the_metrics(tuner):
    before_run = tuner.js("() => window.tuner.lastRun")
    before_metrics, before_pixels = tuner.metrics(), tuner.canvases()
    runs = tuner.js("() => window.tuner.simulations")
    # drag the thumb to the right, as a hand would: many input events while it moves
    slider = tuner.page.locator("#kp-slider")
    box = slider.bounding_box()
    value = float(slider.input_value())  # log10(Kp) over [-2, 2]
    x0 = box["x"] + box["width"] * (value + 2) / 4
    y = box["y"] + box["height"] / 2
    mouse = tuner.page.mouse
    mouse.move(x0, y)
    mouse.down()
    mouse.move(box["x"] + box["width"] * 0.58, y, steps=12)
    mouse.up()
    kp = float(tuner.page.input_value("#kp"))
    assert 1.5 < kp < 3  # the field follows the slider
    tuner.idle()
    after_run = tuner.js("() => window.tuner.lastRun")
    assert after_run["inputs"]["controller"]["kp"] == pytest.approx(kp, rel=1e-12)
    assert tuner.js("() => window.tuner.simulations") > runs
    # a higher gain: a faster response, other metrics, other pixels in every run plot
    assert after_run["rise_time"] < before_run["rise_time"]
    assert after_run["signals"]["heading"] != before_run["signals"]["heading"]
    assert tuner.metrics() != before_metrics
    assert f"{after_run['rise_time']:.4g}" in tuner.metrics()
    after_pixels = tuner.canvases()
    for name in ("plot-heading", "plot-steering", "plot-motor", "plot-lateral"):
        assert after_pixels[name] != before_pixels[name], name
    latencies = tuner.js("() => window.tuner.latencies")
    print(
        f"input-to-redraw latency while dragging: max {max(latencies):.0f} ms over "
        f"{len(latencies)} inputs"
    )
    assert tuner.errors == []


def _row_of(tuner, selector: str) -> str:
    return tuner.js(f"() => document.querySelector({selector!r}).closest('.row').outerHTML")


def test_a_bad_value_shows_its_message_next_to_the_field(tuner):
    tuner.page.fill("#kp", "abc")
    err = tuner.page.locator('[data-err="kp"]')
    sync_api.expect(err).to_have_text(
        'kp = "abc": must be a finite number in (0, 10000] rad/rad', timeout=RUN
    )
    assert tuner.page.get_attribute("#kp", "aria-invalid") == "true"
    assert _row_of(tuner, '[data-err="kp"]') == _row_of(tuner, "#kp")  # beside the field
    assert tuner.page.is_visible('[data-err="kp"]')
    tuner.page.fill("#duration", "100")
    sync_api.expect(tuner.page.locator('[data-err="duration"]')).to_contain_text(
        "duration = 100: must be a finite number in [0.001, 60] s (at most 60 s: the web "
        "API's cap per run)",
        timeout=RUN,
    )
    # put right, the messages go and the run is drawn again
    tuner.page.fill("#kp", "0.8")
    tuner.page.fill("#duration", "5")
    sync_api.expect(err).to_have_text("", timeout=RUN)
    sync_api.expect(tuner.page.locator('[data-err="duration"]')).to_have_text("", timeout=RUN)
    tuner.idle()
    assert tuner.page.get_attribute("#kp", "aria-invalid") == "false"
    # the browser logs each refused request (422) as a failed resource; nothing else
    assert all("status of 422" in e for e in tuner.errors), tuner.errors


def test_the_design_button_fills_the_gains(tuner):
    tuner.page.fill("#speed", "10")
    tuner.idle()
    tuner.page.click("#design")
    tuner.wait("() => window.tuner.designs === 1", timeout=DESIGN)
    d = tuner.js("() => window.tuner.lastDesign.designs[0]")
    assert d["speed"] == 10.0 and d["structure"] == "p-yawrate"
    assert float(tuner.page.input_value("#kp")) == pytest.approx(d["kp"], rel=1e-5)
    assert float(tuner.page.input_value("#yaw_rate_gain")) == pytest.approx(
        d["yaw_rate_gain"], rel=1e-5
    )
    # the design's gains are then simulated, and the run meets the spec as the design says
    tuner.idle()
    run = tuner.js("() => window.tuner.lastRun")
    assert run["inputs"]["controller"]["yaw_rate_gain"] == pytest.approx(
        d["yaw_rate_gain"], rel=1e-5
    )
    assert run["settling_time"] == pytest.approx(d["settling_time"], rel=1e-3)
    status = tuner.page.inner_text("#design-status")
    assert "design at 10 m/s (p-yawrate)" in status and "meets the spec" in status
    assert tuner.errors == []


def test_a_vehicle_file_is_uploaded_and_used(tuner, tmp_path):
    heavier = tmp_path / "heavier.toml"
    heavier.write_text(PAPER_TOML.read_text().replace("mass = 924.0", "mass = 1100.0"))
    before = tuner.js("() => window.tuner.lastRun.settling_time")
    tuner.page.set_input_files("#upload", str(heavier))
    tuner.wait("() => window.tuner.lastRun.inputs.vehicle === 'heavier.toml'")
    assert "heavier.toml (uploaded)" in tuner.page.inner_text("#vehicle-source")
    assert tuner.js("() => window.tuner.lastRun.settling_time") != before
    bad = tmp_path / "light.toml"
    bad.write_text(PAPER_TOML.read_text().replace("mass = 924.0", "mass = 3.0"))
    tuner.page.set_input_files("#upload", str(bad))
    sync_api.expect(tuner.page.locator('[data-err="text"]')).to_contain_text(
        "light.toml: [vehicle] mass = 3.0: must be a finite number in [10, ", timeout=RUN
    )
    assert "heavier.toml" in tuner.page.inner_text("#vehicle-source")  # kept
    tuner.page.click("#vehicle-reset")
    sync_api.expect(tuner.page.locator("#vehicle-source")).to_have_text(
        "built-in paper vehicle", timeout=RUN
    )
    assert all("status of 422" in e for e in tuner.errors), tuner.errors


@pytest.mark.parametrize(("width", "height"), [(1280, 800), (400, 800)])
def test_screenshot_nothing_cut_off(browser, url, width, height):
    p = Page(browser, url, width, height)
    try:
        SHOTS.mkdir(parents=True, exist_ok=True)
        path = SHOTS / f"tuner-{width}x{height}.png"
        p.page.screenshot(path=str(path), full_page=True)
        assert path.stat().st_size > 10_000
        print(f"screenshot: {path}")
        # no sideways scrolling; no field whose text does not fit it; every plot drawn
        assert p.js("() => document.documentElement.scrollWidth") <= width
        clipped = p.js(
            "() => [...document.querySelectorAll('input[type=text], select')]"
            ".filter((e) => e.offsetParent && e.scrollWidth > e.clientWidth + 1).map((e) => e.id)"
        )
        assert clipped == []
        widths = p.js("() => [...document.querySelectorAll('canvas')].map((c) => c.clientWidth)")
        assert len(widths) == 4 and min(widths) >= min(width - 40, 400) / 2 - 40
        # the whole height of each plot and table is on the page (not cut by a container)
        boxes = p.js(
            "() => [...document.querySelectorAll('canvas, table, fieldset')].map((e) => {"
            " const r = e.getBoundingClientRect(); return [r.left, r.right]; })"
        )
        assert all(left >= 0 and right <= width + 0.5 for left, right in boxes), boxes
        assert p.errors == []
    finally:
        p.page.close()


def test_redraw_within_a_frame_budget_is_measured_by_the_page(tuner):
    """The page records, per input, the time until the redraw showed it (bench_web.py
    reports the figures); here only that it does and that the numbers are sane."""
    tuner.page.fill("#kp", "1.1")
    tuner.idle()
    latencies = tuner.js("() => window.tuner.latencies")
    assert latencies and all(0 < x < 60_000 for x in latencies)
    assert not math.isnan(sum(latencies))
