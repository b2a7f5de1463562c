"""How planning time grows: with the number of radars and with the number of legs.

A script, not a test. Run: .venv/bin/python bench/bench_scaling.py [--repeats 3] [--quick]
Seeded random scenarios generated here: a route of straight-ish legs of 60-110 km, radars (40 km
zones) scattered uniformly in a field around it, none on a route point. Two sweeps:
- radars: 1, 3, 10, 30, 100 around a 5-leg route (the field grows with the count so the density
  stays that of fig9's, about one zone per 14,000 km^2, so routes are not walled in);
- legs: 1, 5, 20, 50 with 5 radars in the field about the route (at least fig9's density).
Each mission is planned cold (an empty NLP cache directory and no NLP in memory: every shape
compiled) and warm (the same shapes loaded), the warm time the median of ``--repeats`` runs.
Prints one table and the growth laws fitted to it; writes docs/figures/scaling.png.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from planner.leg.transcription import clear_transcriptions
from planner.mission import plan_mission
from planner.scenario import Radar, RoutePoint, Scenario, Vehicle

VEHICLE = Vehicle(
    altitude_km=12.0, speed_min_km_s=0.12, speed_max_km_s=0.25, min_turn_radius_km=5.0
)
#: fig9: 3 zones over its route's bounding box grown by 50 km (about 400 x 330 km).
AREA_PER_RADAR_KM2 = 14_000.0


def scenario(legs: int, radars: int, seed: int) -> Scenario:
    """A seeded mission: ``legs`` legs wandering generally east, ``radars`` zones about it."""
    rng = np.random.default_rng(seed)
    points = [np.zeros(2)]
    heading = math.pi / 2
    for _ in range(legs):
        heading = math.pi / 2 + float(np.clip(heading - math.pi / 2 + rng.uniform(-0.8, 0.8),
                                              -1.2, 1.2))  # fmt: skip
        points.append(
            points[-1] + rng.uniform(60.0, 110.0) * np.array([math.cos(heading), math.sin(heading)])
        )
    route = np.array(points)
    low, high = route.min(axis=0) - 50.0, route.max(axis=0) + 50.0
    # Grow the field to the density wanted, keeping it centred on the route.
    area = float(np.prod(high - low))
    scale = math.sqrt(max(radars * AREA_PER_RADAR_KM2 / area, 1.0))
    centre, half = (low + high) / 2, (high - low) / 2 * scale
    placed: list[Radar] = []
    while len(placed) < radars:
        n, e = rng.uniform(centre - half, centre + half)
        # Route points stay outside every zone (targets inside zones are the paper's case, and
        # fig9's; here the sweep is about how many zones the planner must weigh).
        if np.min(np.hypot(route[:, 0] - n, route[:, 1] - e)) > 45.0:
            placed.append(Radar(name=f"R{len(placed) + 1}", north_km=float(n), east_km=float(e)))
    return Scenario(
        name=f"scaling-l{legs}-r{radars}-s{seed}",
        origin={"lat_deg": 35.0, "lon_deg": -117.0},  # type: ignore[arg-type]
        vehicle=VEHICLE,
        radars=placed,
        route=[
            RoutePoint(name=f"P{i}", north_km=float(p[0]), east_km=float(p[1]))
            for i, p in enumerate(route)
        ],
    )


def timed(mission: Scenario) -> tuple[float, int, int, int]:
    """Plan once: seconds, legs, solves, largest number of radars a leg's NLP modelled."""
    t0 = time.perf_counter()
    plan = plan_mission(mission)
    seconds = time.perf_counter() - t0
    solves = sum(len(leg.attempts) for leg in plan.legs)
    modelled = max(len(leg.modelled_radars) for leg in plan.legs)
    return seconds, len(plan.legs), solves, modelled


def measure(mission: Scenario, repeats: int) -> dict[str, float]:
    """Cold (empty cache) and warm (median of ``repeats``) planning of one mission."""
    with tempfile.TemporaryDirectory() as cache:
        os.environ["LOWOBS_NLP_CACHE"] = cache
        clear_transcriptions()
        cold, legs, solves, modelled = timed(mission)
        warm = [timed(mission)[0] for _ in range(repeats)]
    clear_transcriptions()
    return {"cold_s": cold, "warm_s": statistics.median(warm), "legs": legs, "solves": solves,
            "modelled": modelled}  # fmt: skip


def _law(x: list[float], y: list[float]) -> float:
    """Exponent b of y ~ a x^b, by least squares in logs."""
    slope, _ = np.polyfit(np.log(x), np.log(y), 1)
    return float(slope)


def main() -> None:
    """Run both sweeps, print the table and the laws, draw the figure."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="smaller sweeps (a smoke run)")
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/scaling.png"))
    args = parser.parse_args()
    radar_counts = [1, 3, 10] if args.quick else [1, 3, 10, 30, 100]
    leg_counts = [1, 5] if args.quick else [1, 5, 20, 50]
    rows: list[tuple[str, int, int, dict[str, float]]] = []
    for radars in radar_counts:
        rows.append(("radars", 5, radars, measure(scenario(5, radars, seed=1), args.repeats)))
        print(f"  radars {radars}: {rows[-1][3]}", flush=True)
    for legs in leg_counts:
        rows.append(("legs", legs, 5, measure(scenario(legs, 5, seed=2), args.repeats)))
        print(f"  legs {legs}: {rows[-1][3]}", flush=True)
    extra = measure(scenario(20, 30, seed=3), args.repeats)
    print()
    print(f"{'sweep':<8}{'legs':>6}{'radars':>8}{'modelled':>10}{'solves':>8}"
          f"{'cold s':>9}{'warm s':>9}{'warm s/leg':>12}")  # fmt: skip
    for sweep, _, radars, m in [*rows, ("30 x 20", 20, 30, extra)]:
        print(f"{sweep:<8}{int(m['legs']):>6}{radars:>8}{int(m['modelled']):>10}"
              f"{int(m['solves']):>8}{m['cold_s']:>9.2f}{m['warm_s']:>9.2f}"
              f"{m['warm_s'] / m['legs']:>12.3f}")  # fmt: skip
    by_radars = [(r, m) for s, _, r, m in rows if s == "radars"]
    by_legs = [(m["legs"], m) for s, _, _, m in rows if s == "legs"]
    b_r = _law([r for r, _ in by_radars], [m["warm_s"] for _, m in by_radars])
    b_l = _law([n for n, _ in by_legs], [m["warm_s"] for _, m in by_legs])
    b_m = _law([max(m["modelled"], 1) for _, m in by_radars], [m["warm_s"] for _, m in by_radars])
    print()
    print(f"warm time ~ radars^{b_r:.2f} (5 legs), ~ legs^{b_l:.2f} (5 radars), "
          f"~ modelled radars per leg^{b_m:.2f}")  # fmt: skip
    print(f"a 20-leg mission among 30 radars: {extra['warm_s']:.2f} s warm, "
          f"{extra['cold_s']:.1f} s cold")  # fmt: skip
    fig, (ax_r, ax_l) = plt.subplots(1, 2, figsize=(10, 4))
    for ax, data, label in ((ax_r, by_radars, "radars (5 legs)"), (ax_l, by_legs, "legs")):
        x = [float(v) for v, _ in data]
        ax.loglog(x, [m["warm_s"] for _, m in data], "o-", label="warm cache")
        ax.loglog(x, [m["cold_s"] for _, m in data], "s--", label="cold cache (compiling)")
        ax.set(xlabel=label, ylabel="planning time (s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle("lowobs planning time vs. threat picture and route length (this machine)")
    fig.tight_layout()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)
    print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
