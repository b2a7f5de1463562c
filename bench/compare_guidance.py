"""The paper's ANN vs B-spline comparison (Sec. V, Figs. 7-12), measured: a script, not a test.

Plans fig7, fig8 and fig9 with each guidance model and scores every plan on the reference
evaluator (the tables), so the models are compared on the same ruler, not on their own smooth
surfaces. Smoothness is measured from the 1 s samples alone: the total turning int |kappa| ds
(rad), the bending energy int kappa^2 ds (1/km) and the number of turn reversals (sign changes of
the curvature where it exceeds 5 % of the limit). Writes one PNG per scenario with the ground
tracks of every model over the zones.

Run: .venv/bin/python bench/compare_guidance.py [--guidance ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from planner.mission import MissionPlan, plan_mission
from planner.plots import draw_scenario
from planner.scenario import load_scenario
from planner.track import TrackSamples

REVERSAL_FRACTION = 0.05


def turning(samples: TrackSamples, curvature_limit_per_km: float) -> tuple[float, float, int]:
    """Total turning (rad), bending energy (1/km) and turn reversals of a sampled flight."""
    heading = np.unwrap(samples.heading_rad)
    step_km = np.hypot(np.diff(samples.north_km), np.diff(samples.east_km))
    keep = step_km > 1e-9
    signed = np.diff(heading)[keep] / step_km[keep]  # curvature between samples, 1/km
    ds = step_km[keep]
    total = float(np.sum(np.abs(signed) * ds))
    energy = float(np.sum(signed**2 * ds))
    turns = np.sign(signed[np.abs(signed) > REVERSAL_FRACTION * curvature_limit_per_km])
    return total, energy, int(np.count_nonzero(np.diff(turns)))


def row(name: str, guidance: str, plan: MissionPlan, wall_s: float) -> dict[str, str]:
    """The comparison's figures for one plan."""
    m = plan.metrics
    total, energy, reversals = turning(plan.samples, m.curvature_limit_per_km)
    return {
        "scenario": name,
        "guidance": guidance,
        "legs": ",".join(leg.status[:4] for leg in plan.legs),
        "path km": f"{m.path_length_km:.1f}",
        "time s": f"{m.mission_time_s:.0f}",
        "detect scans": f"{m.expected_detections:.2f}",
        "P(detect)": f"{m.detection_probability:.3g}",
        "in zones s": f"{m.time_in_zones_s:.0f}",
        "k max/limit": f"{m.max_curvature_per_km / m.curvature_limit_per_km:.2f}",
        "turning rad": f"{total:.2f}",
        "bending 1/km": f"{energy:.3f}",
        "reversals": str(reversals),
        "plan s": f"{wall_s:.1f}",
    }


def plot(name: str, plans: dict[str, MissionPlan], path: Path) -> None:
    """Ground tracks of every model over the zones, with the route."""
    scenario = next(iter(plans.values())).scenario
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_scenario(ax, scenario)
    for guidance, plan in plans.items():
        s = plan.samples
        label = f"{guidance}: {plan.metrics.expected_detections:.1f} detecting scans"
        ax.plot(s.east_km, s.north_km, lw=1.5, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(f"{name}: ground tracks by guidance model (scored on the tables)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    """Plan, score, print the table and write the figures."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--guidance", nargs="+", default=["ann_log", "ann", "bspline"])
    parser.add_argument("--scenarios", nargs="+", default=["fig7", "fig8", "fig9"])
    parser.add_argument("--out", type=Path, default=Path("guidance-comparison"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.scenarios:
        plans: dict[str, MissionPlan] = {}
        for guidance in args.guidance:
            scenario = load_scenario(name).model_copy(update={"guidance": guidance})
            plan_mission(scenario)  # builds the NLPs: the time below is planning alone
            t0 = time.perf_counter()
            plans[guidance] = plan_mission(scenario)
            rows.append(row(name, guidance, plans[guidance], time.perf_counter() - t0))
        plot(name, plans, args.out / f"{name}.png")
    columns = list(rows[0])
    widths = [max(len(c), *(len(r[c]) for r in rows)) for c in columns]
    print(" | ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True)))
    for r in rows:
        print(" | ".join(r[c].rjust(w) for c, w in zip(columns, widths, strict=True)))
    print(f"figures: {args.out}/<scenario>.png")


if __name__ == "__main__":
    main()
