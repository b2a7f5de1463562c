"""The plan figure reads without the page: degrees on its axes, every mark in its legend."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest

from planner.geodesy import local_to_geodetic
from planner.plots import draw_graticule, legend_handles
from planner.scenario import load_scenario


def test_the_degree_ticks_sit_where_their_parallels_and_meridians_meet_the_axes() -> None:
    scenario = load_scenario("fig9")
    fig, ax = plt.subplots()
    ax.set_xlim(-160.0, 110.0)
    ax.set_ylim(-120.0, 240.0)
    draw_graticule(ax, scenario)
    (x0, _), (y0, _) = ax.get_xlim(), ax.get_ylim()
    lat_ticks = [
        (t, float(label.get_text().rstrip("°")))
        for t, label in zip(ax.get_yticks(), ax.get_yticklabels(), strict=True)
    ]
    lon_ticks = [
        (t, float(label.get_text().rstrip("°")))
        for t, label in zip(ax.get_xticks(), ax.get_xticklabels(), strict=True)
    ]
    assert len(lat_ticks) >= 4 and len(lon_ticks) >= 4, (lat_ticks, lon_ticks)
    for north_km, lat_deg in lat_ticks:  # on the left edge, east = x0
        assert float(local_to_geodetic(scenario.origin, north_km, x0).lat_deg) == pytest.approx(
            lat_deg, abs=2e-3
        )
    for east_km, lon_deg in lon_ticks:  # on the bottom edge, north = y0
        assert float(local_to_geodetic(scenario.origin, y0, east_km).lon_deg) == pytest.approx(
            lon_deg, abs=2e-3
        )
    # The km stay on the other two sides; the view is not moved by the lines drawn.
    assert ax.get_xlim() == (-160.0, 110.0) and ax.get_ylim() == (-120.0, 240.0)
    assert ax.get_xlabel() == "longitude (WGS84)" and ax.get_ylabel() == "latitude (WGS84)"
    plt.close(fig)


def test_the_legend_names_the_track_route_zones_radars_points_and_crossings() -> None:
    labels = [h.get_label() for h in legend_handles()]
    assert labels == [
        "planned track (colour: PND)", "straight route", "engagement zone", "radar",
        "route point", "nose-in crossing", "tail-out crossing", "beam crossing",
    ]  # fmt: skip
