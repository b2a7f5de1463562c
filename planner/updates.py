"""Changes to a mission in flight: radars that appear, move or go, waypoints ahead that move or go.

An update names radars and waypoints by their scenario names. It is validated twice: as a
document (:class:`MissionUpdate`, unknown fields refused) and against the mission it changes
(:func:`apply_update`: every name must be one radar or one waypoint still ahead, the changed
scenario must validate as a scenario). Either failure raises :class:`UpdateError` naming the
field, the value received and what was expected, and changes nothing.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, ValidationError, model_validator

from planner.scenario import LocalKm, Radar, Scenario, StrictModel, validation_problems

Name = Annotated[str, Field(min_length=1, max_length=100)]


class UpdateError(ValueError):
    """An update that cannot apply to its mission; the message names the field."""


class RadarPlacement(StrictModel):
    """Where a radar named in the scenario is now (fields left out keep their values)."""

    name: Name
    north_km: LocalKm
    east_km: LocalKm
    up_km: Annotated[float, Field(ge=-1, le=30)] | None = None
    engagement_radius_km: Annotated[float, Field(gt=0, le=1000)] | None = None


class WaypointPlacement(StrictModel):
    """Where a route point named in the scenario, still ahead of the vehicle, is now."""

    name: Name
    north_km: LocalKm
    east_km: LocalKm


class MissionUpdate(StrictModel):
    """One change of the threat picture or the route, as a ground station posts it.

    Example: ``{"add_radars": [{"name": "R4", "north_km": 60, "east_km": 80}],
    "remove_radars": ["R2"], "move_waypoints": [{"name": "W2", "north_km": 95, "east_km": 30}]}``.
    Radars are added with the scenario's radar fields (a name is required, so that later updates
    can move or remove them).
    """

    add_radars: Annotated[list[Radar], Field(max_length=100)] = Field(default_factory=list)
    move_radars: Annotated[list[RadarPlacement], Field(max_length=100)] = Field(
        default_factory=list
    )
    remove_radars: Annotated[list[Name], Field(max_length=100)] = Field(default_factory=list)
    move_waypoints: Annotated[list[WaypointPlacement], Field(max_length=100)] = Field(
        default_factory=list
    )
    remove_waypoints: Annotated[list[Name], Field(max_length=100)] = Field(default_factory=list)

    @model_validator(mode="after")
    def _changes_something(self) -> MissionUpdate:
        if not (
            self.add_radars or self.move_radars or self.remove_radars or self.move_waypoints
            or self.remove_waypoints
        ):  # fmt: skip
            raise ValueError(
                "update: got no change, expected at least one of add_radars, move_radars, "
                "remove_radars, move_waypoints, remove_waypoints"
            )
        lists: dict[str, list[str]] = {
            "add_radars": [r.name for r in self.add_radars],
            "move_radars": [r.name for r in self.move_radars],
            "remove_radars": list(self.remove_radars),
            "move_waypoints": [w.name for w in self.move_waypoints],
            "remove_waypoints": list(self.remove_waypoints),
        }
        for field, names in lists.items():
            for i, name in enumerate(names):
                if name and name in names[:i]:
                    raise ValueError(
                        f"{field}[{i}]: got {name!r} a second time, expected each name once"
                    )
        for first, second in (
            ("move_radars", "remove_radars"),
            ("move_waypoints", "remove_waypoints"),
        ):
            both = sorted(set(lists[first]) & set(lists[second]))
            if both:
                raise ValueError(
                    f"{second}: got {both}, also in {first}; expected a name in one of them"
                )
        for i, radar in enumerate(self.add_radars):
            if not radar.name:
                raise ValueError(
                    f"add_radars[{i}].name: got an empty name, expected a name (later updates "
                    "move or remove the radar by it)"
                )
        return self

    @property
    def changed_radar_names(self) -> set[str]:
        """Names of the radars this update adds, moves or removes."""
        return (
            {r.name for r in self.add_radars}
            | {r.name for r in self.move_radars}
            | set(self.remove_radars)
        )

    @property
    def changed_waypoint_names(self) -> set[str]:
        """Names of the route points this update moves or removes."""
        return {w.name for w in self.move_waypoints} | set(self.remove_waypoints)


def read_update(document: object) -> MissionUpdate:
    """Validate an update document.

    Raises
    ------
    UpdateError
        Naming each offending field, what was received and what was expected.
    """
    try:
        return MissionUpdate.model_validate(document)
    except ValidationError as exc:
        raise UpdateError(validation_problems(exc, "update")) from exc


def _one(names: list[str], name: str, field: str, what: str) -> int:
    """Return the index of the only item called ``name`` (else an error naming ``field``)."""
    found = [i for i, n in enumerate(names) if n == name]
    if len(found) != 1:
        known = sorted({n for n in names if n})
        raise UpdateError(
            f"{field}: got {name!r}, expected the name of exactly one {what} of the mission "
            f"({known}); {len(found)} match"
        )
    return found[0]


def apply_update(scenario: Scenario, update: MissionUpdate, first_ahead: int) -> Scenario:
    """Return ``scenario`` with ``update`` applied; route points before ``first_ahead`` are fixed.

    Parameters
    ----------
    scenario
        The mission in force.
    update
        The change.
    first_ahead
        Index in ``scenario.route`` of the first point the vehicle has not passed (the end of
        the leg it flies): only that point and later ones may be moved or removed.

    Raises
    ------
    UpdateError
        A name that is not one radar (or one waypoint ahead), a new radar named like an
        existing one, or a changed scenario that is not valid (e.g. two consecutive points the
        same); the message names the field of the update.
    """
    radars: list[dict[str, Any]] = [r.model_dump() for r in scenario.radars]
    names = [r["name"] for r in radars]
    for i, name in enumerate(update.remove_radars):
        _one(names, name, f"remove_radars[{i}]", "radar")
    for i, placement in enumerate(update.move_radars):
        k = _one(names, placement.name, f"move_radars[{i}].name", "radar")
        radars[k].update(placement.model_dump(exclude_none=True))
    radars = [r for r in radars if r["name"] not in set(update.remove_radars)]
    for i, radar in enumerate(update.add_radars):
        if radar.name in {r["name"] for r in radars}:
            raise UpdateError(
                f"add_radars[{i}].name: got {radar.name!r}, expected a name no radar of the "
                "mission has (move_radars moves an existing one)"
            )
        radars.append(radar.model_dump())
    route: list[dict[str, Any]] = [p.model_dump() for p in scenario.route]
    route_names = [p["name"] for p in route]
    ahead = route_names[first_ahead:]
    removed: set[int] = set()
    for i, moved in enumerate(update.move_waypoints):
        k = first_ahead + _one(ahead, moved.name, f"move_waypoints[{i}].name", "route point ahead")
        route[k].update(north_km=moved.north_km, east_km=moved.east_km)
    for i, name in enumerate(update.remove_waypoints):
        removed.add(first_ahead + _one(ahead, name, f"remove_waypoints[{i}]", "route point ahead"))
    if removed and len(removed) == len(ahead):
        raise UpdateError(
            f"remove_waypoints: got {update.remove_waypoints}, expected at least one route point "
            "ahead of the vehicle to remain"
        )
    route = [p for k, p in enumerate(route) if k not in removed]
    try:
        return Scenario.model_validate({**scenario.model_dump(), "radars": radars, "route": route})
    except ValidationError as exc:
        raise UpdateError(
            f"update makes an invalid mission: {validation_problems(exc, 'update')}"
        ) from exc
