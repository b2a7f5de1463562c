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
from matplotlib.patches import Circle

from planner.evaluation import FlightMetrics, detection_profile, score_track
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
    fig.colorbar(lines, ax=ax, label="PND (reference evaluator)", shrink=0.8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set(xlabel="east (km)", ylabel="north (km)")
    m, s = metrics, straight_line_metrics
    ax.set_title(
        f"{literal(scenario.name)} ({scenario.guidance}): P(detect) {m.detection_probability:.3g} "
        f"(straight {s.detection_probability:.3g}), {m.mission_time_s:.0f} s, "
        f"{m.path_length_km:.0f} km"
    )
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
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


__all__ = ["plot_flight", "plot_mission"]
