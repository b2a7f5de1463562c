"""The reference evaluator: scores a sampled flight on the tables themselves (README).

PD of each radar from the ``table`` guidance model at every sample, 0 outside the engagement zone;
PND = prod (1 - PD_k); cumulative detection probability
P = 1 - exp(-integral sum_k -ln(1 - min(PD_k, 0.99)) / scan_period_k dt), each scan an independent
look; time inside any zone; per-radar worst PD and closest approach; and the flight's kinematics.
Tracks must be sampled at 1 s or finer (:func:`resample_polyline` makes such samples for a
waypoint route).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from pydantic import ConfigDict
from pydantic.dataclasses import dataclass as pydantic_dataclass

from planner.arrays import FloatArray
from planner.detection import PD_CAP, engagement_masked_pd
from planner.geometry import RadarGeometry, radar_geometry
from planner.guidance import load_guidance
from planner.limits import LimitMargins, limit_margins
from planner.scenario import Radar, Scenario, Vehicle
from planner.track import MAX_SAMPLE_SPACING_S, TrackSamples, curvature_per_km, time_integral

_STRICT = ConfigDict(extra="forbid")


@pydantic_dataclass(frozen=True, config=_STRICT)
class RadarMetrics:
    """What one radar saw of the flight."""

    name: str
    max_pd: float
    closest_horizontal_km: float
    time_in_zone_s: float
    expected_detections: float


@pydantic_dataclass(frozen=True, config=_STRICT)
class FlightMetrics:
    """Reference-evaluated score of a flight (validated when a plan file is read)."""

    mission_time_s: float
    path_length_km: float
    detection_probability: float
    expected_detections: float
    pnd_min: float
    pnd_mean: float
    time_in_zones_s: float
    speed_min_km_s: float
    speed_max_km_s: float
    max_curvature_per_km: float
    curvature_limit_per_km: float
    radars: list[RadarMetrics]
    #: Worst margins against the vehicle's limits (:mod:`planner.limits`); None in documents
    #: written before they were recorded.
    limits: LimitMargins | None = None

    def to_json(self) -> dict[str, Any]:
        """Plain-dict form."""
        return asdict(self)


def score_track(samples: TrackSamples, scenario: Scenario) -> FlightMetrics:
    """:func:`evaluate_track` with the scenario's radars and vehicle."""
    return evaluate_track(samples, scenario.radars, scenario.vehicle)


@dataclass(frozen=True)
class DetectionProfile:
    """Reference signature, PD and ranges of every radar at every sample (radars first)."""

    signature: FloatArray
    pd: FloatArray
    horizontal_range_km: FloatArray

    @property
    def pnd(self) -> FloatArray:
        """Probability of not being detected at each sample (Eq. 16)."""
        out: FloatArray = np.prod(1.0 - self.pd, axis=0)
        return out


def radar_geometry_along(samples: TrackSamples, radar: Radar, altitude_km: float) -> RadarGeometry:
    """Return the radar's aspect, elevation and ranges at every sample of a level flight."""
    return radar_geometry(
        samples.north_km, samples.east_km, altitude_km,
        samples.velocity_north_km_s, samples.velocity_east_km_s,
        radar.north_km, radar.east_km, radar.up_km,
    )  # fmt: skip


def detection_profile(
    samples: TrackSamples, radars: list[Radar], altitude_km: float
) -> DetectionProfile:
    """Evaluate the reference model (tables, engagement zones) along the samples."""
    table = load_guidance("table")
    shape = (len(radars), samples.t_s.size)
    signature, pd, horizontal = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for k, radar in enumerate(radars):
        geo = radar_geometry_along(samples, radar, altitude_km)
        signature[k] = table.signature(geo.elevation_rad, geo.azimuth_rad)
        pd[k] = engagement_masked_pd(
            table.pd(signature[k], geo.slant_range_km),
            geo.horizontal_range_km,
            radar.engagement_radius_km,
        )
        horizontal[k] = geo.horizontal_range_km
    return DetectionProfile(signature, pd, horizontal)


def evaluate_track(samples: TrackSamples, radars: list[Radar], vehicle: Vehicle) -> FlightMetrics:
    """Score a sampled flight with the reference evaluator, and check the vehicle's limits.

    Raises
    ------
    ValueError
        If the samples are spaced more than 1 s apart (the score would not be comparable).
    """
    t = samples.t_s
    if t.size > 1 and float(np.max(np.diff(t))) > MAX_SAMPLE_SPACING_S + 1e-9:
        raise ValueError(
            f"samples.t_s: got spacing up to {float(np.max(np.diff(t))):.3f} s, expected at most "
            f"{MAX_SAMPLE_SPACING_S} s"
        )
    profile = detection_profile(samples, radars, vehicle.altitude_km)
    hazard_total = np.zeros(t.size)
    in_any = np.zeros(t.size, dtype=bool)
    per_radar = []
    for k, radar in enumerate(radars):
        pd = profile.pd[k]
        hazard = -np.log(1 - np.minimum(pd, PD_CAP)) / radar.scan_period_s
        inside = profile.horizontal_range_km[k] <= radar.engagement_radius_km
        hazard_total += hazard
        in_any |= inside
        per_radar.append(
            RadarMetrics(
                name=radar.name or f"R{k + 1}",
                max_pd=float(np.max(pd)) if pd.size else 0.0,
                closest_horizontal_km=float(np.min(profile.horizontal_range_km[k])),
                time_in_zone_s=time_integral(inside.astype(float), t),
                expected_detections=time_integral(hazard, t),
            )
        )
    pnd = profile.pnd
    expected = time_integral(hazard_total, t)
    speed = samples.speed_km_s
    curvature = curvature_per_km(samples)
    return FlightMetrics(
        mission_time_s=float(t[-1] - t[0]) if t.size else 0.0,
        path_length_km=float(np.sum(np.hypot(np.diff(samples.north_km), np.diff(samples.east_km)))),
        detection_probability=float(1 - np.exp(-expected)),
        expected_detections=expected,
        pnd_min=float(np.min(pnd)),
        pnd_mean=time_integral(pnd, t) / max(float(t[-1] - t[0]), 1e-12) if t.size > 1 else 1.0,
        time_in_zones_s=time_integral(in_any.astype(float), t),
        speed_min_km_s=float(np.min(speed)),
        speed_max_km_s=float(np.max(speed)),
        max_curvature_per_km=float(np.max(curvature)),
        curvature_limit_per_km=1.0 / vehicle.min_turn_radius_km,
        radars=per_radar,
        limits=limit_margins(samples, vehicle, curvature),
    )
