"""NTG-style transcription of one leg into a CasADi NLP, built once per problem shape.

Decision variables: the B-spline coefficients of the flat outputs n(tau), e(tau) and the final
time T (tau = t / T, Eqs. 8-9). Constraints at collocation points: speed bounds, curvature (minimum
turn radius), the corridor about the reference straight line, final position within a radius and
final heading toward the next waypoint; initial position by bounds, initial heading and speed by
constraints whose bounds are switched per solve. Radars, endpoints, limits and weights are NLP
parameters, so one compiled problem serves every leg of the same shape.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from planner.compiled_nlp import compile_nlp
from planner.detection import PD_LOG_CAP
from planner.flat_basis import FlatBasis, FloatArray
from planner.geometry import radar_geometry
from planner.guidance import load_guidance
from planner.scenario import Objective, Radar, SolverOptions, Temporal, Vehicle

#: Width (km) of the smooth step that stands in for the engagement zone's edge in the optimiser.
ZONE_EDGE_WIDTH_KM = 0.5
_RADAR_FIELDS = 5  # north, east, up, engagement radius, scan period
#: Width (in tau) of the smooth steps that switch the signature limit at event times.
EVENT_EDGE_WIDTH_TAU = 0.01


@dataclass(frozen=True)
class LegShape:
    """Everything that fixes the NLP's structure; legs with equal shapes share one solver."""

    n_radars: int
    intervals: int
    order: int
    smoothness: int
    collocation_points: int
    constraint_points: int
    guidance: str
    objective: str
    temporal_events: int = 0

    @property
    def identifier(self) -> str:
        """A C identifier naming this shape (for compiled libraries)."""
        fields = (
            f"r{self.n_radars}", f"l{self.intervals}", f"k{self.order}", f"m{self.smoothness}",
            f"c{self.collocation_points}", f"q{self.constraint_points}", self.guidance,
            self.objective, f"ev{self.temporal_events}",
        )  # fmt: skip
        return "leg_" + "_".join(re.sub(r"\W", "_", f) for f in fields)

    @classmethod
    def of(
        cls,
        n_radars: int,
        solver: SolverOptions,
        guidance: str,
        objective: Objective,
        temporal: Temporal | None = None,
    ) -> LegShape:
        """Shape of a leg with these settings."""
        return cls(
            n_radars,
            solver.intervals,
            solver.order,
            solver.smoothness,
            solver.collocation_points,
            solver.constraint_points,
            guidance,
            objective.kind,
            temporal.events_per_leg if temporal is not None and temporal.enabled else 0,
        )


@dataclass(frozen=True)
class LegBoundary:
    """Where a leg starts and ends.

    Attributes
    ----------
    start_km, end_km
        (north, east) of the leg's endpoints.
    next_direction
        Unit (north, east) direction the aircraft should head at the end (toward the next
        waypoint, or along the leg on the last one).
    initial_velocity_km_s
        (north, east) velocity to start with (receding horizon), or None.
    initial_heading_rad
        Heading to start with when no velocity is imposed, or None (free).
    """

    start_km: tuple[float, float]
    end_km: tuple[float, float]
    next_direction: tuple[float, float]
    initial_velocity_km_s: tuple[float, float] | None = None
    initial_heading_rad: float | None = None

    @property
    def length_km(self) -> float:
        """Straight-line length of the leg."""
        return math.dist(self.start_km, self.end_km)


@dataclass(frozen=True)
class LegProblem:
    """One leg as data: where it runs, who flies, who watches, what it minimises, how to solve."""

    boundary: LegBoundary
    vehicle: Vehicle
    radars: list[Radar]
    objective: Objective
    solver: SolverOptions
    temporal: Temporal = field(default_factory=Temporal)


@dataclass
class LegSolution:
    """Outcome of one IPOPT solve of a leg.

    Attributes
    ----------
    success
        IPOPT reported success (``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``).
    ipopt_status
        IPOPT's return status string.
    iterations, solve_time_s, cost
        IPOPT iteration count, wall time of the solve, final objective.
    final_time_s
        T.
    coefficients_north, coefficients_east
        Flat-output coefficients.
    event_times_s
        Times (from the leg start) where the temporal periods begin: high-PND periods start at
        even indices, low-PND ones at odd indices (empty without temporal constraints).
    x, lam_g, lam_x
        Raw primal and dual solution (for warm starts).
    """

    success: bool
    ipopt_status: str
    iterations: int
    solve_time_s: float
    cost: float
    final_time_s: float
    coefficients_north: FloatArray
    coefficients_east: FloatArray
    event_times_s: FloatArray
    x: FloatArray = field(repr=False)
    lam_g: FloatArray = field(repr=False)
    lam_x: FloatArray = field(repr=False)


class LegTranscription:
    """The compiled NLP of one leg shape.

    Build once (``LegTranscription(shape)``: the graph in 0.01 s, its functions compiled to C in
    4-6 s the first time a shape is met and loaded from the cache after that, see
    planner.compiled_nlp; ``bench/bench_legs.py`` prints these), then call :meth:`solve` with each
    leg's data.
    """

    def __init__(self, shape: LegShape) -> None:
        t0 = time.perf_counter()
        self.shape = shape
        self.basis = FlatBasis.ntg(shape.intervals, shape.order, shape.smoothness)
        self.tau = np.linspace(0.0, 1.0, shape.collocation_points)  # cost quadrature
        # Kinematic limits are cheap to check, so they get a finer grid than the detection cost:
        # a spline can overshoot a bound between points (seen: 2 % in speed at 16 s spacing;
        # 100 points keep fig7-9 within 0.1 %).
        self.tau_limits = np.linspace(0.0, 1.0, shape.constraint_points)
        self._params = self._parameter_layout()
        self._model = load_guidance(shape.guidance)
        p = self.basis.n_coefficients
        n_pts = shape.collocation_points
        # Scaled unknowns: c = start + L * xi (km), T = (L / v_max) * theta (s), all O(1).
        # x = [xi_n (p), xi_e (p), theta, event durations (temporal_events, fractions of the leg),
        #      lifted (n, e, dn/dtau, de/dtau) / L at each cost point (4 per point, with radars)]
        self.event_slice = slice(2 * p + 1, 2 * p + 1 + shape.temporal_events)
        n_core = self.event_slice.stop
        self.n_lifted = 4 * n_pts if shape.n_radars else 0
        x = ca.MX.sym("x", n_core + self.n_lifted)
        par = ca.MX.sym("par", self._params["size"])
        pv = self._getter(par)
        length, t_ref = pv("length_scale"), pv("time_scale")
        xi_n, xi_e = x[:p], x[p : 2 * p]
        final_time = t_ref * x[2 * p]
        start_n, start_e, end_n, end_e = pv("start_n"), pv("start_e"), pv("end_n"), pv("end_e")

        # Sparse: each point sees only the order-many coefficients around it, which keeps the
        # Jacobian and Hessian banded (a dense DM here would make IPOPT factor a dense KKT).
        def scaled_outputs(tau: FloatArray) -> tuple[Any, ...]:
            """(n - n0)/L, (e - e0)/L and their first two tau-derivatives at ``tau``, as rows."""
            rows = []
            for d in range(3):
                basis = ca.sparsify(ca.DM(self.basis.matrix(tau, d)))
                rows += [ca.mtimes(basis, xi_n).T, ca.mtimes(basis, xi_e).T]
            return tuple(rows)

        def outputs(tau: FloatArray) -> tuple[Any, ...]:
            """n, e (km) and their first two tau-derivatives (km) at ``tau``, as rows."""
            sn, se, *derivatives = scaled_outputs(tau)
            return (
                start_n + length * sn,
                start_e + length * se,
                *(length * d for d in derivatives),
            )

        n, e, dn, de, ddn, dde = outputs(self.tau_limits)
        speed_sq = (dn**2 + de**2) / final_time**2  # (km/s)^2
        un, ue = (end_n - start_n) / length, (end_e - start_e) / length
        vmax_sq = pv("speed_max") ** 2

        g: list[Any] = []
        self._g_names: list[tuple[str, int]] = []

        def add(name: str, expr: Any) -> None:
            expr = ca.vec(expr)
            g.append(expr)
            self._g_names.append((name, int(expr.numel())))

        # Every constraint is scaled to O(1), as the paper's W_v, W_c, W_r, W_f do.
        add("speed", speed_sq / vmax_sq)
        add("curvature", (dn * dde - de * ddn) * pv("turn_radius") / (dn**2 + de**2) ** 1.5)
        # Corridor on the control polygon: a B-spline lies in the convex hull of its coefficients,
        # so bounding the coefficients' offset bounds the whole curve's (p rows instead of one per
        # point, and no overshoot between points).
        add("corridor", (xi_n * ue - xi_e * un) * length / pv("corridor"))
        add(
            "final_position",
            ((n[-1] - end_n) ** 2 + (e[-1] - end_e) ** 2) / pv("final_radius") ** 2,
        )
        speed_end = ca.sqrt(dn[-1] ** 2 + de[-1] ** 2)
        add("final_heading", (dn[-1] * pv("next_n") + de[-1] * pv("next_e")) / speed_end)
        # Initial heading: velocity parallel to (cos h, sin h) and forward; bounds switch it off.
        speed_start = ca.sqrt(dn[0] ** 2 + de[0] ** 2)
        h_n, h_e = pv("heading_n"), pv("heading_e")
        add("initial_heading_cross", (dn[0] * h_e - de[0] * h_n) / speed_start)
        add("initial_heading_along", (dn[0] * h_n + de[0] * h_e) / speed_start)
        add("initial_speed", speed_sq[0] / vmax_sq)

        if self.n_lifted:
            # Lifting (as in lifted Newton / direct multiple shooting): the detection cost sees
            # per-point copies of position and velocity tied to the coefficients by linear
            # equalities, so its Hessian is block-diagonal (4x4 per point) instead of a dense
            # coupling of all coefficients; IPOPT's sparse KKT absorbs the extra rows. Measured on
            # fig7: Hessian evaluation 700k -> see bench/bench_legs.py.
            lifted = ca.reshape(x[n_core:], 4, n_pts)
            sn, se, sdn, sde, _, _ = scaled_outputs(self.tau)
            add("lift", lifted - ca.vertcat(sn, se, sdn, sde))
            qn = start_n + length * lifted[0, :]
            qe = start_e + length * lifted[1, :]
            qdn, qde = length * lifted[2, :], length * lifted[3, :]
        else:
            qn, qe, qdn, qde, _, _ = outputs(self.tau)
        running, signature_rows = self._running_cost(
            qn, qe, qdn, qde, (qdn**2 + qde**2) / final_time**2, pv
        )
        if shape.temporal_events:
            durations = x[self.event_slice]
            add("event_durations", ca.sum1(durations))
            # Sec. III.C: periods alternate high-PND (signature held below the limit) and
            # low-PND (any signature). A smooth indicator of "in a low-PND period" relaxes the
            # bound log10 s <= log10 s_max to log10 s <= 0 there; event times stay smooth
            # decision variables. Only signatures inside an engagement zone count.
            starts = ca.cumsum(ca.vertcat(0, durations))
            tau_row = ca.DM(self.tau).T
            low: Any = 0
            for i in range(1, shape.temporal_events, 2):
                # A period that closes the leg has no closing event (the durations sum to the
                # leg): a step at tau = 1 would relax the limit only halfway at the leg's end.
                closes_leg = i + 1 == shape.temporal_events
                low = (
                    low
                    + 0.5 * ca.tanh((tau_row - starts[i]) / EVENT_EDGE_WIDTH_TAU)
                    + (
                        0.5
                        if closes_leg
                        else -0.5 * ca.tanh((tau_row - starts[i + 1]) / EVENT_EDGE_WIDTH_TAU)
                    )
                )
            log_limit = pv("log_signature_max") * (1 - low)
            for inside, log_signature in signature_rows:
                add("signature_limit", inside * (log_signature - log_limit))
        weights = np.full(shape.collocation_points, 1.0 / (shape.collocation_points - 1))
        weights[[0, -1]] *= 0.5  # trapezoid in tau
        integral = final_time * ca.mtimes(ca.DM(weights).T, running.T)
        cost = (pv("time_weight") * final_time + integral) / t_ref
        self._nlp = {"x": x, "p": par, "f": cost, "g": ca.vertcat(*g)}
        self.n_x = int(x.numel())
        self.n_g = int(self._nlp["g"].numel())
        self.graph_time_s = time.perf_counter() - t0
        #: The NLP's functions as a compiled library (None: CasADi's virtual machine evaluates
        #: them); compiled once per machine and shape, see planner.compiled_nlp.
        self.compiled = compile_nlp(self._nlp, shape.identifier)
        self.library = self.compiled.library
        self._solvers: dict[tuple[tuple[str, Any], ...], list[ca.Function]] = {}
        self._lock = threading.Lock()
        self._build_lock = threading.Lock()

    def _getter(self, par: Any) -> Any:
        def pv(name: str) -> Any:
            start, length = self._params[name]
            return par[start] if length == 1 else par[start : start + length]

        return pv

    def _running_cost(
        self, n: Any, e: Any, dn: Any, de: Any, speed_sq: Any, pv: Any
    ) -> tuple[Any, list[tuple[Any, Any]]]:
        """Integrand of the objective at the collocation points (a row), per second of flight.

        Also returns, for each radar, the rows (smooth inside-zone indicator, log10 signature).

        The detection model is a per-point CasADi function mapped over the collocation points, so
        its Hessian is assembled from small per-point blocks rather than one big symbolic graph.
        """
        shape, model = self.shape, self._model
        n_pts = shape.collocation_points
        hazard: Any
        pnd: Any
        signature_rows: list[tuple[Any, Any]] = []
        if shape.n_radars == 0:
            hazard = ca.DM.zeros(1, n_pts)
            pnd = ca.DM.ones(1, n_pts)
        else:
            sym = ca.MX.sym if model._needs_mx else ca.SX.sym
            pn: Any = sym("n")
            pe: Any = sym("e")
            pdn: Any = sym("dn")
            pde: Any = sym("de")
            alt: Any = sym("alt")
            radar: Any = sym("radar", _RADAR_FIELDS)
            rn, re, ru, radius, scan = (radar[i] for i in range(_RADAR_FIELDS))
            geo = radar_geometry(pn, pe, alt, pdn, pde, rn, re, ru)
            horizontal = ca.sqrt((rn - pn) ** 2 + (re - pe) ** 2 + 1e-6)
            signature = model.signature_function(geo.elevation_rad, geo.azimuth_rad)
            pd = model.pd_function(signature, geo.slant_range_km)
            inside = 0.5 * (1 + ca.tanh((radius - horizontal) / ZONE_EDGE_WIDTH_KM))
            pd_zone = ca.fmin(ca.fmax(pd, 0.0), 1.0) * inside
            step = ca.fmin(ca.fmax((radius - horizontal) / ZONE_EDGE_WIDTH_KM, 0.0), 1.0)
            point = ca.Function(
                "detection_at_point",
                [pn, pe, pdn, pde, alt, radar],
                [
                    # 0.99 PD: a smooth stand-in for the evaluator's min(PD, 0.99).
                    -ca.log(1 - PD_LOG_CAP * pd_zone) / scan,
                    # 1 - PD itself, not its log: at PD = 1 (a raw network's PD clamps there)
                    # log(0) = -inf, and reverse mode through the mapped function multiplies
                    # that output's zero seed by it: NaN gradients even where only the hazard
                    # is used (seen with the compiled 'ann' model).
                    1 - pd_zone,
                    # For the signature limit the zone indicator must be exactly 0 outside the
                    # zone (a tanh tail times a beam signature would make any nearby flight
                    # infeasible): a C1 smoothstep from the edge to 0.5 km inside.
                    step**2 * (3 - 2 * step),
                    ca.log10(ca.fmax(signature, 1e-6)),
                ],
            )
            mapped = point.map(n_pts)
            radars = pv("radars")
            hazard, pnd = 0.0, 1.0
            for k in range(shape.n_radars):
                block = radars[_RADAR_FIELDS * k : _RADAR_FIELDS * (k + 1)]
                h_k, clear_k, in_k, s_k = mapped(n, e, dn, de, pv("altitude"), block)
                hazard, pnd = hazard + h_k, pnd * clear_k
                signature_rows.append((in_k, s_k))
        if shape.objective == "risk":
            return pv("risk_weight") * hazard, signature_rows
        return pv("speed_weight") * speed_sq - pv("pnd_weight") * pnd, signature_rows

    # -- parameters -------------------------------------------------------------------------------
    def _parameter_layout(self) -> dict[str, Any]:
        names = [
            "start_n", "start_e", "end_n", "end_e", "next_n", "next_e",
            "heading_n", "heading_e", "initial_speed",
            "speed_min", "speed_max", "turn_radius", "final_radius", "cos_heading_tol", "altitude",
            "time_weight", "risk_weight", "speed_weight", "pnd_weight",
            "corridor", "length_scale", "time_scale", "log_signature_max",
        ]  # fmt: skip
        layout: dict[str, Any] = {}
        at = 0
        for name in names:
            layout[name] = (at, 1)
            at += 1
        layout["radars"] = (at, _RADAR_FIELDS * self.shape.n_radars)
        at += _RADAR_FIELDS * self.shape.n_radars
        layout["size"] = at
        return layout

    def parameters(self, problem: LegProblem) -> FloatArray:
        """Return the parameter vector of a leg."""
        boundary, vehicle, objective, solver = (
            problem.boundary, problem.vehicle, problem.objective, problem.solver,
        )  # fmt: skip
        values = np.zeros(self._params["size"])

        def put(name: str, value: float) -> None:
            values[self._params[name][0]] = value

        put("start_n", boundary.start_km[0])
        put("start_e", boundary.start_km[1])
        put("end_n", boundary.end_km[0])
        put("end_e", boundary.end_km[1])
        put("next_n", boundary.next_direction[0])
        put("next_e", boundary.next_direction[1])
        heading = self.initial_heading_rad(boundary)
        put("heading_n", math.cos(heading) if heading is not None else 1.0)
        put("heading_e", math.sin(heading) if heading is not None else 0.0)
        v0 = boundary.initial_velocity_km_s
        put("initial_speed", math.hypot(*v0) if v0 is not None else 0.0)
        put("speed_min", vehicle.speed_min_km_s)
        put("speed_max", vehicle.speed_max_km_s)
        put("turn_radius", vehicle.min_turn_radius_km)
        put("final_radius", solver.final_radius_km)
        put("cos_heading_tol", math.cos(math.radians(solver.final_heading_tolerance_deg)))
        put("altitude", vehicle.altitude_km)
        put("time_weight", objective.time_weight)
        put("risk_weight", objective.risk_weight)
        put("speed_weight", objective.speed_weight)
        put("pnd_weight", objective.pnd_weight)
        put("corridor", solver.corridor_km)
        put("length_scale", boundary.length_km)
        put("time_scale", boundary.length_km / vehicle.speed_max_km_s)
        put("log_signature_max", math.log10(problem.temporal.high_pnd_signature_max))
        at = self._params["radars"][0]
        for k, radar in enumerate(problem.radars):
            values[at + _RADAR_FIELDS * k : at + _RADAR_FIELDS * (k + 1)] = [
                radar.north_km, radar.east_km, radar.up_km,
                radar.engagement_radius_km, radar.scan_period_s,
            ]  # fmt: skip
        return values

    @staticmethod
    def initial_heading_rad(boundary: LegBoundary) -> float | None:
        """Heading the leg must start with (from its initial velocity or heading), or None."""
        if boundary.initial_velocity_km_s is not None:
            return math.atan2(boundary.initial_velocity_km_s[1], boundary.initial_velocity_km_s[0])
        return boundary.initial_heading_rad

    def bounds(self, problem: LegProblem) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return ``lbx, ubx, lbg, ubg`` of a leg."""
        boundary, vehicle, solver = problem.boundary, problem.vehicle, problem.solver
        p = self.basis.n_coefficients
        lbx, ubx = np.full(self.n_x, -np.inf), np.full(self.n_x, np.inf)
        lbx[0] = ubx[0] = lbx[p] = ubx[p] = 0.0  # n(0), e(0): the first coefficients (clamped)
        reach = max(boundary.length_km - solver.final_radius_km, 1e-3) / boundary.length_km
        lbx[2 * p] = reach  # theta = T / (L / v_max): no faster than top speed
        ubx[2 * p] = 50.0 * vehicle.speed_max_km_s / vehicle.speed_min_km_s
        for i in range(self.shape.temporal_events):
            lbx[2 * p + 1 + i] = 0.0
            # Low-PND periods (odd) are short (T_{2i+1} << T_{2i}); high-PND ones may fill the leg.
            ubx[2 * p + 1 + i] = problem.temporal.low_pnd_max_fraction if i % 2 else 1.0
        ratio_sq = (vehicle.speed_min_km_s / vehicle.speed_max_km_s) ** 2
        heading_imposed = self.initial_heading_rad(boundary) is not None
        v0 = boundary.initial_velocity_km_s
        # The previous leg's end speed may sit a hair outside the bounds (they hold at the
        # constraint points, not between them); an equality outside the bound at the same point
        # would make the leg infeasible, so the imposed speed is clipped into them.
        v0_ratio_sq = (
            min(max(math.hypot(*v0) / vehicle.speed_max_km_s, math.sqrt(ratio_sq)), 1.0) ** 2
            if v0 is not None
            else 0.0
        )
        cos_tol = math.cos(math.radians(solver.final_heading_tolerance_deg))
        free = (-np.inf, np.inf)
        table = {
            "speed": (ratio_sq, 1.0),
            "curvature": (-1.0, 1.0),
            "corridor": (-1.0, 1.0),
            "final_position": (-np.inf, 1.0),
            "final_heading": (cos_tol, np.inf),
            "initial_heading_cross": (0.0, 0.0) if heading_imposed else free,
            "initial_heading_along": (0.0, np.inf) if heading_imposed else free,
            "initial_speed": (v0_ratio_sq, v0_ratio_sq) if v0 is not None else free,
            "event_durations": (1.0, 1.0),
            "signature_limit": (-np.inf, 0.0),
            "lift": (0.0, 0.0),
        }
        lower = [np.full(size, table[name][0]) for name, size in self._g_names]
        upper = [np.full(size, table[name][1]) for name, size in self._g_names]
        if heading_imposed:
            # The first point's position and heading are the previous leg's end, not unknowns:
            # a limit there is met or not whatever the leg does (a leg starting at a target
            # after a low-PND period would be infeasible at its first point), so it is dropped.
            for (name, _), up in zip(self._g_names, upper, strict=True):
                if name == "signature_limit":
                    up[0] = np.inf
        return lbx, ubx, np.concatenate(lower), np.concatenate(upper)

    def _options(self, solver: SolverOptions, warm: bool) -> dict[str, Any]:
        """IPOPT options of a solve; ``warm`` adds the warm-start ones."""
        warm_options: dict[str, Any] = (
            {
                "warm_start_init_point": "yes",
                "mu_init": 1e-6,
                "warm_start_bound_push": 1e-9,
                "warm_start_bound_frac": 1e-9,
                "warm_start_slack_bound_push": 1e-9,
                "warm_start_slack_bound_frac": 1e-9,
                "warm_start_mult_bound_push": 1e-9,
            }
            if warm
            else {}
        )
        return {
            "print_level": 0,
            "sb": "yes",
            "max_iter": solver.max_iterations,
            "max_wall_time": solver.max_wall_time_s,
            "tol": 1e-6,
            "acceptable_tol": 1e-4,
            # Measured on fig9's 16 starts (compiled functions): adaptive 1,075 iterations /
            # 3.3 s, monotone 947 / 2.2 s, monotone without MUMPS' scaling (these KKT systems are
            # already O(1)-scaled) 969 / 1.8 s, the same optima.
            "mu_strategy": "monotone",
            "mumps_permuting_scaling": 0,
            "mumps_scaling": 0,
            **warm_options,
            **solver.ipopt,
        }

    @property
    def evaluation(self) -> str:
        """How the NLP's functions are evaluated: ``compiled`` or ``virtual machine``."""
        return "compiled" if self.library is not None else "virtual machine"

    def _new_solver(self, options: dict[str, Any]) -> ca.Function:
        common: dict[str, Any] = {
            "ipopt": options,
            "print_time": False,
            # Multipliers of the parameters are never used (and their NaN at zero-speed points
            # only printed warnings); IPOPT itself cuts a step that meets a NaN.
            "calc_lam_p": False,
            "show_eval_warnings": False,
        }
        if self.library is not None:
            return ca.nlpsol("leg", "ipopt", str(self.library), common)
        # In the virtual machine SX runs several times faster than MX; the B-spline node exists
        # only in MX.
        return ca.nlpsol("leg", "ipopt", self._nlp, {**common, "expand": not self._model._needs_mx})

    def solver(self, solver: SolverOptions, warm: bool = False) -> ca.Function:
        """Return an IPOPT solver for these options (built once per option set).

        ``warm`` starts from the given primal-dual point with a small barrier parameter, so a
        re-solve near a previous solution takes a few iterations instead of re-entering the
        interior from scratch. One solver instance must not run in two threads at once (IPOPT's
        memory is per instance); :meth:`solve` checks instances out of a pool for that.
        """
        with self._checkout(solver, warm) as nlpsol:
            return nlpsol

    @contextmanager
    def _checkout(self, solver: SolverOptions, warm: bool) -> Iterator[ca.Function]:
        """Lend a solver instance that no other thread is using (building one if none is free)."""
        options = self._options(solver, warm)
        key = tuple(sorted(options.items()))
        with self._lock:
            free = self._solvers.setdefault(key, [])
            nlpsol = free.pop() if free else None
        if nlpsol is None:
            # Building from the shared MX graph is not thread-safe (seen: segfaults); solving is.
            with self._build_lock:
                nlpsol = self._new_solver(options)
        try:
            yield nlpsol
        finally:
            with self._lock:
                self._solvers[key].append(nlpsol)

    def solve(
        self, problem: LegProblem, x0: FloatArray, warm: LegSolution | None = None
    ) -> LegSolution:
        """Solve one leg from the initial guess ``x0`` (or warm-started from ``warm``)."""
        if len(problem.radars) != self.shape.n_radars:
            raise ValueError(
                f"radars: got {len(problem.radars)}, expected {self.shape.n_radars} for this "
                "transcription"
            )
        boundary, vehicle = problem.boundary, problem.vehicle
        lbx, ubx, lbg, ubg = self.bounds(problem)
        args: dict[str, Any] = {
            "x0": warm.x if warm is not None else x0,
            "p": self.parameters(problem),
            "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg,
        }  # fmt: skip
        if warm is not None:
            args["lam_g0"], args["lam_x0"] = warm.lam_g, warm.lam_x
        with self._checkout(problem.solver, warm is not None) as nlpsol:
            t0 = time.perf_counter()
            out = nlpsol(**args)
            elapsed = time.perf_counter() - t0
            stats = nlpsol.stats()
        x = np.asarray(out["x"], dtype=float).ravel()
        p, length = self.basis.n_coefficients, boundary.length_km
        status = str(stats.get("return_status", "unknown"))
        return LegSolution(
            success=status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"),
            ipopt_status=status,
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=elapsed,
            cost=float(out["f"]) * length / vehicle.speed_max_km_s,
            final_time_s=float(x[2 * p]) * length / vehicle.speed_max_km_s,
            coefficients_north=boundary.start_km[0] + length * x[:p],
            coefficients_east=boundary.start_km[1] + length * x[p : 2 * p],
            event_times_s=np.cumsum(np.concatenate([[0.0], x[self.event_slice][:-1]]))
            * float(x[2 * p])
            * length
            / vehicle.speed_max_km_s
            if self.shape.temporal_events
            else np.zeros(0),
            x=x,
            lam_g=np.asarray(out["lam_g"], dtype=float).ravel(),
            lam_x=np.asarray(out["lam_x"], dtype=float).ravel(),
        )

    def with_events(
        self, x_without_events: FloatArray, durations: FloatArray | None = None
    ) -> FloatArray:
        """Unknowns of this shape from those of the same shape without temporal events.

        The periods start with ``durations`` (fractions of the leg; default equal); coefficients,
        T and lifted copies are kept.
        """
        core = self.event_slice.start
        n = self.shape.temporal_events
        events = np.full(n, 1.0 / max(n, 1)) if durations is None else np.asarray(durations)
        return np.concatenate([x_without_events[:core], events, x_without_events[core:]])

    def guess(self, boundary: LegBoundary, lateral_offset_km: float = 0.0) -> FloatArray:
        """Return an initial guess in the scaled unknowns.

        The straight leg at top speed, bowed sideways by ``lateral_offset_km`` (a half sine,
        positive to the right of the direction of travel).
        """
        (n0, e0), (nf, ef) = boundary.start_km, boundary.end_km
        length = boundary.length_km
        un, ue = (nf - n0) / length, (ef - e0) / length
        along = np.linspace(0.0, 1.0, 8 * self.basis.n_coefficients)
        bow = lateral_offset_km * np.sin(np.pi * along)
        north = n0 + along * (nf - n0) - bow * ue
        east = e0 + along * (ef - e0) + bow * un
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(north), np.diff(east)))])
        # Flown at constant speed (tau proportional to arc length): parametrised by ``along``,
        # a bowed path would be fastest at its ends, 19 % over v_max for fig7's bow, and
        # IPOPT's first steps would throw the path into the zones to repair that (measured on
        # the fixed-time flatsys comparison: 114 iterations from the uneven guess).
        return self.initial_point(
            boundary, north_km=north, east_km=east, tau=arc / arc[-1], theta=arc[-1] / length
        )

    def initial_point(
        self,
        boundary: LegBoundary,
        north_km: FloatArray,
        east_km: FloatArray,
        tau: FloatArray,
        theta: float,
    ) -> FloatArray:
        """Return the unknowns of the spline closest to a path sampled at ``tau``.

        ``theta`` is T in units of L / v_max; event durations start equal; lifted copies are
        set consistent with the coefficients.
        """
        (n0, e0), length = boundary.start_km, boundary.length_km
        xi_n = self.basis.fit(tau, (np.asarray(north_km) - n0) / length)
        xi_e = self.basis.fit(tau, (np.asarray(east_km) - e0) / length)
        xi_n[0] = xi_e[0] = 0.0
        events = np.full(self.shape.temporal_events, 1.0 / max(self.shape.temporal_events, 1))
        lifted = np.zeros((0, self.tau.size))
        if self.n_lifted:
            b0, b1 = self.basis.matrix(self.tau), self.basis.matrix(self.tau, 1)
            lifted = np.vstack([b0 @ xi_n, b0 @ xi_e, b1 @ xi_n, b1 @ xi_e])
        return np.concatenate([xi_n, xi_e, [theta], events, lifted.ravel(order="F")])


_TRANSCRIPTIONS: dict[LegShape, LegTranscription] = {}
_TRANSCRIPTIONS_LOCK = threading.Lock()


def clear_transcriptions() -> None:
    """Drop every cached transcription; the next use builds afresh (``LOWOBS_NLP_COMPILE``)."""
    with _TRANSCRIPTIONS_LOCK:
        _TRANSCRIPTIONS.clear()


def transcription_for(shape: LegShape) -> LegTranscription:
    """Return the cached transcription of ``shape`` (built on first use)."""
    with _TRANSCRIPTIONS_LOCK:
        if shape not in _TRANSCRIPTIONS:
            _TRANSCRIPTIONS[shape] = LegTranscription(shape)
        return _TRANSCRIPTIONS[shape]
