"""Figures of planned missions, like the paper's Figs. 7-12."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; no display on a server
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from planner.arrays import FloatArray
from planner.crossings import zone_crossings
from planner.evaluation import FlightMetrics, detection_profile, score_track
from planner.geodesy import geodetic_to_local, local_to_geodetic
from planner.mission import MissionPlan
from planner.rendering import literal, rendered
from planner.scenario import Scenario
from planner.track import TrackSamples, resample_polyline


def draw_scenario(ax: Any, scenario: Scenario) -> None:
    """Draw radars, dashed engagement circles and the labelled straight route on ``ax``."""
    for k, radar in enumerate(scenario.radars):
        ax.add_patch(
            Circle(
                (radar.east_km, radar.north_km),
                radar.engagement_radius_km,
                fill=False,
                ls="--",
                color="firebrick",
                lw=1.2,
            )
        )
        ax.plot(radar.east_km, radar.north_km, "^", color="firebrick", ms=9)
        ax.annotate(
            literal(radar.name or f"R{k + 1}"),
            (radar.east_km, radar.north_km),
            textcoords="offset points",
            xytext=(6, -12),
            color="firebrick",
        )
    route = np.array([(p.east_km, p.north_km) for p in scenario.route])
    ax.plot(route[:, 0], route[:, 1], ":", color="grey", lw=1, label="straight route")
    for p in scenario.route:
        ax.plot(p.east_km, p.north_km, "ks", ms=5)
        ax.annotate(
            literal(p.name),
            (p.east_km, p.north_km),
            textcoords="offset points",
            xytext=(5, 5),
            fontweight="bold",
        )


#: Marker colours of the zone crossings (the operator map's too).
CROSSING_COLOURS = {"nose-in": "#1b5e20", "tail-out": "#4a148c", "beam": "#e65100"}
#: Graticule steps tried (degrees), the first that gives at most this many lines per axis.
GRATICULE_STEPS_DEG = (0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0)
GRATICULE_MAX_LINES = 8


def draw_crossings(ax: Any, samples: TrackSamples, scenario: Scenario) -> None:
    """Mark where the track crosses zone edges: nose-in entries, tail-out exits, beam."""
    for crossing in zone_crossings(samples, scenario.radars, scenario.vehicle.altitude_km):
        ax.plot(
            crossing.east_km, crossing.north_km, "o", ms=7, mfc="white", mew=2,
            mec=CROSSING_COLOURS[crossing.aspect], zorder=5,
        )  # fmt: skip


def draw_graticule(ax: Any, scenario: Scenario) -> None:
    """Latitude/longitude lines over the km plot, labelled in degrees where they meet the axes.

    The scenario frame is azimuthal equidistant about the origin, so the lines are curves: the
    bottom and left axes are labelled where each meets them, and km stay on the top and right.
    """
    origin = scenario.origin
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    edge_e = np.concatenate(
        [np.linspace(x0, x1, 60), np.full(60, x1), np.linspace(x1, x0, 60), np.full(60, x0)]
    )
    edge_n = np.concatenate(
        [np.full(60, y0), np.linspace(y0, y1, 60), np.full(60, y1), np.linspace(y1, y0, 60)]
    )
    edge = local_to_geodetic(origin, edge_n, edge_e)
    lat_range = (float(edge.lat_deg.min()), float(edge.lat_deg.max()))
    lon_range = (float(edge.lon_deg.min()), float(edge.lon_deg.max()))
    span = max(lat_range[1] - lat_range[0], lon_range[1] - lon_range[0])
    step = next((s for s in GRATICULE_STEPS_DEG if span / s <= GRATICULE_MAX_LINES), 10.0)
    digits = 2 if step < 0.5 else 1
    ticks: dict[str, tuple[list[float], list[str]]] = {"x": ([], []), "y": ([], [])}

    def values(span: tuple[float, float]) -> FloatArray:
        out: FloatArray = np.arange(np.ceil(span[0] / step) * step, span[1], step)
        return out

    # Parallels meet the left edge (east = x0), meridians the bottom (north = y0).
    lines = [
        ("y", lat, np.full(200, lat), np.linspace(*lon_range, 200)) for lat in values(lat_range)
    ]
    lines += [
        ("x", lon, np.linspace(*lat_range, 200), np.full(200, lon)) for lon in values(lon_range)
    ]
    for axis, degrees, lats, lons in lines:
        north, east, _ = geodetic_to_local(origin, lats, lons)
        ax.plot(east, north, color="0.6", lw=0.6, zorder=0)
        along, across, edge = (east, north, x0) if axis == "y" else (north, east, y0)
        if along.min() <= edge <= along.max():
            ticks[axis][0].append(float(np.interp(edge, along, across)))
            ticks[axis][1].append(f"{degrees:.{digits}f}°")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xticks(*ticks["x"])
    ax.set_yticks(*ticks["y"])
    ax.set(xlabel="longitude (WGS84)", ylabel="latitude (WGS84)")
    identity = (lambda v: v, lambda v: v)
    ax.secondary_xaxis("top", functions=identity).set_xlabel("east of the origin (km)")
    ax.secondary_yaxis("right", functions=identity).set_ylabel("north of the origin (km)")


def legend_handles() -> list[Line2D]:
    """Return the legend entries of a plan figure (proxies: the track is a coloured collection)."""
    return [
        Line2D([], [], color="#1a9850", lw=2.5, label="planned track (colour: PND)"),
        Line2D([], [], color="grey", ls=":", lw=1, label="straight route"),
        Line2D([], [], color="firebrick", ls="--", lw=1.2, label="engagement zone"),
        Line2D([], [], color="firebrick", marker="^", ls="", ms=9, label="radar"),
        Line2D([], [], color="k", marker="s", ls="", ms=5, label="route point"),
        *(
            Line2D(
                [],
                [],
                marker="o",
                ls="",
                ms=7,
                mfc="white",
                mew=2,
                mec=colour,
                label=f"{aspect} crossing",
            )
            for aspect, colour in CROSSING_COLOURS.items()
        ),
    ]


def plot_mission(plan: MissionPlan, path: Path) -> Path:
    """Plot a mission: ground track coloured by PND, radars, zones, route; PND and s over time."""
    return plot_flight(plan.scenario, plan.samples, path, plan.metrics, plan.straight_line_metrics)


@rendered
def plot_flight(
    scenario: Scenario,
    samples: TrackSamples,
    path: Path,
    metrics: FlightMetrics | None = None,
    straight_line_metrics: FlightMetrics | None = None,
) -> Path:
    """Plot any sampled flight of ``scenario`` (metrics computed by the reference evaluator)."""
    if metrics is None:
        metrics = score_track(samples, scenario)
    if straight_line_metrics is None:
        corners = [(p.north_km, p.east_km) for p in scenario.route]
        straight = resample_polyline(corners, scenario.vehicle.speed_max_km_s)
        straight_line_metrics = score_track(straight, scenario)
    profile = detection_profile(samples, scenario.radars, scenario.vehicle.altitude_km)
    fig, (ax, ax_t) = plt.subplots(2, 1, figsize=(9, 11), gridspec_kw={"height_ratios": [3, 1.2]})
    draw_scenario(ax, scenario)
    points = np.column_stack([samples.east_km, samples.north_km])
    segments = np.stack([points[:-1], points[1:]], axis=1)
    pnd = profile.pnd if scenario.radars else np.ones(samples.t_s.size)
    lines = LineCollection(list(segments), cmap="RdYlGn", norm=Normalize(0, 1), lw=2.5)
    lines.set_array(pnd[:-1])
    ax.add_collection(lines)
    fig.colorbar(lines, ax=ax, label="PND (reference evaluator)", shrink=0.8, pad=0.1)
    draw_crossings(ax, samples, scenario)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.05)
    draw_graticule(ax, scenario)
    m, s = metrics, straight_line_metrics
    ax.set_title(
        f"{literal(scenario.name)} ({scenario.guidance}): P(detect) {m.detection_probability:.3g} "
        f"(straight {s.detection_probability:.3g}), {m.mission_time_s:.0f} s, "
        f"{m.path_length_km:.0f} km"
    )
    # Below the map, so that it never hides the track.
    ax.legend(
        handles=legend_handles(),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.09),
        ncols=4,
        fontsize=8,
    )
    ax_t.plot(samples.t_s, pnd, color="seagreen", label="PND")
    ax_t.set(xlabel="mission time (s)", ylabel="PND", ylim=(-0.02, 1.02))
    ax_s = ax_t.twinx()
    if scenario.radars:
        # The signature counts only where a radar can engage: the max over radars whose zone
        # the aircraft is in (gaps elsewhere).
        radii = np.array([[r.engagement_radius_km] for r in scenario.radars])
        engaged = np.where(profile.horizontal_range_km <= radii, profile.signature, np.nan)
        shown = np.full(samples.t_s.size, np.nan)
        any_engaged = ~np.all(np.isnan(engaged), axis=0)
        shown[any_engaged] = np.nanmax(engaged[:, any_engaged], axis=0)
        ax_s.semilogy(samples.t_s, shown, color="purple", lw=0.8, label="max signature in zones")
    ax_s.set_ylim(1e-5, 2.0)
    ax_s.set_ylabel("max signature s", color="purple")
    ax_t.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["draw_graticule", "legend_handles", "plot_flight", "plot_mission"]
