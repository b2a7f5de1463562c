"""Live re-planning benchmark: fig9 flown by the mock, a radar popping up ahead (a script).

Run: .venv/bin/python bench/bench_live.py [--runs 10] [--time-scale 40] [--mock thread]
[--max-bank-deg 60]
Each run flies fig9 with ``lowobs fly``'s loop (``service.live.fly``) against the mock (ArduPilot
profile, real UDP sockets; in a process of its own, as a real vehicle is, unless ``--mock thread``:
its Python then shares this process's interpreter lock; its roll limit the mock's 60 degrees
unless ``--max-bank-deg`` says otherwise); a radar named R4 appears at plan time
``at_s`` 12 km to one side of the planned track at ``beside_s`` (on leg T1 -> W2, the paper's leg
3). Runs vary the pop-up time (700-780 s, so that the handover falls about T1) and the side and
place of the radar. One more flight of the plan without re-planning is the baseline: both are
scored on the tables from the flown tracks, under the threats with R4, from the handover to
``END_S``.

Prints the machine's speed (:func:`machine_probe_s`) at the start and end and the CPU time the
hypervisor took from it meanwhile (:class:`machine.MachineWatch`), one row per run and
the summary: update -> verified (p50, p95), the steps' medians,
exposure to R4 with and without re-planning, the flown limits around the splice and the largest
distance from the plan in force; draws docs/figures/live_fig9.png of the first run. Where a
handover falls inside R4's zone some exposure cannot be avoided: the "exit floor" column is what
the fastest way out of the zone from the flown handover state saves (:func:`exit_floor`).
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from machine import MachineWatch, machine_probe_s

from planner.document import PlanDocument
from planner.evaluation import score_track
from planner.handover import distance_from_plan_in_force_m, point_beside
from planner.leg.transcription import compile_shapes, popup_shapes
from planner.limits import limit_margins, stretch_margins
from planner.mission import plan_mission
from planner.plots import draw_scenario
from planner.scenario import Radar, Scenario, load_scenario
from planner.track import TrackSamples, turn_then_straight
from service.live.fly import FlightReport, UpdateSchedule, fly
from service.live.records import HandoverLead
from service.mavlink.upload import UploadRequest
from sitl_mock.vehicle import MockVehicle, VehicleConfig

END_S = 1400.0
#: (pop-up plan time, plan time of the track point the radar is placed beside, side km: + right)
RUNS = [
    (700.0, 1150.0, -12.0), (720.0, 1100.0, 12.0), (740.0, 1200.0, -12.0), (760.0, 1150.0, 12.0),
    (780.0, 1100.0, -12.0), (700.0, 1200.0, 12.0), (720.0, 1150.0, -12.0), (740.0, 1100.0, 12.0),
    (760.0, 1200.0, -12.0), (780.0, 1150.0, 12.0), (710.0, 1125.0, -12.0), (750.0, 1175.0, 12.0),
]  # fmt: skip


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def exit_floor(state: TrackSamples, radar: Radar, scenario: Scenario, t_s: float) -> float:
    """Return the least exposure to ``radar`` of leaving its zone the fastest way from ``state``.

    From the first sample of ``state`` (the flown position and velocity at the handover): a
    minimum-radius turn, then straight at top speed, to each of 180 points just outside the zone
    (the mission after it ignored). Zero where the vehicle is still outside the zone and can turn
    away; where the handover falls inside it, no re-plan can do better than about this.
    """
    vehicle = scenario.vehicle
    start = (float(state.north_km[0]), float(state.east_km[0]))
    heading = math.atan2(float(state.velocity_east_km_s[0]), float(state.velocity_north_km_s[0]))
    edge_km = radar.engagement_radius_km + 0.5
    only = scenario.model_copy(update={"radars": [radar]})
    return min(
        score_track(
            turn_then_straight(
                start, heading,
                (radar.north_km + edge_km * math.cos(a), radar.east_km + edge_km * math.sin(a)),
                vehicle.min_turn_radius_km, vehicle.speed_max_km_s, t_s,
            ),
            only,
        ).expected_detections
        for a in np.linspace(0.0, 2 * math.pi, 180, endpoint=False)
    )  # fmt: skip


@contextmanager
def mock_vehicle(
    connection: str, time_scale: float, where: str, max_bank_deg: float
) -> Iterator[None]:
    """Run a mock ArduPilot vehicle on ``connection``: in a process of its own, or a thread here.

    A process of its own is how a ground station meets a real vehicle (or the SITL): nothing
    of it runs under this process's interpreter lock. In a thread, the mock's Python shares
    that lock with the re-plan's solves (``lowobs mock-vehicle`` is the same mock either way).
    """
    if where == "thread":
        config = VehicleConfig(
            autopilot="ardupilot", time_scale=time_scale, max_bank_deg=max_bank_deg
        )
        with MockVehicle(connection, config):
            yield
        return
    command = [sys.executable, "-c", "from service.cli import main; main()", "mock-vehicle",
               "--connection", connection, "--time-scale", str(time_scale),
               "--max-bank-deg", str(max_bank_deg)]  # fmt: skip
    with subprocess.Popen(command, stdout=subprocess.PIPE, text=True) as process:
        try:
            assert process.stdout is not None
            process.stdout.readline()  # its "mock ... vehicle on ..." line: listening
            yield
        finally:
            process.terminate()
            process.wait(timeout=10)


def flight(
    plan: PlanDocument, schedule: UpdateSchedule, time_scale: float, mock: str,
    max_bank_deg: float,
) -> FlightReport:  # fmt: skip
    """Fly ``plan`` on a fresh mock with ``schedule``'s updates, until END_S."""
    port = _port()
    with mock_vehicle(f"udpin:127.0.0.1:{port}", time_scale, mock, max_bank_deg):
        return fly(plan, UploadRequest(f"udpout:127.0.0.1:{port}"), schedule, END_S, HandoverLead())


def main() -> None:
    """Run the benchmark and print its table."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument(
        "--case", type=int, default=None, help="fly only this case of the list (1-based)"
    )
    parser.add_argument("--time-scale", type=float, default=40.0)
    parser.add_argument(
        "--mock", choices=["process", "thread"], default="process",
        help="the mock vehicle in a process of its own (as a real one) or in a thread here",
    )  # fmt: skip
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/live_fig9.png"))
    parser.add_argument(
        "--max-bank-deg", type=float, default=VehicleConfig().max_bank_deg,
        help="the mock's roll limit (52.1: the bank fig9's 5 km turns need at its top speed)",
    )  # fmt: skip
    parser.add_argument(
        "--plan-radius-factor", type=float, default=1.0,
        help="plan with the minimum turn radius times this (a margin for the autopilot's L1 "
        "tracking); the flown turns are still judged against the airframe's radius",
    )  # fmt: skip
    args = parser.parse_args()
    watch = MachineWatch()
    print(f"machine probe at the start: fig7 planned in {machine_probe_s():.3f} s")
    scenario = load_scenario("fig9")  # the airframe's limits: what the flown track is judged on
    planned = scenario.with_turn_radius_margin(args.plan_radius_factor)
    print(
        f"planned with a {planned.vehicle.min_turn_radius_km:.2f} km minimum turn radius "
        f"(the airframe's {scenario.vehicle.min_turn_radius_km:.2f} km)"
    )
    # The flights measure re-plans, not gcc: the shapes a pop-up needs are compiled first (a
    # live mission also starts compiling them, but at 40x the pop-up comes 18 s later).
    t0 = time.perf_counter()
    statuses = compile_shapes(popup_shapes(planned), jobs=os.cpu_count() or 1)
    print(f"pop-up shapes: {', '.join(statuses)} ({time.perf_counter() - t0:.1f} s)")
    plan = plan_mission(planned).to_document()
    print(f"the mock's roll limit: {args.max_bank_deg:.1f} deg")
    fly_mock = partial(
        flight, time_scale=args.time_scale, mock=args.mock, max_bank_deg=args.max_bank_deg
    )
    baseline = fly_mock(plan, UpdateSchedule(updates=[]))
    assert baseline.track is not None
    rows = []
    print(f"{'at s':>6} {'R4 beside':>10} {'outcome':>8} {'handover s':>10} {'verified s':>10} "
          f"{'R4 flown':>8} {'R4 kept':>8} {'less':>6} {'vmax':>6} {'vmin':>6} {'R min':>6} "
          f"{'R min kept':>10} {'jump m':>7} {'exit floor':>10} {'1 s: R min':>10} "
          f"{'kept':>6}")  # fmt: skip
    # The autopilot's own tightest turn, anywhere in the flight without a re-plan: L1 guidance
    # turns at the bank limit for a moment at many of the arc's waypoints (the mock's 60 deg at
    # 248 m/s is 0.72 of fig9's 5 km), so a splice is judged against this, not against 1.
    anywhere = limit_margins(baseline.track.between(0.0, END_S), scenario.vehicle)
    # Its 1 s samples, once: every window's 1 s figure and the flight's own are read on them.
    baseline_1s = baseline.track.between(0.0, END_S).resampled(1.0)
    cases = RUNS[: args.runs] if args.case is None else [RUNS[args.case - 1]]
    for at_s, beside_s, side_km in cases:
        north, east = point_beside(plan, beside_s, side_km)
        update = {"add_radars": [{"name": "R4", "north_km": north, "east_km": east}]}
        schedule = UpdateSchedule.model_validate(
            {"updates": [{"at_s": at_s, "id": "popup", "update": update}]}
        )
        report = fly_mock(plan, schedule)
        record = report.records[0]
        with_r4 = scenario.model_copy(
            update={"radars": [*scenario.radars, Radar(name="R4", north_km=north, east_km=east)]}
        )
        handover = record.handover_time_s or at_s
        assert report.track is not None
        flown = score_track(report.track.between(handover, END_S), with_r4).radars[-1]
        kept = score_track(baseline.track.between(handover, END_S), with_r4).radars[-1]
        # The flown limits around the splice, and the distance from the plan in force (the old
        # plan before the handover, the new one after).
        # Each window read on its whole flight's differences (planner.limits.stretch_margins).
        window = (handover - 60.0, handover + 120.0)
        margins = stretch_margins(report.track, scenario.vehicle, *window)
        # The same window of the flight without re-planning: how tight the mock turns at any
        # waypoint (bank-limited, so tighter where it flies slower), splice or not.
        unspliced = stretch_margins(baseline.track, scenario.vehicle, *window)
        # The same two windows on 1 s samples (the grid; the flown track is 0.5 s).
        turns_1s = tuple(
            stretch_margins(flight, scenario.vehicle, *window).turn_radius_ratio
            for flight in (report.track.between(0.0, END_S).resampled(1.0), baseline_1s)
        )
        near = report.track.between(handover - 120.0, handover + 300.0)
        jump_m = float(np.max(distance_from_plan_in_force_m(near, plan, report.plan, handover)))
        less = 1.0 - flown.expected_detections / kept.expected_detections
        radar = with_r4.radars[-1]
        floor = exit_floor(report.track.between(handover), radar, with_r4, handover)
        floor_less = 1.0 - floor / kept.expected_detections
        rows.append(
            (record, flown.expected_detections, kept.expected_detections, less, margins, jump_m,
             unspliced, floor_less, report.rehearsal.total_s if report.rehearsal else None,
             turns_1s)
        )  # fmt: skip
        print(f"{at_s:6.0f} {beside_s:6.0f}{side_km:+4.0f} {record.outcome:>8} {handover:10.0f} "
              f"{record.total_s:10.2f} {flown.expected_detections:8.1f} "
              f"{kept.expected_detections:8.1f} {100 * less:5.0f}% {margins.speed_max_ratio:6.3f} "
              f"{margins.speed_min_ratio:6.3f} {margins.turn_radius_ratio:6.3f} "
              f"{unspliced.turn_radius_ratio:10.3f} {jump_m:7.0f} {100 * floor_less:9.0f}% "
              f"{turns_1s[0]:6.3f} {turns_1s[1]:6.3f}", flush=True)  # fmt: skip
        if record.outcome != "spliced":  # why, and where the time went
            print(f"       {record.line()}", flush=True)
        else:  # where the time went
            steps = " ".join(f"{k} {v:.2f}" for k, v in record.timings_s.items())
            print(f"       {steps}", flush=True)
        if len(rows) == 1:
            draw(plan, report, with_r4, handover, args.figure)
    totals = [r[0].total_s for r in rows if r[0].outcome == "spliced"]
    print(f"\nspliced {len(totals)} of {len(rows)}; of those, update -> verified p50 "
          f"{np.percentile(totals, 50):.2f} s, p95 {np.percentile(totals, 95):.2f} s, max "
          f"{max(totals):.2f} s")  # fmt: skip
    for step in ("predict", "solve", "convert", "upload", "verify", "handover"):
        values = [r[0].timings_s.get(step, 0.0) for r in rows if r[0].outcome == "spliced"]
        print(f"  {step:9s} median {statistics.median(values):.3f} s, max {max(values):.3f} s")
    rehearsed = [r[8] for r in rows if r[8] is not None]
    if rehearsed:
        print(
            f"  rehearsal at the start (the first lead where longer than the "
            f"{HandoverLead().first_guess_s:.0f} s guess): "
            f"median {statistics.median(rehearsed):.2f} s, max {max(rehearsed):.2f} s"
        )
    savings = [r[3] for r in rows]
    print(
        f"R4 exposure with re-planning vs without: median {100 * statistics.median(savings):.0f} "
        f"% less, worst {100 * min(savings):.0f} % less (flown, on the tables, from the handover "
        f"to {END_S:.0f} s)"
    )
    inside = [(r[3], r[7]) for r in rows if r[7] < 0.999]
    if inside:
        print(
            f"  {len(inside)} handover(s) inside R4's zone: there the fastest exit alone (the "
            f"'exit floor') saves {', '.join(f'{100 * f:.0f}' for _, f in inside)} % and the "
            f"re-plan {', '.join(f'{100 * x:.0f}' for x, _ in inside)} %"
        )
    print(f"around the splice: speed up to {max(r[4].speed_max_ratio for r in rows):.3f} of max, "
          f"down to {min(r[4].speed_min_ratio for r in rows):.3f} of min, turn radius at least "
          f"{min(r[4].turn_radius_ratio for r in rows):.3f} of the minimum (without the re-plan, "
          f"the same windows: {min(r[6].turn_radius_ratio for r in rows):.3f}; anywhere in that "
          f"flight: {anywhere.turn_radius_ratio:.3f}); largest distance from the plan in force "
          f"{max(r[5] for r in rows):.0f} m")  # fmt: skip
    anywhere_1s = limit_margins(baseline_1s, scenario.vehicle)
    print(f"  on 1 s samples: turn radius at least {min(r[9][0] for r in rows):.3f} of the "
          f"minimum around the splice (without the re-plan, the same windows: "
          f"{min(r[9][1] for r in rows):.3f}; anywhere: "
          f"{anywhere_1s.turn_radius_ratio:.3f})")  # fmt: skip
    print(f"figure: {args.figure}")
    print(f"machine probe at the end: fig7 planned in {machine_probe_s():.3f} s")
    print(watch.line())


def draw(
    plan: PlanDocument, report: FlightReport, scenario: object, handover_s: float, path: Path
) -> None:
    """The first run: planned, re-planned and flown tracks, and the pop-up radar's zone."""
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_scenario(ax, report.plan.scenario)
    old, new = plan.track(), report.plan.track()
    ax.plot(old.east_km, old.north_km, "-", color="tab:blue", lw=1.2, label="plan at take-off")
    after = new.between(handover_s, math.inf)
    ax.plot(
        after.east_km, after.north_km, "-", color="tab:green", lw=2.0, label="re-planned remainder"
    )
    assert report.track is not None
    ax.plot(
        report.track.east_km,
        report.track.north_km,
        "--",
        color="k",
        lw=0.8,
        label="flown (telemetry)",
    )
    at = new.between(handover_s, handover_s + 1.0)
    ax.plot(
        at.east_km[:1],
        at.north_km[:1],
        "o",
        color="tab:green",
        ms=8,
        label=f"handover at {handover_s:.0f} s",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title("fig9 flown live: R4 pops up, the remainder is re-planned and spliced")
    ax.legend(loc="lower right", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
