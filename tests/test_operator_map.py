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
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

from sitl_mock.vehicle import MockVehicle, VehicleConfig
from tests.conftest import TOKEN, free_udp_port, served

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


class Page:
    """The page under test, with the requests it made and its screenshots."""

    def __init__(self, page: Any, base_url: str, shots: Path) -> None:
        self.page, self.base_url, self.shots = page, base_url, shots
        self.requests: list[str] = []
        self.browser: Any = None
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
def operator_map(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Page, Any]]:
    """A served lowobs with a mock vehicle on its allowlist, and Chromium on its page."""
    data_dir = tmp_path_factory.mktemp("operator-map")
    shots = Path(os.environ.get("LOWOBS_SCREENSHOTS") or data_dir)
    shots.mkdir(parents=True, exist_ok=True)
    port = free_udp_port()
    connection = f"udpout:127.0.0.1:{port}"
    config = VehicleConfig(autopilot="ardupilot", time_scale=TIME_SCALE)
    with (
        MockVehicle(f"udpin:127.0.0.1:{port}", config) as vehicle,
        served(data_dir, allowlist=connection) as client,
        playwright_api.sync_playwright() as playwright,
    ):
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
            page = Page(context.new_page(), str(client.base_url), shots)
            page.page.set_default_timeout(WAIT_MS)
            page.browser = browser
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


def _plan(page: Page) -> None:
    page.page.locator("#plan").click()
    page.page.wait_for_function(
        "() => document.querySelectorAll('path.lo-track').length > 0", timeout=120_000
    )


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

    _plan(page)
    page.shot("2-fig9-planned")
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


def test_the_plan_is_flown_on_the_mock_vehicle_and_the_aircraft_moves_on_the_map(
    operator_map: tuple[Page, Any],
) -> None:
    page, vehicle = operator_map
    p = page.page
    assert page.count("path.lo-track") > 0, "runs after fig9 was planned on the page"
    connection = p.locator("#connection")
    assert connection.locator("option").count() == 1  # the service's allowlist, not typed
    p.locator("#upload").click()
    p.locator(".lo-aircraft").wait_for(state="attached")
    first = p.evaluate("() => state.liveTrack.getLatLngs().length")
    p.wait_for_function(f"() => state.liveTrack.getLatLngs().length >= {first} + 4", timeout=60_000)
    start, end = p.evaluate(
        "() => { const t = state.liveTrack.getLatLngs(); return [t[0], t[t.length - 1]]; }"
    )
    # The aircraft moved (0.25 km/s at 40x: several km within a few state events).
    assert abs(end["lat"] - start["lat"]) + abs(end["lng"] - start["lng"]) > 1e-3, (start, end)
    assert p.locator("#live-item").inner_text() not in (
        "",
        "\u2013",
    )  # an en dash: nothing heard yet
    assert "scans" in p.locator("#live-exposure").inner_text()
    page.shot("5-fig9-flying")
    # The vehicle flies what the page uploaded: the item the page shows is the vehicle's own.
    assert vehicle.mission and vehicle.current >= 1

    # A pop-up radar by a click, 12 km east of the middle of leg T1 -> W2 (ahead of the vehicle).
    p.keyboard.press("x")
    x, y = p.evaluate(
        """() => {
          const leg = state.plan.legs[2], i = Math.floor(leg.t_s.length / 2);
          const ll = toLatLng(state.plan.scenario.origin, leg.north_km[i], leg.east_km[i] + 12);
          const pt = map.latLngToContainerPoint(ll);
          const box = document.getElementById('map').getBoundingClientRect();
          return [box.left + pt.x, box.top + pt.y];
        }"""
    )
    p.mouse.click(x, y)
    p.locator(".lo-replan", has_text="spliced").wait_for(timeout=90_000)
    radars = p.evaluate("() => state.plan.scenario.radars.map(r => r.name)")
    assert "P4" in radars, radars  # the plan in force now holds the pop-up, and is drawn
    assert page.count(".lo-radar") == 4
    page.shot("6-fig9-popup-replanned")


def test_the_first_map_paints_within_1_5_s_of_the_page_load(
    operator_map: tuple[Page, Any],
) -> None:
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
    added = p.evaluate("state.plan.scenario.radars.map(r => r.name)")
    assert len(added) == radars + 1, added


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
            "([o, n, e]) => { const ll = toLatLng(o, n, e); return [ll, toLocalKm(o, ll)]; }",
            [origin, north_km, east_km],
        )
        expected = local_to_geodetic(Origin(**origin), north_km, east_km)
        # 1e-8 degrees is about 1 mm.
        assert abs(ll["lat"] - float(expected.lat_deg)) < 1e-8, (north_km, east_km, ll)
        assert abs(ll["lng"] - float(expected.lon_deg)) < 1e-8, (north_km, east_km, ll)
        assert abs(back["north_km"] - north_km) < 1e-6 and abs(back["east_km"] - east_km) < 1e-6
