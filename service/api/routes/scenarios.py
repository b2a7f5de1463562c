"""The built-in scenarios, ready to POST to /v1/plans, and scenarios made from route files."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from planner.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario
from service.api.deps import Authorized, Readable
from service.api.schemas import ScenarioImportIn, ScenarioImportView
from service.api.strict_json import StrictJSONRoute
from service.mavlink.route_import import RouteImportError, import_scenario

router = APIRouter(
    prefix="/v1/scenarios", tags=["scenarios"], route_class=StrictJSONRoute, dependencies=Readable
)


def _builtin(name: str, field: str = "name") -> Scenario:
    if name not in BUILTIN_SCENARIOS:
        raise HTTPException(
            404 if field == "name" else 422,
            f"{field}: got {name!r}, expected one of {list(BUILTIN_SCENARIOS)}",
        )
    return load_scenario(name)


@router.get("")
def list_scenarios() -> list[str]:
    """List the built-in scenarios."""
    return list(BUILTIN_SCENARIOS)


@router.get("/{name}", response_model=Scenario)
def get_scenario(name: str) -> Scenario:
    """Return a built-in scenario document, ready to POST to /v1/plans."""
    return _builtin(name)


@router.post(
    "/import", response_model=ScenarioImportView, dependencies=Authorized,
    responses={422: {"description": "the file holds no route lowobs can take"}},
)  # fmt: skip
def import_route(body: ScenarioImportIn) -> ScenarioImportView:
    """Make a scenario of a QGroundControl .plan, WPL or KML route over a base scenario.

    The answer's ``scenario`` is ready to POST to /v1/plans; ``notes`` say what was read, what
    was left out, and which radars lie far from the route.
    """
    base = body.base_scenario or _builtin(body.base, "base")
    try:
        scenario, notes = import_scenario(body.text, body.format, base, body.name, body.placemark)
    except RouteImportError as exc:
        raise HTTPException(422, str(exc)) from exc
    return ScenarioImportView(scenario=scenario, notes=notes)
