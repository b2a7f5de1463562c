"""The operator's map in a real headless Chromium against a real ``lowobs serve`` on 127.0.0.1.

One server, one mock vehicle and one browser for the module. The tests wait on the page's own
state (rendered map features, status text), never on fixed sleeps, and write a screenshot at each
step (``LOWOBS_SCREENSHOTS``, default the test's temporary folder). Every request the page makes
is recorded: none may leave 127.0.0.1. Chromium comes from Debian (``chromium``, installed by the
test command where it is missing); Playwright's Python API drives it through ``executable_path``
and never downloads a browser of its own.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

from service.mavlink.dialect import mavlink
from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import TOKEN, free_tcp_port, free_udp_port, served, stop_process
from tests.tcp_relay import TcpRelay

playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")

CHROMIUM = os.environ.get("LOWOBS_CHROMIUM") or shutil.which("chromium")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium (Debian's chromium package, or LOWOBS_CHROMIUM)"
)
#: Flags for a root, headless Chromium on a machine without a network (no background calls).
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-default-apps", "--disable-domain-reliability",
    # Any host but 127.0.0.1 is unresolvable: a request to one fails instead of waiting.
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
]  # fmt: skip
VIEWPORT = {"width": 1280, "height": 800}
TIME_SCALE = 40.0
#: The acceptance bound of page load to first map paint (Performance API, median of 3 fresh
#: browser contexts: no cache).
FIRST_PAINT_MAX_MS = 1500.0
WAIT_MS = 60_000


def _screenshots(default: Path) -> Path:
    """Where screenshots go: ``LOWOBS_SCREENSHOTS``, else the test's temporary folder."""
    shots = Path(os.environ.get("LOWOBS_SCREENSHOTS") or default)
    shots.mkdir(parents=True, exist_ok=True)
    return shots


class Page:
    """The page under test, with the requests it made and its screenshots."""

    def __init__(self, page: Any, base_url: str, shots: Path) -> None:
        self.page, self.base_url, self.shots = page, base_url, shots
        self.requests: list[str] = []
        self.browser: Any = None
        self.relay: Any = None
        page.on("request", lambda request: self.requests.append(request.url))

    def shot(self, name: str) -> Path:
        """Write a screenshot of the whole page."""
        path = self.shots / f"map-{name}.png"
        self.page.screenshot(path=str(path))
        return path

    def count(self, selector: str) -> int:
        """Return how many rendered elements match."""
        return int(self.page.locator(selector).count())


@pytest.fixture(scope="module")
def playwright() -> Iterator[Any]:
    """Playwright's driver for the module (one per thread: the sync API cannot nest)."""
    with playwright_api.sync_playwright() as driver:
        yield driver


@pytest.fixture(scope="module")
def operator_map(
    tmp_path_factory: pytest.TempPathFactory, playwright: Any, fig9_plan: Any
) -> Iterator[tuple[Page, Any]]:
    """A served lowobs with a mock vehicle on its allowlist, and Chromium on its page.

    After ``fig9_plan``, for the pop-up radar's shapes it compiles (the page flies fig9 at 40x).
    """
    data_dir = tmp_path_factory.mktemp("operator-map")
    shots = _screenshots(data_dir)
    port = free_udp_port()
    connection = f"udpout:127.0.0.1:{port}"
    config = VehicleConfig(autopilot="ardupilot", time_scale=TIME_SCALE)
    with (
        MockVehicle(f"udpin:127.0.0.1:{port}", config) as vehicle,
        served(data_dir, allowlist=connection) as client,
        # The page reaches the service through a relay a test can cut, as a network drop does.
        TcpRelay(int(client.base_url.port or 80)) as relay,
    ):
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
            page = Page(context.new_page(), f"http://127.0.0.1:{relay.port}", shots)
            page.page.set_default_timeout(WAIT_MS)
            page.browser = browser
            page.relay = relay
            yield page, vehicle
        finally:
            browser.close()


def _open(page: Page, scenario: str = "fig9") -> None:
    """Load the page, give the token, open a built-in scenario."""
    p = page.page
    p.goto(page.base_url + "/")
    # The token is asked once: the tab keeps it (sessionStorage) across reloads.
    p.wait_for_function(
        "() => document.getElementById('token-dialog').open"
        " || document.querySelectorAll('#scenario-select option').length > 0"
    )
    if p.locator("#token-dialog").is_visible():
        p.locator("#token-input").fill(TOKEN)
        p.locator("#token-form button").click()
    p.wait_for_function("() => document.querySelectorAll('#scenario-select option').length > 0")
    p.select_option("#scenario-select", scenario)
    p.locator("#open-builtin").click()
    p.wait_for_function("() => document.querySelectorAll('.lo-radar').length > 0")


def _plan(page: Page) -> list[str]:
    """Plan the open scenario and wait for its track; return the status lines shown meanwhile."""
    page.page.evaluate(
        """() => { window.statusLines = [];
          const line = document.getElementById('status');
          new MutationObserver(() => statusLines.push(line.textContent))
            .observe(line, {childList: true, characterData: true, subtree: true}); }"""
    )
    page.page.locator("#plan").click()
    page.page.wait_for_function(
        "() => document.querySelectorAll('path.lo-track').length > 0", timeout=120_000
    )
    lines: list[str] = page.page.evaluate("() => statusLines")
    return lines


def test_the_page_plans_fig9_draws_it_and_downloads_the_plan(
    operator_map: tuple[Page, Any],
) -> None:
    page, _ = operator_map
    _open(page)
    p = page.page
    page.shot("1-fig9-opened")
    # fig9: three radars (zones to scale), seven route points, the straight route.
    assert page.count(".lo-radar") == 3 and page.count("path.lo-zone") == 3
    assert page.count(".lo-route") == 7 and page.count("path.lo-straight") == 1

    shown = _plan(page)
    page.shot("2-fig9-planned")
    # The job's progress was shown while it ran (fig9: seven legs, several starts each).
    assert any(re.fullmatch(r"running leg [1-7] of 7, start \d+ of \d+", s) for s in shown), shown
    rows = p.locator("#legs tbody tr")
    assert rows.count() == 7, p.locator("#legs").inner_text()
    assert "succeeded" in rows.nth(0).inner_text()
    # Nose-in and tail-out crossings of fig9's target zones are marked.
    assert page.count("path.lo-nose-in") >= 1 and page.count("path.lo-tail-out") >= 1
    assert "expected detecting scans" in p.locator("#plan-summary").inner_text()

    with p.expect_download() as downloaded:
        p.locator('#downloads a[data-format="plan"]').click()
    download = downloaded.value
    assert download.suggested_filename.endswith(".plan")
    document = json.loads(Path(download.path()).read_text())
    assert document["fileType"] == "Plan" and document["mission"]["items"]


def test_the_first_map_paints_within_1_5_s_of_the_page_load(
    operator_map: tuple[Page, Any],
) -> None:
    # Before the live flight: measured with the service and the vehicle idle, not beside a
    # mission the service follows.
    page, _ = operator_map
    paints_ms, detailed_ms = [], []
    for _ in range(3):
        context = page.browser.new_context(viewport=VIEWPORT)
        fresh = context.new_page()
        fresh.on("request", lambda request: page.requests.append(request.url))
        fresh.goto(page.base_url + "/")
        fresh.wait_for_function(
            "() => performance.getEntriesByName('lowobs:detailed-map-paint').length > 0"
        )
        marks = fresh.evaluate(
            "() => ['lowobs:first-map-paint', 'lowobs:detailed-map-paint'].map("
            "n => performance.getEntriesByName(n)[0].startTime)"
        )
        paints_ms.append(marks[0])
        detailed_ms.append(marks[1])
        context.close()
    print(f"first map paint {sorted(paints_ms)} ms, 1:50m detail {sorted(detailed_ms)} ms")
    assert sorted(paints_ms)[1] <= FIRST_PAINT_MAX_MS, paints_ms
    assert all(d >= p for d, p in zip(detailed_ms, paints_ms, strict=True))


def _planned(operator_map: tuple[Page, Any]) -> tuple[Page, Any, Any]:
    """The page, its vehicle and Playwright's page, for the tests after fig9 was planned."""
    page, vehicle = operator_map
    assert page.count("path.lo-track") > 0, "runs after fig9 was planned on the page"
    return page, vehicle, page.page


def test_an_upload_to_the_vehicle_shows_its_progress_and_ends_verified(
    operator_map: tuple[Page, Any],
) -> None:
    page, vehicle, p = _planned(operator_map)
    # Every text the progress line shows, as it changes (loopback is fast: 200 ms polls see few).
    p.evaluate(
        """() => {
          const text = document.getElementById('upload-progress-text');
          window.progressSeen = [];
          new MutationObserver(() => window.progressSeen.push(text.textContent))
            .observe(text, { childList: true, characterData: true, subtree: true });
        }"""
    )
    p.keyboard.press("Shift+U")
    p.locator("#upload-status", has_text="uploaded to").wait_for(timeout=60_000)
    status = p.locator("#upload-status").inner_text()
    items = len(vehicle.mission)
    # ArduPilot's home slot is item 0 of the vehicle's mission and of the upload alike.
    assert f": {items} items, verified" in status, (status, items)
    rally = len(vehicle.state.others[mavlink.MAV_MISSION_TYPE_RALLY])
    assert p.locator("#upload-progress-text").inner_text() == (
        f"reading the rally point back: {rally}/{rally} items"
    )
    assert p.evaluate("() => { const b = document.getElementById('upload-progress'); "
                      "return b.value === b.max; }")  # fmt: skip
    order = ["reading the vehicle", "sending the mission", "reading it back", "sending the fence",
             "reading the fence", "sending the rally", "reading the rally"]  # fmt: skip
    seen = [next(i for i, o in enumerate(order) if t.startswith(o))
            for t in p.evaluate("() => window.progressSeen")]  # fmt: skip
    assert seen and seen == sorted(seen), seen  # stages only ever move forward
    assert not vehicle.armed and not vehicle.state.flying, "an upload alone starts nothing"
    page.shot("4b-fig9-uploaded")


def test_the_plan_is_flown_on_the_mock_vehicle_and_the_aircraft_moves_on_the_map(
    operator_map: tuple[Page, Any],
) -> None:
    page, vehicle, p = _planned(operator_map)
    connection = p.locator("#connection")
    assert connection.locator("option").count() == 1  # the service's allowlist, not typed
    p.locator("#upload").click()
    p.locator(".lo-aircraft").wait_for(state="attached")
    # The live mission's own upload, item by item on its event stream, to the last transfer.
    p.locator("#upload-progress-text", has_text="reading the rally point back").wait_for()
    first = p.evaluate("() => lowobs.state.liveTrack.getLatLngs().length")
    p.wait_for_function(
        f"() => lowobs.state.liveTrack.getLatLngs().length >= {first} + 4", timeout=60_000
    )
    start, end = p.evaluate(
        "() => { const t = lowobs.state.liveTrack.getLatLngs(); return [t[0], t[t.length - 1]]; }"
    )
    # The aircraft moved (0.25 km/s at 40x: several km within a few state events).
    assert abs(end["lat"] - start["lat"]) + abs(end["lng"] - start["lng"]) > 1e-3, (start, end)
    assert p.locator("#live-item").inner_text() not in (
        "",
        "\u2013",
    )  # an en dash: nothing heard yet
    assert "scans" in p.locator("#live-exposure").inner_text()
    page.shot("5-fig9-flying")
    # The connection drops (every open one cut under the page; Chromium's offline switch leaves
    # an open stream alone): the page reconnects with Last-Event-ID and the track goes on.
    page.relay.cut()
    p.wait_for_function("() => lowobs.state.live.reconnects >= 1", timeout=10_000)
    before = p.evaluate("() => lowobs.state.liveTrack.getLatLngs().length")
    p.wait_for_function(
        f"() => lowobs.state.liveTrack.getLatLngs().length >= {before} + 4", timeout=30_000
    )
    assert p.locator("#error").is_hidden()
    # The vehicle flies what the page uploaded: the item the page shows is the vehicle's own.
    assert vehicle.mission and vehicle.current >= 1

    # A pop-up radar by a click, 12 km east of the middle of leg T1 -> W2 (ahead of the vehicle).
    def pop_up(leg: int) -> None:
        p.keyboard.press("x")
        x, y = p.evaluate(
            """(k) => {
              const { state, map, toLatLng } = lowobs;
              const leg = state.plan.legs[k], i = Math.floor(leg.t_s.length / 2);
              const ll = toLatLng(state.plan.scenario.origin, leg.north_km[i], leg.east_km[i] + 12);
              const pt = map.latLngToContainerPoint(ll);
              const box = document.getElementById('map').getBoundingClientRect();
              return [box.left + pt.x, box.top + pt.y];
            }""",
            leg,
        )
        p.mouse.click(x, y)

    pop_up(2)
    first = p.locator(".lo-replan").first
    first.wait_for(timeout=90_000)
    if "spliced" not in first.inner_text():
        # Chromium drawing the 40x flight shares this machine's 2 cores with the solve: the
        # re-plan has taken 4.6 s against the 4.5 s lead the rehearsal set (3.0 s when it
        # spliced). Late, the vehicle keeps its mission and the re-plan is made again with the
        # lead it measured; the page shows both.
        assert ": late (" in first.inner_text(), first.inner_text()
    p.locator(".lo-replan", has_text="spliced").wait_for(timeout=90_000)
    # Then the page fetches the plan in force (which holds the pop-up) and draws it.
    p.wait_for_function(
        "() => lowobs.state.plan.scenario.radars.some(r => r.name === 'P4')", timeout=30_000
    )
    assert page.count(".lo-radar") == 3 + 1
    page.shot("6-fig9-popup-replanned")
    # Stop following: the service lets the vehicle go (and the later tests run beside no mission).
    p.locator("#stop-live").click()
    p.locator("#upload-status", has_text="stopped").wait_for()


def test_a_radar_added_by_a_click_is_in_the_next_plan(operator_map: tuple[Page, Any]) -> None:
    page, _ = operator_map
    _open(page, "fig7")
    p = page.page
    radars = page.count(".lo-radar")
    p.keyboard.press("r")
    box = p.locator("#map").bounding_box()
    assert box is not None
    p.mouse.click(box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.5)
    assert page.count(".lo-radar") == radars + 1
    _plan(page)
    page.shot("3-fig7-radar-added")
    # The plan's scenario is the edited one: its map view carries the new radar.
    added = p.evaluate("() => lowobs.state.plan.scenario.radars.map(r => r.name)")
    assert len(added) == radars + 1, added


def test_radars_are_dragged_and_deleted_and_a_scenario_file_is_opened(
    operator_map: tuple[Page, Any], tmp_path: Path
) -> None:
    from planner.scenario import load_scenario

    page, _ = operator_map
    _open(page, "fig7")
    p = page.page
    # A radar and a route point, each dragged 80 px east.
    for kind, points, index in (("radar", "radars", 0), ("route", "route", 1)):
        where = f"lowobs.state.scenario.{points}[{index}]"
        before = p.evaluate(f"() => {where}")
        marker = p.locator(f".lo-{kind}").nth(index).bounding_box()
        assert marker is not None
        x, y = marker["x"] + marker["width"] / 2, marker["y"] + marker["height"] / 2
        p.mouse.move(x, y)
        p.mouse.down()
        p.mouse.move(x + 40, y, steps=5)
        p.mouse.move(x + 80, y, steps=5)
        p.mouse.up()
        p.wait_for_function(f"() => Math.abs({where}.east_km - {before['east_km']}) > 1")
        after = p.evaluate(f"() => {where}")
        # 80 px to the east: it moved east (by the map's scale), hardly north.
        assert after["east_km"] - before["east_km"] > 5.0, (kind, before, after)
        assert abs(after["north_km"] - before["north_km"]) < 0.05 * (
            after["east_km"] - before["east_km"]
        ), (kind, before, after)
        label = {"radar": "Radar", "route": "Route point"}[kind]
        assert f"{label} {after['name']}:" in p.locator("#selected").inner_text()
    # Select the other radar and delete it with the key.
    p.locator(".lo-radar").nth(1).click()
    assert "Radar R2" in p.locator("#selected").inner_text()
    p.keyboard.press("Delete")
    assert page.count(".lo-radar") == 1 and page.count("path.lo-zone") == 1

    path = tmp_path / "mine.json"
    scenario = load_scenario("fig8").model_copy(update={"name": "from-a-file"})
    path.write_text(scenario.model_dump_json())
    p.set_input_files("#scenario-file", str(path))
    p.wait_for_function("() => lowobs.state.scenario.name === 'from-a-file'")
    assert page.count(".lo-radar") == len(scenario.radars)


def test_the_page_follows_a_dark_system_and_fits_a_tablet(operator_map: tuple[Page, Any]) -> None:
    page, _ = operator_map
    context = page.browser.new_context(viewport={"width": 768, "height": 1024}, color_scheme="dark")
    try:
        tablet = context.new_page()
        tablet.goto(page.base_url + "/")
        tablet.wait_for_function(
            "() => performance.getEntriesByName('lowobs:first-map-paint').length > 0"
        )
        background = tablet.evaluate("() => getComputedStyle(document.body).backgroundColor")
        assert background == "rgb(21, 24, 28)", background  # the dark palette's --bg
        view = tablet.locator("#map").bounding_box()
        panel = tablet.locator("#panel").bounding_box()
        assert view is not None and panel is not None
        # Map above, panel below it, both the page's width: nothing off to the side.
        assert (
            view["width"] >= 760
            and view["height"] >= 500
            and panel["y"] >= view["y"] + view["height"] - 1
        )
        assert panel["width"] >= 760
        tablet.screenshot(path=str(page.shots / "map-8-tablet-dark.png"))
    finally:
        context.close()


def test_a_refused_plan_shows_the_services_message_beside_its_field(
    operator_map: tuple[Page, Any],
) -> None:
    page, _ = operator_map
    _open(page, "fig7")
    p = page.page
    p.locator('[data-field="vehicle.speed_max_km_s"]').fill("0.01")  # below speed_min
    p.locator("#plan").click()
    p.locator("#error").wait_for(state="visible")
    message = p.locator("#error").inner_text()
    assert "speed_min_km_s" in message, message
    page.shot("4-refused")


def test_nothing_the_page_asked_for_left_127_0_0_1_and_no_token_is_in_a_url(
    operator_map: tuple[Page, Any],
) -> None:
    page, _ = operator_map
    assert page.requests, "the page made no request"
    hosts = {
        urlsplit(url).hostname for url in page.requests if not url.startswith(("data:", "blob:"))
    }
    assert hosts == {"127.0.0.1"}, hosts
    assert not [url for url in page.requests if TOKEN in url]


def test_the_pages_frame_is_the_planners_to_a_millimetre_at_500_km(
    operator_map: tuple[Page, Any],
) -> None:
    """The page projects with Karney's geodesics, the service with pymap3d's Vincenty."""
    from planner.geodesy import local_to_geodetic
    from planner.scenario import Origin

    page, _ = operator_map
    origin = {"lat_deg": 35.0, "lon_deg": -117.0}
    points = [(500.0, 0.0), (-353.6, 353.6), (120.0, -480.0), (0.2, 0.1)]
    for north_km, east_km in points:
        ll, back = page.page.evaluate(
            "([o, n, e]) => {"
            " const ll = lowobs.toLatLng(o, n, e); return [ll, lowobs.toLocalKm(o, ll)]; }",
            [origin, north_km, east_km],
        )
        expected = local_to_geodetic(Origin(**origin), north_km, east_km)
        # 1e-8 degrees is about 1 mm.
        assert abs(ll["lat"] - float(expected.lat_deg)) < 1e-8, (north_km, east_km, ll)
        assert abs(ll["lng"] - float(expected.lon_deg)) < 1e-8, (north_km, east_km, ll)
        assert abs(back["north_km"] - north_km) < 1e-6 and abs(back["east_km"] - east_km) < 1e-6


@contextmanager
def _isolated_netns() -> Iterator[str]:
    """A network namespace with nothing but its own loopback (up), deleted afterwards."""
    name = f"lowobs-map-{os.getpid()}"
    subprocess.run(["ip", "netns", "add", name], check=True)
    try:
        subprocess.run(["ip", "netns", "exec", name, "ip", "link", "set", "lo", "up"], check=True)
        yield name
    finally:
        subprocess.run(["ip", "netns", "delete", name], check=False)


@contextmanager
def _served_in(netns: str, data_dir: Path) -> Iterator[str]:
    """``lowobs serve`` inside ``netns``; yields its base URL (reachable from there only)."""
    port = free_tcp_port()
    env = {**os.environ, "LOWOBS_API_TOKEN": TOKEN, "LOWOBS_DATA_DIR": str(data_dir),
           "LOWOBS_WORKERS": "1"}  # fmt: skip
    inside = ["ip", "netns", "exec", netns]
    log = (data_dir / "serve.log").open("w")
    proc = subprocess.Popen(
        [*inside, sys.executable, "-m", "service.cli", "serve", "--port", str(port)],
        env=env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    probe = f"import urllib.request; urllib.request.urlopen('http://127.0.0.1:{port}/readyz')"
    try:
        deadline = time.monotonic() + 60
        while subprocess.run(
            [*inside, sys.executable, "-c", probe], capture_output=True
        ).returncode:
            assert proc.poll() is None and time.monotonic() < deadline, (
                data_dir / "serve.log"
            ).read_text()
            time.sleep(0.3)
        yield f"http://127.0.0.1:{port}"
    finally:
        stop_process(proc, timeout_s=20)
        log.close()


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None,
    reason="needs root and iproute2's ip to make a network namespace",
)
def test_the_page_plans_with_no_network_but_its_own_loopback(
    tmp_path: Path, playwright: Any
) -> None:
    """Server and browser in a namespace whose only interface is lo: no host but 127.0.0.1."""
    assert CHROMIUM is not None
    with _isolated_netns() as netns, _served_in(netns, tmp_path) as base_url:
        wrapper = tmp_path / "chromium-in-netns"
        # Playwright talks to Chromium over pipes, which cross the namespace with the process.
        wrapper.write_text(f'#!/bin/sh\nexec ip netns exec {netns} {CHROMIUM} "$@"\n')
        wrapper.chmod(0o755)
        # No --host-resolver-rules here: the namespace itself is the cut.
        args = [a for a in CHROMIUM_ARGS if not a.startswith("--host-resolver-rules")]
        browser = playwright.chromium.launch(executable_path=str(wrapper), args=args)
        try:
            page = Page(browser.new_page(viewport=VIEWPORT), base_url, _screenshots(tmp_path))
            failed: list[str] = []
            page.page.on("requestfailed", lambda request: failed.append(request.url))
            page.page.set_default_timeout(WAIT_MS)
            _open(page, "fig7")
            _plan(page)
            page.page.wait_for_function(
                "() => performance.getEntriesByName('lowobs:detailed-map-paint').length > 0"
            )
            page.shot("7-offline-netns")
            assert failed == [], failed
            hosts = {urlsplit(u).hostname for u in page.requests if u.startswith("http")}
            assert hosts == {"127.0.0.1"}, hosts
        finally:
            browser.close()


def _solid_png(rgb: tuple[int, int, int]) -> bytes:
    """A 256 x 256 tile of one colour, as PNG."""
    import io

    import matplotlib.image
    import numpy as np

    out = io.BytesIO()
    matplotlib.image.imsave(out, np.full((256, 256, 3), rgb, dtype=np.uint8), format="png")
    return out.getvalue()


@contextmanager
def _tile_server(tile: bytes) -> Iterator[tuple[str, list[str]]]:
    """A local tile server (every tile the same); yields its URL template and the paths asked."""
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    asked: list[str] = []

    class Tiles(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            asked.append(self.path)
            self.send_response(200)
            self.send_header("Content-Type", "image/png")
            self.send_header("Content-Length", str(len(tile)))
            self.end_headers()
            self.wfile.write(tile)

        def log_message(self, *args: object) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Tiles)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_port}/tiles/{{z}}/{{x}}/{{y}}.png", asked
    finally:
        server.shutdown()
        server.server_close()


def _write_pmtiles(path: Path, tile: bytes) -> None:
    """A raster archive of zoom 6 over the US south-west (the page's first view)."""
    from pmtiles.tile import Compression, TileType, zxy_to_tileid
    from pmtiles.writer import Writer

    with path.open("wb") as f:
        writer = Writer(f)
        ids = sorted(zxy_to_tileid(6, x, y) for x in range(4, 20) for y in range(20, 32))
        for tile_id in ids:
            writer.write_tile(tile_id, tile)
        writer.finalize(
            {
                "tile_type": TileType.PNG, "tile_compression": Compression.NONE,
                "min_lon_e7": -1350000000, "min_lat_e7": 250000000,
                "max_lon_e7": -900000000, "max_lat_e7": 450000000,
                "center_zoom": 6, "center_lon_e7": -1170000000, "center_lat_e7": 350000000,
            },
            {"attribution": "test tiles"},
        )  # fmt: skip


def _tiles_drawn(page: Page, base_url: str, requests: list[Any] | None = None) -> Any:
    """Open the page in a fresh context; return it once Leaflet has drawn tiles."""
    context = page.browser.new_context(viewport=VIEWPORT)
    fresh = context.new_page()
    if requests is not None:
        fresh.on("request", requests.append)
    fresh.goto(base_url + "/")
    fresh.wait_for_function(
        "() => document.querySelectorAll('.leaflet-tile-pane img.leaflet-tile-loaded').length > 0"
    )
    return context, fresh


def test_a_tile_server_or_a_pmtiles_archive_is_the_base_map(
    operator_map: tuple[Page, Any], tmp_path: Path
) -> None:
    page, _ = operator_map
    tile = _solid_png((200, 220, 190))
    for name in ("tiles", "pmtiles"):
        (tmp_path / name).mkdir()
    with (
        _tile_server(tile) as (template, asked),
        served(
            tmp_path / "tiles", LOWOBS_MAP_TILES_URL=template, LOWOBS_MAP_ATTRIBUTION="test tiles"
        ) as client,
    ):
        context, fresh = _tiles_drawn(page, str(client.base_url))
        # Leaflet asked the operator's server for the first view's zoom-6 tiles, and nothing
        # of the built-in map was loaded.
        assert asked and all(re.fullmatch(r"/tiles/6/\d+/\d+\.png", a) for a in asked), asked
        assert "test tiles" in fresh.locator(".leaflet-control-attribution").inner_text()
        context.close()
    archive = tmp_path / "base.pmtiles"
    _write_pmtiles(archive, tile)
    requests: list[Any] = []
    with served(tmp_path / "pmtiles", LOWOBS_MAP_PMTILES_PATH=str(archive)) as client:
        context, fresh = _tiles_drawn(page, str(client.base_url), requests)
        fresh.screenshot(path=str(page.shots / "map-9-pmtiles-base.png"))
        context.close()
    # The archive was read by range requests, not downloaded whole.
    ranges = [r.headers.get("range", "") for r in requests if r.url.endswith(".pmtiles")]
    assert ranges and all(r.startswith("bytes=") for r in ranges), ranges
