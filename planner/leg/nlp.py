"""One leg shape as a CasADi NLP, built in named steps (NTG: flat outputs as B-splines).

Decision variables: the B-spline coefficients of the flat outputs n(tau), e(tau) and the final
time T (tau = t / T, Eqs. 8-9), the temporal periods' durations, and lifted copies of position
and velocity at the cost points. Constraints at collocation points: speed bounds, curvature
(minimum turn radius), the corridor about the reference straight line, final position within a
radius and final heading toward the next waypoint; initial heading and speed by constraints
whose bounds are switched per solve (:mod:`planner.leg.bounds`). Radars, endpoints, limits and
weights are parameters (:mod:`planner.leg.parameters`).

The steps, in order: :meth:`_LegNlpBuilder.variables`, ``kinematic_constraints``, ``lift``,
``running_cost``, ``temporal_constraints``, ``objective``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from planner.arrays import FloatArray
from planner.flat_basis import FlatBasis
from planner.guidance import load_guidance
from planner.leg.detection_cost import detection_at_point
from planner.leg.parameters import ParameterLayout
from planner.leg.problem import LegShape

#: Width (in tau) of the smooth steps that switch the signature limit at event times.
EVENT_EDGE_WIDTH_TAU = 0.01


class Row(enum.Enum):
    """The constraint blocks of a leg NLP, in the order their rows appear in g."""

    SPEED = "speed"
    CURVATURE = "curvature"
    ADDED_SPEED = "added_speed"
    ADDED_CURVATURE = "added_curvature"
    CORRIDOR = "corridor"
    FINAL_POSITION = "final_position"
    FINAL_HEADING = "final_heading"
    INITIAL_HEADING_CROSS = "initial_heading_cross"
    INITIAL_HEADING_ALONG = "initial_heading_along"
    INITIAL_SPEED = "initial_speed"
    LIFT = "lift"
    EVENT_DURATIONS = "event_durations"
    SIGNATURE_LIMIT = "signature_limit"


@dataclass(frozen=True)
class VariableLayout:
    """Where each group of unknowns sits in x (scaled: coefficients in leg lengths, T in L/v_max).

    x = [xi_n (p), xi_e (p), theta, event durations (fractions of the leg), lifted
    (n, e, dn/dtau, de/dtau) / L at each cost point].
    """

    n_coefficients: int
    temporal_events: int
    n_lifted: int

    @property
    def north(self) -> slice:
        """Scaled north coefficients."""
        return slice(0, self.n_coefficients)

    @property
    def east(self) -> slice:
        """Scaled east coefficients."""
        return slice(self.n_coefficients, 2 * self.n_coefficients)

    @property
    def theta(self) -> int:
        """Index of theta = T / (L / v_max)."""
        return 2 * self.n_coefficients

    @property
    def events(self) -> slice:
        """The temporal periods' durations."""
        return slice(self.theta + 1, self.theta + 1 + self.temporal_events)

    @property
    def lifted(self) -> slice:
        """The lifted copies."""
        return slice(self.events.stop, self.events.stop + self.n_lifted)

    @property
    def size(self) -> int:
        """Number of unknowns."""
        return 2 * self.n_coefficients + 1 + self.temporal_events + self.n_lifted


@dataclass(frozen=True)
class LegNlp:
    """The built NLP of one shape and what is needed to feed and read it.

    Attributes
    ----------
    nlp
        ``{"x", "p", "f", "g"}`` MX expressions, as ``casadi.nlpsol`` takes them.
    rows
        Each constraint block and its row count, in g's order.
    variables, parameters
        Where unknowns and parameters sit.
    basis
        The flat outputs' B-spline basis.
    tau, tau_limits
        Cost points and (finer) kinematic-limit points in [0, 1].
    """

    nlp: dict[str, Any]
    rows: list[tuple[Row, int]]
    variables: VariableLayout
    parameters: ParameterLayout
    basis: FlatBasis
    tau: FloatArray
    tau_limits: FloatArray

    @property
    def n_x(self) -> int:
        """Number of unknowns."""
        return self.variables.size

    @property
    def n_g(self) -> int:
        """Number of constraint rows."""
        return int(self.nlp["g"].numel())

    def multipliers_from(self, source: LegNlp, lam_g: FloatArray) -> FloatArray:
        """Return ``source``'s constraint multipliers ``lam_g`` on this NLP's rows.

        A block both have (the same row and size) keeps its multipliers; a block only this one
        has (the limit-repair slots) starts at 0, as an inactive constraint's would.
        """
        blocks: dict[Row, FloatArray] = {}
        start = 0
        for row, size in source.rows:
            blocks[row] = lam_g[start : start + size]
            start += size
        parts = [
            blocks[row] if row in blocks and blocks[row].size == size else np.zeros(size)
            for row, size in self.rows
        ]
        out: FloatArray = np.concatenate(parts) if parts else np.zeros(0)
        return out

    def added_basis(self, tau: tuple[float, ...]) -> FloatArray:
        """Basis rows ``(3, slots, p)`` (value, first, second derivative) at added limit points.

        Slots past ``tau`` repeat the middle of the leg; their rows are left unbounded
        (:func:`planner.leg.bounds.leg_bounds`), so they constrain nothing.
        """
        slots = self.parameters.added_limit_points
        if len(tau) > slots:
            raise ValueError(f"added_limit_tau: got {len(tau)} points, expected <= {slots}")
        at = np.concatenate([np.asarray(tau, dtype=float), np.full(slots - len(tau), 0.5)])
        return np.stack([self.basis.matrix(at, d) for d in range(3)])


def build_leg_nlp(shape: LegShape) -> LegNlp:
    """Build the NLP of ``shape`` (about 0.01 s; compiling it is :mod:`planner.leg.compiled`)."""
    return _LegNlpBuilder(shape).build()


class _LegNlpBuilder:
    """Builds one shape's NLP; each method is one named step and adds to ``g`` or the cost."""

    def __init__(self, shape: LegShape) -> None:
        self.shape = shape
        self.basis = FlatBasis.ntg(shape.intervals, shape.order, shape.smoothness)
        self.tau = np.linspace(0.0, 1.0, shape.collocation_points)  # cost quadrature
        # Kinematic limits are cheap to check, so they get a finer grid than the detection cost:
        # a spline can overshoot a bound between points (seen: 2 % in speed at 16 s spacing;
        # 100 points keep fig7-9 within 0.1 %).
        self.tau_limits = np.linspace(0.0, 1.0, shape.constraint_points)
        self.parameters = ParameterLayout(
            shape.n_radars, shape.added_limit_points, self.basis.n_coefficients
        )
        self.g: list[Any] = []
        self.rows: list[tuple[Row, int]] = []

    def build(self) -> LegNlp:
        """Run the steps in order and return the NLP."""
        self.variables()
        self.kinematic_constraints()
        self.lift()
        running, signature_rows = self.running_cost()
        self.temporal_constraints(signature_rows)
        cost = self.objective(running)
        return LegNlp(
            {"x": self.x, "p": self.par, "f": cost, "g": ca.vertcat(*self.g)},
            self.rows,
            self.layout,
            self.parameters,
            self.basis,
            self.tau,
            self.tau_limits,
        )

    def _add(self, row: Row, expr: Any) -> None:
        expr = ca.vec(expr)
        self.g.append(expr)
        self.rows.append((row, int(expr.numel())))

    def _p(self, name: str) -> Any:
        return self.parameters.scalar(self.par, name)

    # -- step 1 ------------------------------------------------------------------------------
    def variables(self) -> None:
        """Return the unknowns and parameters as MX symbols, all O(1).

        Scaled unknowns: c = start + L * xi (km), T = (L / v_max) * theta (s).
        """
        shape = self.shape
        self.layout = VariableLayout(
            self.basis.n_coefficients,
            shape.temporal_events,
            4 * shape.collocation_points if shape.n_radars else 0,
        )
        self.x = ca.MX.sym("x", self.layout.size)
        self.par = ca.MX.sym("par", self.parameters.size)
        self.xi_n, self.xi_e = self.x[self.layout.north], self.x[self.layout.east]
        self.length, self.t_ref = self._p("length_scale"), self._p("time_scale")
        self.final_time = self.t_ref * self.x[self.layout.theta]
        self.start_n, self.start_e = self._p("start_n"), self._p("start_e")

    def _scaled_outputs(self, tau: FloatArray) -> tuple[Any, ...]:
        """(n - n0)/L, (e - e0)/L and their first two tau-derivatives at ``tau``, as rows."""
        rows = []
        # Sparse: each point sees only the order-many coefficients around it, which keeps the
        # Jacobian and Hessian banded (a dense DM here would make IPOPT factor a dense KKT).
        for d in range(3):
            basis = ca.sparsify(ca.DM(self.basis.matrix(tau, d)))
            rows += [ca.mtimes(basis, self.xi_n).T, ca.mtimes(basis, self.xi_e).T]
        return tuple(rows)

    def _outputs(self, tau: FloatArray) -> tuple[Any, ...]:
        """n, e (km) and their first two tau-derivatives (km) at ``tau``, as rows."""
        sn, se, *derivatives = self._scaled_outputs(tau)
        return (
            self.start_n + self.length * sn,
            self.start_e + self.length * se,
            *(self.length * d for d in derivatives),
        )

    # -- step 2 ------------------------------------------------------------------------------
    def kinematic_constraints(self) -> None:
        """Speed, curvature, corridor, final position and heading, initial heading and speed.

        Every constraint is scaled to O(1), as the paper's W_v, W_c, W_r, W_f do.
        """
        n, e, dn, de, ddn, dde = self._outputs(self.tau_limits)
        end_n, end_e = self._p("end_n"), self._p("end_e")
        speed_sq = (dn**2 + de**2) / self.final_time**2  # (km/s)^2
        un, ue = (end_n - self.start_n) / self.length, (end_e - self.start_e) / self.length
        vmax_sq = self._p("speed_max") ** 2
        self._add(Row.SPEED, speed_sq / vmax_sq)
        self._add(Row.CURVATURE, self._curvature(dn, de, ddn, dde))
        if self.shape.added_limit_points:
            # Limit points placed per solve where the flown samples broke a limit: the basis
            # rows are parameters, so the same compiled NLP takes any placement.
            layout = self.parameters
            d1, d2 = (layout.added_basis(self.par, d) for d in (1, 2))
            a_dn, a_de = ca.mtimes(d1, self.xi_n).T, ca.mtimes(d1, self.xi_e).T
            a_ddn, a_dde = ca.mtimes(d2, self.xi_n).T, ca.mtimes(d2, self.xi_e).T
            self._add(
                Row.ADDED_SPEED,
                (a_dn**2 + a_de**2) * self.length**2 / self.final_time**2 / vmax_sq,
            )
            self._add(Row.ADDED_CURVATURE, self._curvature(a_dn, a_de, a_ddn, a_dde) / self.length)
        # Corridor on the control polygon: a B-spline lies in the convex hull of its
        # coefficients, so bounding the coefficients' offset bounds the whole curve's (p rows
        # instead of one per point, and no overshoot between points).
        self._add(
            Row.CORRIDOR, (self.xi_n * ue - self.xi_e * un) * self.length / self._p("corridor")
        )
        self._add(
            Row.FINAL_POSITION,
            ((n[-1] - end_n) ** 2 + (e[-1] - end_e) ** 2) / self._p("final_radius") ** 2,
        )
        speed_end = ca.sqrt(dn[-1] ** 2 + de[-1] ** 2)
        self._add(
            Row.FINAL_HEADING, (dn[-1] * self._p("next_n") + de[-1] * self._p("next_e")) / speed_end
        )
        # Initial heading: velocity parallel to (cos h, sin h) and forward; bounds switch it off.
        speed_start = ca.sqrt(dn[0] ** 2 + de[0] ** 2)
        h_n, h_e = self._p("heading_n"), self._p("heading_e")
        self._add(Row.INITIAL_HEADING_CROSS, (dn[0] * h_e - de[0] * h_n) / speed_start)
        self._add(Row.INITIAL_HEADING_ALONG, (dn[0] * h_n + de[0] * h_e) / speed_start)
        self._add(Row.INITIAL_SPEED, speed_sq[0] / vmax_sq)

    def _curvature(self, dn: Any, de: Any, ddn: Any, dde: Any) -> Any:
        """Signed curvature times the minimum turn radius (|.| <= 1 holds the limit)."""
        return (dn * dde - de * ddn) * self._p("turn_radius") / (dn**2 + de**2) ** 1.5

    # -- step 3 ------------------------------------------------------------------------------
    def lift(self) -> None:
        """Position and velocity at the cost points, lifted into unknowns when radars are modelled.

        Lifting (as in lifted Newton / direct multiple shooting): the detection cost sees
        per-point copies of position and velocity tied to the coefficients by linear equalities,
        so its Hessian is block-diagonal (4x4 per point) instead of a dense coupling of all
        coefficients; IPOPT's sparse KKT absorbs the extra rows (fig7: Hessian 701k -> 383k
        instructions, 42 -> 33 iterations).
        """
        if not self.layout.n_lifted:
            self.q = self._outputs(self.tau)[:4]
            return
        lifted = ca.reshape(self.x[self.layout.lifted], 4, self.shape.collocation_points)
        sn, se, sdn, sde, _, _ = self._scaled_outputs(self.tau)
        self._add(Row.LIFT, lifted - ca.vertcat(sn, se, sdn, sde))
        self.q = (
            self.start_n + self.length * lifted[0, :],
            self.start_e + self.length * lifted[1, :],
            self.length * lifted[2, :],
            self.length * lifted[3, :],
        )

    # -- step 4 ------------------------------------------------------------------------------
    def running_cost(self) -> tuple[Any, list[tuple[Any, Any]]]:
        """Integrand of the objective at the cost points (a row), per second of flight.

        Also returns, for each radar, the rows (zone indicator, log10 signature).
        """
        shape, n_pts = self.shape, self.shape.collocation_points
        n, e, dn, de = self.q
        hazard: Any = ca.DM.zeros(1, n_pts)
        pnd: Any = ca.DM.ones(1, n_pts)
        signature_rows: list[tuple[Any, Any]] = []
        if shape.n_radars:
            mapped = detection_at_point(load_guidance(shape.guidance)).map(n_pts)
            hazard, pnd = 0.0, 1.0
            for k in range(shape.n_radars):
                block = self.parameters.radar(self.par, k)
                h_k, clear_k, in_k, s_k = mapped(n, e, dn, de, self._p("altitude"), block)
                hazard, pnd = hazard + h_k, pnd * clear_k
                signature_rows.append((in_k, s_k))
        if shape.objective == "risk":
            return self._p("risk_weight") * hazard, signature_rows
        speed_sq = (dn**2 + de**2) / self.final_time**2
        return self._p("speed_weight") * speed_sq - self._p("pnd_weight") * pnd, signature_rows

    # -- step 5 ------------------------------------------------------------------------------
    def temporal_constraints(self, signature_rows: list[tuple[Any, Any]]) -> None:
        """Sec. III.C: periods alternate high-PND (signature held below the limit) and low-PND.

        A smooth indicator of "in a low-PND period" relaxes the bound log10 s <= log10 s_max to
        log10 s <= 0 there; event times stay smooth decision variables. Only signatures inside
        an engagement zone count.
        """
        events = self.shape.temporal_events
        if not events:
            return
        durations = self.x[self.layout.events]
        self._add(Row.EVENT_DURATIONS, ca.sum1(durations))
        starts = ca.cumsum(ca.vertcat(0, durations))
        tau_row = ca.DM(self.tau).T
        low: Any = 0
        for i in range(1, events, 2):
            # A period that closes the leg has no closing event (the durations sum to the leg):
            # a step at tau = 1 would relax the limit only halfway at the leg's end.
            closes_leg = i + 1 == events
            low = (
                low
                + 0.5 * ca.tanh((tau_row - starts[i]) / EVENT_EDGE_WIDTH_TAU)
                + (
                    0.5
                    if closes_leg
                    else -0.5 * ca.tanh((tau_row - starts[i + 1]) / EVENT_EDGE_WIDTH_TAU)
                )
            )
        log_limit = self._p("log_signature_max") * (1 - low)
        for inside, log_signature in signature_rows:
            self._add(Row.SIGNATURE_LIMIT, inside * (log_signature - log_limit))

    # -- step 6 ------------------------------------------------------------------------------
    def objective(self, running: Any) -> Any:
        """W_t T + the trapezoid in tau of the running cost, in units of L / v_max."""
        points = self.shape.collocation_points
        weights = np.full(points, 1.0 / (points - 1))
        weights[[0, -1]] *= 0.5
        integral = self.final_time * ca.mtimes(ca.DM(weights).T, running.T)
        return (self._p("time_weight") * self.final_time + integral) / self.t_ref
