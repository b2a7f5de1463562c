"""The shortest path between two points that enters no engagement zone (circles in the plane).

The exact geometric answer, as a tangent visibility graph: a shortest path around disks is made of
straight segments tangent to the circles (from an end to a circle, or between two circles) and
arcs of the circles between tangent points. Every such segment that crosses no disk and every
arc that stays out of the other disks is an edge; Dijkstra (``scipy.sparse.csgraph``) finds the
path. Used to measure a track's wasted flight outside the zones (:mod:`planner.detour`) and as
an initial guess that already goes around the zones.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

from planner.arrays import FloatArray

#: Slack (km) below which a segment grazing a circle still counts as outside it.
TOUCH_KM = 1e-6
#: Points per radian when an arc of the path is sampled.
ARC_POINTS_PER_RAD = 16
#: The first bound on the path's length, as a multiple of the straight line (see
#: :func:`shortest_zone_free_path`): most detours around a few zones stay within it.
ZONE_SEARCH_FIRST_BOUND = 4 / 3


@dataclass(frozen=True)
class Disk:
    """One zone: centre (north, east) in km and radius in km."""

    north_km: float
    east_km: float
    radius_km: float

    @property
    def centre(self) -> FloatArray:
        """(north, east) as an array."""
        return np.array([self.north_km, self.east_km])


@dataclass(frozen=True)
class ZoneFreePath:
    """The shortest zone-free path: its length and its corners sampled (km)."""

    length_km: float
    points_km: FloatArray  # (m, 2): the ends, tangent points and sampled arcs, in order


def inside_any(
    points: FloatArray, disks: list[Disk], slack_km: float = TOUCH_KM
) -> NDArray[np.bool_]:
    """Return whether each point of ``(m, 2)`` lies more than ``slack_km`` inside some disk."""
    centres, radii = _arrays(disks)
    return _inside(points, centres, radii, slack_km)


def _arrays(disks: list[Disk]) -> tuple[FloatArray, FloatArray]:
    """Return the disks' centres ``(k, 2)`` and radii ``(k,)``, built once for many tests."""
    centres = np.array([(d.north_km, d.east_km) for d in disks], dtype=float).reshape(-1, 2)
    radii = np.array([d.radius_km for d in disks], dtype=float)
    return centres, radii


def _inside(
    points: FloatArray, centres: FloatArray, radii: FloatArray, slack_km: float = TOUCH_KM
) -> NDArray[np.bool_]:
    if not radii.size:
        return np.zeros(len(points), dtype=bool)
    distance = np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2)
    out: NDArray[np.bool_] = np.any(distance < radii[None, :] - slack_km, axis=1)
    return out


def segment_clear(a: FloatArray, b: FloatArray, disks: list[Disk]) -> bool:
    """Return whether the segment ab stays out of every disk's interior."""
    return _segment_clear(a, b, *_arrays(disks))


def _segment_clear(a: FloatArray, b: FloatArray, centres: FloatArray, radii: FloatArray) -> bool:
    """Whether the segment ab stays out of every disk's interior (all disks at once)."""
    if not radii.size:
        return True
    ab = b - a
    span = float(ab @ ab)
    t = np.zeros(len(radii)) if span == 0 else np.clip((centres - a) @ ab / span, 0.0, 1.0)
    nearest = a[None, :] + t[:, None] * ab[None, :]
    return not bool(np.any(np.hypot(*(nearest - centres).T) < radii - TOUCH_KM))


def _point_tangents(p: FloatArray, disk: Disk) -> list[float]:
    """Angles (about the disk's centre) of the tangent points of the lines from ``p``."""
    d = p - disk.centre
    distance = float(np.hypot(*d))
    if distance <= disk.radius_km:
        return []
    phi, beta = math.atan2(d[1], d[0]), math.acos(disk.radius_km / distance)
    return [phi + beta, phi - beta]


def _bitangents(a: Disk, b: Disk) -> list[tuple[float, float]]:
    """Angles of the tangent points (on a, on b) of the circles' common tangents."""
    d = b.centre - a.centre
    distance = float(np.hypot(*d))
    phi = math.atan2(d[1], d[0])
    out: list[tuple[float, float]] = []
    if distance > abs(a.radius_km - b.radius_km):  # outer tangents: neither circle inside
        beta = math.acos((a.radius_km - b.radius_km) / distance)
        out += [(phi + beta, phi + beta), (phi - beta, phi - beta)]
    if distance > a.radius_km + b.radius_km:  # inner tangents: the circles apart
        beta = math.acos((a.radius_km + b.radius_km) / distance)
        out += [(phi + beta, phi + beta + math.pi), (phi - beta, phi - beta + math.pi)]
    return out


def _on(disk: Disk, angle: float) -> FloatArray:
    out: FloatArray = disk.centre + disk.radius_km * np.array([math.cos(angle), math.sin(angle)])
    return out


def _arc(disk: Disk, start: float, sweep: float) -> FloatArray:
    """Points along an arc (excluding its start) from angle ``start`` by ``sweep`` radians.

    The polyline through them is the arc's circumscribed one: corners at the middle of each step
    on radius r / cos(step / 2), so each piece is tangent to the circle and none cuts into the
    disk (a polyline of points on the circle would cut in by r (1 - cos(step / 2))).
    """
    steps = max(2, math.ceil(abs(sweep) * ARC_POINTS_PER_RAD))
    step = sweep / steps
    angles = start + step * (np.arange(steps) + 0.5)
    corners = disk.centre + disk.radius_km / math.cos(step / 2) * np.column_stack(
        [np.cos(angles), np.sin(angles)]
    )
    return np.vstack([corners, _on(disk, start + sweep)])


def shortest_zone_free_path(
    start_km: tuple[float, float],
    end_km: tuple[float, float],
    disks: list[Disk],
    bound_km: float | None = None,
) -> ZoneFreePath | None:
    """Return the shortest path from ``start_km`` to ``end_km`` that enters no disk.

    None when an end lies inside a disk (no zone-free path exists) or the disks wall it off.

    The search is exact but only sees the disks the path could reach: a path no longer than
    ``U`` stays inside the ellipse of points whose distances to the two ends sum to at most
    ``U``, so disks wholly outside it can neither block nor bend it. ``U`` starts at
    ``bound_km`` (or a third over the straight line) and doubles until the path found among the
    near disks is no longer than ``U``; that path then avoids every disk and is no longer than
    the shortest one among them all. Fewer disks can only open paths, so none found among the
    near disks means none at all.
    """
    p, q = np.asarray(start_km, dtype=float), np.asarray(end_km, dtype=float)
    centres, radii = _arrays(disks)
    if _inside(np.array([p, q]), centres, radii).any():
        return None
    if _segment_clear(p, q, centres, radii):
        return ZoneFreePath(float(np.hypot(*(q - p))), np.array([p, q]))
    # The shortest sum of distances to the ends from any point of each disk.
    reach_km = np.hypot(*(centres - p).T) + np.hypot(*(centres - q).T) - 2 * radii
    limit_km = bound_km if bound_km is not None else ZONE_SEARCH_FIRST_BOUND * np.hypot(*(q - p))
    while True:
        near = reach_km <= limit_km
        path = _search(p, q, [d for d, keep in zip(disks, near, strict=True) if keep])
        if path is None or near.all() or path.length_km <= limit_km:
            return path
        limit_km = max(2 * limit_km, path.length_km)


def _search(p: FloatArray, q: FloatArray, disks: list[Disk]) -> ZoneFreePath | None:
    """Dijkstra on the tangent visibility graph of ``disks`` (the ends outside them all)."""
    centres, radii = _arrays(disks)
    # Nodes: 0 = start, 1 = end, then tangent points (disk index, angle).
    positions: list[FloatArray] = [p, q]
    on_disk: list[tuple[int, float] | None] = [None, None]
    by_disk: list[list[tuple[float, int]]] = [[] for _ in disks]
    edges: dict[tuple[int, int], float] = {}

    def node(k: int, angle: float) -> int:
        positions.append(_on(disks[k], angle))
        on_disk.append((k, angle % (2 * math.pi)))
        by_disk[k].append((angle % (2 * math.pi), len(positions) - 1))
        return len(positions) - 1

    def add(i: int, j: int, weight: float) -> None:
        key = (min(i, j), max(i, j))
        edges[key] = min(weight, edges.get(key, math.inf))

    def link(i: int, j: int) -> None:
        if _segment_clear(positions[i], positions[j], centres, radii):
            add(i, j, float(np.hypot(*(positions[j] - positions[i]))))

    for k, disk in enumerate(disks):
        for end in (0, 1):
            for angle in _point_tangents(positions[end], disk):
                link(end, node(k, angle))
    for (ka, a), (kb, b) in itertools.combinations(enumerate(disks), 2):
        for angle_a, angle_b in _bitangents(a, b):
            link(node(ka, angle_a), node(kb, angle_b))
    # Arcs between consecutive tangent points of each circle that stay out of the other disks.
    for k, disk in enumerate(disks):
        here = sorted(by_disk[k])
        others = np.arange(len(disks)) != k
        for (angle_a, i), (angle_b, j) in zip(here, here[1:] + here[:1], strict=True):
            sweep = (angle_b - angle_a) % (2 * math.pi)
            arc = _arc(disk, angle_a, sweep)
            if len(here) > 1 and not _inside(arc, centres[others], radii[others]).any():
                add(i, j, disk.radius_km * sweep)
    n = len(positions)
    if not edges:
        return None
    (rows, cols), weights = np.array(list(edges)).T, np.array(list(edges.values()))
    # csgraph reads a stored 0 as "no edge": coincident tangent points get a hair of length.
    graph = coo_array((weights + 1e-12, (rows, cols)), shape=(n, n)).tocsr()
    distances, predecessors = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(distances[1]):
        return None
    order = [1]
    while order[-1] != 0:
        order.append(int(predecessors[order[-1]]))
    order.reverse()
    points = [positions[0]]
    for i, j in itertools.pairwise(order):
        at_i, at_j = on_disk[i], on_disk[j]
        if at_i is not None and at_j is not None and at_i[0] == at_j[0]:  # along one circle
            sweep = (at_j[1] - at_i[1]) % (2 * math.pi)
            disk = disks[at_i[0]]
            # Dijkstra took the arc that exists; it was stored one way round.
            weight = edges[(min(i, j), max(i, j))]
            if not math.isclose(disk.radius_km * sweep, weight, rel_tol=1e-9):
                sweep -= 2 * math.pi
            points.extend(_arc(disk, at_i[1], sweep))
        else:
            points.append(positions[j])
    return ZoneFreePath(float(distances[1]), np.array(points))
