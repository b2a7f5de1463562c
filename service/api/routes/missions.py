"""A succeeded plan as a mission: MISSION_ITEM_INT items, and files to take elsewhere."""

from __future__ import annotations

from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from service.api.deps import PlanDep, Readable
from service.api.schemas import MapView, MissionView
from service.api.strict_json import StrictJSONRoute
from service.mavlink.conversion import ConversionOptions, convert_plan
from service.mavlink.files import EXPORT_FORMATS, export_text
from service.mavlink.items import Profile

router = APIRouter(
    prefix="/v1/plans/{plan_id}",
    tags=["missions"],
    route_class=StrictJSONRoute,
    dependencies=Readable,
)
_MEDIA = {
    "wpl": "text/plain", "plan": "application/json", "geojson": "application/geo+json",
    "kml": "application/vnd.google-earth.kml+xml",
}  # fmt: skip
#: What QGroundControl, MAVProxy and GIS tools expect the files to be called.
_EXTENSIONS = {"wpl": "waypoints", "plan": "plan", "geojson": "geojson", "kml": "kml"}


@router.get("/mission", response_model=MissionView)
def get_mission(
    plan: PlanDep,
    profile: Profile = "ardupilot",
    tolerance_m: Annotated[float, Query(gt=0, le=10_000)] = 100.0,
) -> MissionView:
    """Return the MISSION_ITEM_INT items of a succeeded plan, and the route's detection."""
    return MissionView.of(convert_plan(plan, ConversionOptions(profile, tolerance_m)))


@router.get("/export", response_class=Response)
def export_plan(
    plan: PlanDep,
    plan_id: str,
    format: Literal["wpl", "plan", "geojson", "kml", "png"] = "wpl",
    profile: Profile = "ardupilot",
) -> Response:
    """Export the plan as a QGC WPL file, a QGroundControl .plan, GeoJSON or a PNG."""
    if format == "png":
        from planner.plots import plot_flight  # matplotlib only when a picture is asked for

        with TemporaryDirectory() as tmp:
            path = plot_flight(plan.scenario, plan.track(), Path(tmp) / "plan.png")
            return Response(
                path.read_bytes(), media_type="image/png", headers=_saved_as(plan_id, "png")
            )
    assert format in EXPORT_FORMATS
    conversion = convert_plan(plan, ConversionOptions(profile))
    return Response(
        export_text(plan, conversion, format),
        media_type=_MEDIA[format],
        headers=_saved_as(plan_id, _EXTENSIONS[format]),
    )


def _saved_as(plan_id: str, extension: str) -> dict[str, str]:
    """Content-Disposition, so that a browser saves the file under a name of its own."""
    return {"Content-Disposition": f'attachment; filename="lowobs-{plan_id}.{extension}"'}


@router.get("/map", response_model=MapView)
def get_map(plan: PlanDep, plan_id: str) -> MapView:
    """Return the plan for the operator's map.

    Each leg's 1 s samples with their PND (reference tables), its figures and limit margins,
    and every zone crossing with its aspect.
    """
    return MapView.of(plan_id, plan)
