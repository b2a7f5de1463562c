"""The built-in scenarios, ready to POST to /v1/plans."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from planner.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario

router = APIRouter(prefix="/v1/scenarios", tags=["scenarios"])


@router.get("")
def list_scenarios() -> list[str]:
    """List the built-in scenarios."""
    return list(BUILTIN_SCENARIOS)


@router.get("/{name}", response_model=Scenario)
def get_scenario(name: str) -> Scenario:
    """Return a built-in scenario document, ready to POST to /v1/plans."""
    if name not in BUILTIN_SCENARIOS:
        raise HTTPException(404, f"name: got {name!r}, expected one of {list(BUILTIN_SCENARIOS)}")
    return load_scenario(name)
