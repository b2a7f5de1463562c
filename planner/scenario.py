"""The mission document: a validated pydantic model (the public contract of CLI and HTTP API).

Coordinates are local north/east in km about ``origin``; radars stand on the ground by default.
Unknown fields are rejected everywhere, and every error names its field and the value received.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from planner.detection import DEFAULT_ENGAGEMENT_RADIUS_KM
from planner.guidance import GUIDANCE_NAMES

#: The paper's three experiments, and ``sitl``: a mission scaled to ArduPlane SITL's default plane
#: (100 m, 16-25 m/s, a few km; it takes off and ends in a loiter) that the tests fly there.
BUILTIN_SCENARIOS = ("fig7", "fig8", "fig9", "sitl")


#: Local coordinates reach this far from the origin: the paper's flat model, and the azimuthal
#: equidistant frame it is mapped with, are meant for a theatre, not a hemisphere.
MAX_LOCAL_KM = 5000.0
LocalKm = Annotated[float, Field(ge=-MAX_LOCAL_KM, le=MAX_LOCAL_KM)]
#: IPOPT options a scenario may set (the rest could write files or load other libraries).
IPOPT_OPTIONS = frozenset({
    "tol", "acceptable_tol", "acceptable_iter", "constr_viol_tol", "dual_inf_tol",
    "mu_strategy", "mu_init", "mu_oracle", "nlp_scaling_method", "bound_push", "bound_frac",
    "hessian_approximation", "limited_memory_max_history", "max_soc", "print_level",
    "warm_start_init_point", "obj_scaling_factor",
})  # fmt: skip


class StrictModel(BaseModel):
    """Base of every lowobs document: unknown fields are errors, and values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def validation_problems(exc: ValidationError, document: str = "document", limit: int = 5) -> str:
    """Return the first validation errors: each field, the value received, what was wrong."""
    return "; ".join(
        f"{'.'.join(str(part) for part in error['loc']) or document}: {error['type']} "
        f"({error['msg']})"
        + ("" if error["type"] == "missing" else f", got {repr(error.get('input'))[:80]}")
        for error in exc.errors()[:limit]
    )


class Origin(StrictModel):
    """Geodetic anchor of the local north/east frame (WGS84), and the vehicle's home.

    ``alt_m`` is the height above mean sea level (AMSL), as autopilots and QGroundControl give a
    home; ``geoid_height_m`` is the geoid's height above the WGS84 ellipsoid there (EGM96 N, about
    -33 m at 35 N 117 W; 0 unless known), so the ellipsoid height that GeoJSON means is
    ``alt_m + geoid_height_m``.
    """

    lat_deg: Annotated[float, Field(ge=-90, le=90)]
    lon_deg: Annotated[float, Field(ge=-180, le=180)]
    alt_m: Annotated[float, Field(ge=-500, le=10_000)] = 0.0
    geoid_height_m: Annotated[float, Field(ge=-120, le=100)] = 0.0

    @property
    def ellipsoid_height_m(self) -> float:
        """Height of the origin above the WGS84 ellipsoid."""
        return self.alt_m + self.geoid_height_m


class Vehicle(StrictModel):
    """Flight limits of the aircraft (constant altitude, zero pitch and bank: the paper's model)."""

    altitude_km: Annotated[float, Field(gt=0, le=30)]
    speed_min_km_s: Annotated[float, Field(ge=1e-3, le=1.0)]
    speed_max_km_s: Annotated[float, Field(gt=0, le=1.0)]
    min_turn_radius_km: Annotated[float, Field(gt=0, le=1000)]
    initial_heading_deg: Annotated[float, Field(ge=-360, le=360)] | None = None

    @model_validator(mode="after")
    def _speeds_ordered(self) -> Vehicle:
        if self.speed_min_km_s > self.speed_max_km_s:
            raise ValueError(
                f"vehicle.speed_min_km_s: got {self.speed_min_km_s}, expected at most "
                f"speed_max_km_s = {self.speed_max_km_s}"
            )
        return self


class Radar(StrictModel):
    """A ground radar; all radars share the paper's signature and detection tables."""

    name: Annotated[str, Field(max_length=100)] = ""
    north_km: LocalKm
    east_km: LocalKm
    up_km: Annotated[float, Field(ge=-1, le=30)] = 0.0
    engagement_radius_km: Annotated[float, Field(gt=0, le=1000)] = DEFAULT_ENGAGEMENT_RADIUS_KM
    scan_period_s: Annotated[float, Field(gt=0, le=3600)] = 10.0


class RoutePoint(StrictModel):
    """A waypoint of the coarse route (base, waypoints, targets)."""

    name: Annotated[str, Field(max_length=100)] = ""
    north_km: LocalKm
    east_km: LocalKm


class MissionEnds(StrictModel):
    """How the flight starts and ends (what happens before the first leg and after the last).

    ``takeoff``: the mission begins with a take-off from the vehicle's home and a climb to the
    plan's altitude along the runway heading; the route's first point is where the climb-out
    ends, so place it ahead of home. ``finish``: ``loiter`` (default) circles the last point, or
    the nearest point whose loiter circle clears every engagement zone when the last point lies
    in one (a leg to it is planned like any other); ``return`` plans one more leg back to the
    route's first point and loiters there. Either way the mission never ends in the autopilot's
    own return (ArduPlane's RTL flies straight home across whatever zones lie between).
    """

    takeoff: bool = False
    finish: Literal["loiter", "return"] = "loiter"
    #: Radius of the final loiter; None: twice the vehicle's minimum turn radius.
    loiter_radius_km: Annotated[float, Field(gt=0, le=100)] | None = None


class Objective(StrictModel):
    """What a leg minimises.

    ``risk`` (default): W_t T + W_r * integral of sum_k -ln(1 - PD_k) / scan_period_k dt, the
    expected number of detecting scans (bounded below, so the problem has a minimiser).
    ``paper``: W_t T + integral of (W_u v^2 - W_p PND) dt (Sec. III.D); it is unbounded below
    unless W_p < W_t + W_u v_min^2 (README: Planning a mission), which is checked.
    """

    kind: Literal["risk", "paper"] = "risk"
    time_weight: Annotated[float, Field(ge=0, le=1e9)] = 1.0
    risk_weight: Annotated[float, Field(ge=0, le=1e9)] = 3000.0
    speed_weight: Annotated[float, Field(ge=0, le=1e9)] = 0.0
    pnd_weight: Annotated[float, Field(ge=0, le=1e9)] = 0.5


class Temporal(StrictModel):
    """Temporal observability events of Sec. II.B / III.C (Fig. 3)."""

    enabled: bool = False
    events_per_leg: Annotated[int, Field(ge=2, le=12)] = 6
    high_pnd_signature_max: Annotated[float, Field(gt=0, le=1)] = 1e-3
    low_pnd_max_fraction: Annotated[float, Field(gt=0, le=1)] = 0.2


class SolverOptions(StrictModel):
    """Transcription sizes and solve limits."""

    intervals: Annotated[int, Field(ge=1, le=200)] = 10
    order: Annotated[int, Field(ge=3, le=8)] = 5
    smoothness: Annotated[int, Field(ge=1, le=7)] = 4
    collocation_points: Annotated[int, Field(ge=10, le=1000)] = 50
    constraint_points: Annotated[int, Field(ge=10, le=2000)] = 100
    #: Limit points the solver may add where the flown samples (<= 1 s apart) break a limit,
    #: and how many rounds of adding and re-solving it may take (README: Limits).
    added_limit_points: Annotated[int, Field(ge=0, le=200)] = 24
    limit_rounds: Annotated[int, Field(ge=0, le=10)] = 3
    #: Each repair round warm-starts IPOPT from the last round's primal-dual point, not from
    #: its primal point alone. Re-plans in flight set it (README: Limits): 26 repairs (fig9's
    #: plan solved twice, 30 of its pop-up re-plans) took 651 iterations against 1,057, at the
    #: same median cost (-4.0 % .. +3.9 %). Off for plans: on fig9 leg 1's repair ends 0.4 %
    #: cheaper and sends leg 2 into a worse basin (the plan 14 % faster but 0.8 % dearer,
    #: 431.7k against 428.5k; 125.4 detecting scans against 124.3).
    warm_repair: bool = False
    corridor_km: Annotated[float, Field(gt=0, le=10_000)] = 80.0
    final_radius_km: Annotated[float, Field(gt=0, le=1000)] = 0.5
    final_heading_tolerance_deg: Annotated[float, Field(gt=0, le=180)] = 60.0
    max_iterations: Annotated[int, Field(ge=1, le=100_000)] = 500
    max_wall_time_s: Annotated[float, Field(gt=0, le=3600)] = 5.0
    multistart: bool = True
    #: Initial guesses solved at the same time (threads; each solve of a compiled NLP in a solver
    #: worker process where they run: CasADi holds the GIL during a solve).
    parallel_starts: Annotated[int, Field(ge=1, le=64)] = 2
    #: Extra IPOPT options, limited to :data:`IPOPT_OPTIONS` (no file output, no other solver).
    ipopt: dict[str, float | int | str] = Field(default_factory=dict)

    @field_validator("ipopt")
    @classmethod
    def _known_ipopt_options(
        cls, value: dict[str, float | int | str]
    ) -> dict[str, float | int | str]:
        unknown = sorted(set(value) - IPOPT_OPTIONS)
        if unknown:
            raise ValueError(
                f"solver.ipopt: got option(s) {unknown}, expected only {sorted(IPOPT_OPTIONS)}"
            )
        for name, option in value.items():
            if isinstance(option, float) and not math.isfinite(option):
                raise ValueError(f"solver.ipopt.{name}: got {option}, expected a finite number")
        return value

    @model_validator(mode="after")
    def _smoothness_below_order(self) -> SolverOptions:
        if self.smoothness < 2:
            raise ValueError(
                f"solver.smoothness: got {self.smoothness}, expected >= 2: the transcription "
                "takes second derivatives of the flat outputs (turn rate, curvature), which a "
                "spline that is only continuous at its knots does not have"
            )
        if self.smoothness >= self.order:
            raise ValueError(
                f"solver.smoothness: got {self.smoothness}, expected less than order = {self.order}"
            )
        return self


class Scenario(StrictModel):
    """A mission: origin, vehicle, radars, coarse route and how to plan it."""

    name: Annotated[str, Field(max_length=200)] = "scenario"
    origin: Origin
    vehicle: Vehicle
    radars: Annotated[list[Radar], Field(max_length=200)] = Field(default_factory=list)
    route: Annotated[list[RoutePoint], Field(min_length=2, max_length=200)]
    objective: Objective = Field(default_factory=Objective)
    temporal: Temporal = Field(default_factory=Temporal)
    solver: SolverOptions = Field(default_factory=SolverOptions)
    guidance: str = "ann_log"
    ends: MissionEnds = Field(default_factory=MissionEnds)

    @property
    def loiter_radius_km(self) -> float:
        """Radius of the final loiter (:class:`MissionEnds`)."""
        radius = self.ends.loiter_radius_km
        return radius if radius is not None else 2.0 * self.vehicle.min_turn_radius_km

    def with_turn_radius_margin(self, factor: float) -> Scenario:
        """Return this mission planned for turns ``factor`` times as wide as the airframe's.

        A margin for the autopilot's tracking: L1 guidance entering an arc turns tighter than
        the arc for a moment, so a plan at the minimum radius is flown tighter than it
        (README, Live: fig9 on the mock holds the airframe's radius at every splice at 1.15).
        The flown track is still judged against this scenario's vehicle.
        """
        turn = {"min_turn_radius_km": factor * self.vehicle.min_turn_radius_km}
        vehicle = Vehicle.model_validate({**self.vehicle.model_dump(), **turn})
        return self.model_copy(update={"vehicle": vehicle})

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if self.guidance not in GUIDANCE_NAMES:
            raise ValueError(
                f"guidance: got {self.guidance!r}, expected one of {list(GUIDANCE_NAMES)}"
            )
        for i in range(1, len(self.route)):
            a, b = self.route[i - 1], self.route[i]
            if (a.north_km - b.north_km) ** 2 + (a.east_km - b.east_km) ** 2 < 1e-6:
                raise ValueError(
                    f"route[{i}]: got the same point as route[{i - 1}] "
                    f"({b.north_km}, {b.east_km}), expected consecutive points to differ"
                )
        if self.temporal.enabled and not self.radars:
            raise ValueError(
                "temporal.enabled: got true, no radar; expected at least one radar: the "
                "observability events alternate high- and low-PND periods inside radar zones"
            )
        objective, vehicle = self.objective, self.vehicle
        if objective.kind == "paper":
            bound = objective.time_weight + objective.speed_weight * vehicle.speed_min_km_s**2
            if objective.pnd_weight >= bound:
                raise ValueError(
                    f"objective.pnd_weight: got {objective.pnd_weight}, expected less than "
                    f"time_weight + speed_weight * speed_min_km_s^2 = {bound:.6g}: otherwise the "
                    "paper's cost falls without limit as the flight is stretched"
                )
        return self


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name (``fig7``, ``fig8``, ``fig9``) or a JSON file by path.

    Raises
    ------
    FileNotFoundError
        If it is neither a built-in name nor an existing file.
    pydantic.ValidationError
        If the document is invalid; the message names each offending field.
    """
    text: str
    if str(name_or_path) in BUILTIN_SCENARIOS:
        resource = resources.files("planner").joinpath("data", "scenarios", f"{name_or_path}.json")
        text = resource.read_text(encoding="utf-8")
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise FileNotFoundError(
                f"scenario: got {str(name_or_path)!r}, expected a built-in name "
                f"{list(BUILTIN_SCENARIOS)} or a path to a JSON file"
            )
        text = path.read_text(encoding="utf-8")
    return Scenario.model_validate(json.loads(text))
