"""Batch studies: one scenario planned under many seeded variations, and what they show.

A :class:`Variations` says how each variant differs from the study's scenario: each radar moved
by a draw from a stated position uncertainty, the top speed, the guidance model and the risk
weight drawn from stated sets or ranges. Variant 0 is the scenario as given (the nominal plan),
unless asked otherwise. Each variant is planned as any mission is; :func:`study_row` turns its
plan into one row of the study's table, scored by the reference evaluator (the tables). The
summary (:func:`summarize`) gives the distributions of expected detections, time and length,
how each leg's exposure spreads across the variants (its sensitivity), and what the nominal
route would suffer if the radars were where each variant put them: the analyst's "how robust is
this route to where the radars really are".
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import Field, model_validator

from planner.guidance import GUIDANCE_NAMES
from planner.scenario import Scenario, StrictModel

#: Quantiles the summary gives of every figure.
QUANTILES = (0.1, 0.5, 0.9)


class Variations(StrictModel):
    """How the variants of a study are drawn (all seeded: one seed, one study)."""

    count: Annotated[int, Field(ge=1, le=10_000)]
    seed: int = 0
    #: Each radar's north and east moved by independent normal draws of this 1-sigma (km).
    radar_sigma_km: Annotated[float, Field(ge=0, le=100)] = 0.0
    #: The vehicle's top speed drawn uniformly in [low, high] (km/s); None: as given.
    speed_max_km_s: tuple[float, float] | None = None
    #: The guidance model drawn uniformly among these; None: as given.
    guidance: Annotated[list[str], Field(min_length=1, max_length=10)] | None = None
    #: The objective's risk weight drawn log-uniformly in [low, high]; None: as given.
    risk_weight: tuple[float, float] | None = None
    #: Variant 0 is the scenario itself (the nominal plan the others are compared with).
    include_nominal: bool = True

    @model_validator(mode="after")
    def _check(self) -> Variations:
        for name in ("speed_max_km_s", "risk_weight"):
            bounds = getattr(self, name)
            if bounds is not None and not (0 < bounds[0] <= bounds[1] and math.isfinite(bounds[1])):
                raise ValueError(
                    f"{name}: got {list(bounds)}, expected [low, high] with 0 < low <= high"
                )
        unknown = sorted(set(self.guidance or ()) - set(GUIDANCE_NAMES))
        if unknown:
            raise ValueError(
                f"guidance: got {unknown}, expected names among {list(GUIDANCE_NAMES)}"
            )
        return self


@dataclass(frozen=True)
class Variant:
    """One variant of a study: its index, its scenario, and what was drawn for it."""

    index: int
    scenario: Scenario
    #: The drawn values by column name (radar offsets in km, speed, model, weight).
    drawn: dict[str, float | str]


def draw_variants(scenario: Scenario, variations: Variations) -> list[Variant]:
    """Draw the study's variants of ``scenario`` (the same seed gives the same variants).

    Raises
    ------
    ValueError
        A drawn top speed at or below the vehicle's lowest speed, naming both.
    """
    low_speed = scenario.vehicle.speed_min_km_s
    if variations.speed_max_km_s is not None and variations.speed_max_km_s[0] <= low_speed:
        raise ValueError(
            f"variations.speed_max_km_s: got low {variations.speed_max_km_s[0]}, expected more "
            f"than the vehicle's speed_min_km_s = {low_speed}"
        )
    rng = np.random.default_rng(variations.seed)
    variants = []
    for index in range(variations.count):
        if index == 0 and variations.include_nominal:
            variants.append(Variant(0, scenario, {}))
            continue
        drawn: dict[str, float | str] = {}
        radars = []
        for k, radar in enumerate(scenario.radars):
            dn, de = (
                rng.normal(0.0, variations.radar_sigma_km, 2)
                if variations.radar_sigma_km
                else (0.0, 0.0)
            )
            drawn[f"radar_{k}_dn_km"], drawn[f"radar_{k}_de_km"] = float(dn), float(de)
            radars.append(radar.model_copy(update={
                "north_km": radar.north_km + float(dn), "east_km": radar.east_km + float(de),
            }))  # fmt: skip
        vehicle, objective, guidance = scenario.vehicle, scenario.objective, scenario.guidance
        if variations.speed_max_km_s is not None:
            speed = float(rng.uniform(*variations.speed_max_km_s))
            drawn["speed_max_km_s"] = speed
            vehicle = vehicle.model_copy(update={"speed_max_km_s": speed})
        if variations.guidance is not None:
            guidance = str(variations.guidance[int(rng.integers(len(variations.guidance)))])
            drawn["guidance"] = guidance
        if variations.risk_weight is not None:
            low, high = np.log(variations.risk_weight)
            weight = float(np.exp(rng.uniform(low, high)))
            drawn["risk_weight"] = weight
            objective = objective.model_copy(update={"risk_weight": weight})
        document = scenario.model_dump(mode="json") | {
            "name": f"{scenario.name}#{index}",
            "radars": [r.model_dump(mode="json") for r in radars],
            "vehicle": vehicle.model_dump(mode="json"),
            "objective": objective.model_dump(mode="json"),
            "guidance": guidance,
        }
        variants.append(Variant(index, Scenario.model_validate(document), drawn))
    return variants


def study_row(variant: Variant, plan: dict[str, Any]) -> dict[str, Any]:
    """Return the table row of a planned variant (``plan``: its plan document as JSON).

    Every figure is the reference evaluator's (the tables), as the plan document holds it; a
    leg's figures are ``leg_<k>_expected_detections`` and ``leg_<k>_time_s``.
    """
    metrics = plan["metrics"]
    row: dict[str, Any] = {
        "variant": variant.index, **variant.drawn,
        "succeeded": bool(plan["succeeded"]),
        "expected_detections": metrics["expected_detections"],
        "detection_probability": metrics["detection_probability"],
        "mission_time_s": metrics["mission_time_s"],
        "path_length_km": metrics["path_length_km"],
        "planning_time_s": plan.get("planning_time_s"),
    }  # fmt: skip
    for k, leg in enumerate(plan["legs"]):
        row[f"leg_{k}_expected_detections"] = leg["metrics"]["expected_detections"]
        row[f"leg_{k}_time_s"] = leg["metrics"]["mission_time_s"]
    return row


def failed_row(variant: Variant, error: str) -> dict[str, Any]:
    """Return the table row of a variant whose planning failed (its figures empty)."""
    return {"variant": variant.index, **variant.drawn, "succeeded": False, "error": error}


def _quantiles(values: list[float]) -> dict[str, float] | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return None
    q = np.quantile(finite, QUANTILES)
    return {"p10": float(q[0]), "p50": float(q[1]), "p90": float(q[2]),
            "mean": float(np.mean(finite)), "n": len(finite)}  # fmt: skip


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Return the study's summary: distributions, each leg's sensitivity, the nominal route.

    ``rows`` is the table (:func:`study_row`, :func:`failed_row`, with the nominal route's
    column from :func:`add_nominal_route`), any order. A leg's sensitivity is the spread
    (p90 - p10) of its expected detections over the variants that planned; legs whose spread
    is at least a tenth of the median mission's expected detections are listed as sensitive,
    most sensitive first.
    """
    planned = [r for r in rows if r.get("succeeded")]
    summary: dict[str, Any] = {
        "variants": len(rows), "succeeded": len(planned), "failed": len(rows) - len(planned),
        **{name: _quantiles([r[name] for r in planned])
           for name in ("expected_detections", "mission_time_s", "path_length_km",
                        "planning_time_s")},
    }  # fmt: skip
    legs = sorted({int(k.split("_")[1]) for r in planned for k in r if k.startswith("leg_")})
    median = (summary["expected_detections"] or {}).get("p50", 0.0)
    per_leg = []
    for k in legs:
        spread = _quantiles([r[f"leg_{k}_expected_detections"] for r in planned
                             if f"leg_{k}_expected_detections" in r])  # fmt: skip
        if spread is None:
            continue
        per_leg.append({"leg": k, **spread, "spread": spread["p90"] - spread["p10"]})
    summary["legs"] = per_leg
    summary["sensitive_legs"] = [
        leg["leg"] for leg in sorted(per_leg, key=lambda leg: -leg["spread"])
        if median > 0 and leg["spread"] >= 0.1 * median
    ]  # fmt: skip
    summary["nominal_route_expected_detections"] = _quantiles(
        [r[NOMINAL_ROUTE] for r in rows if r.get(NOMINAL_ROUTE) is not None]
    )
    return summary


#: The column of what the nominal plan's flight would suffer among each variant's radars.
NOMINAL_ROUTE = "nominal_route_expected_detections"


def add_nominal_route(
    rows: list[dict[str, Any]], nominal_plan: dict[str, Any], variants: list[Variant]
) -> None:
    """Score the nominal plan's flight against each variant's radars, into :data:`NOMINAL_ROUTE`.

    What the nominal route would suffer if the radars stood where each variant put them, by
    the reference evaluator; rows are matched to variants by their ``variant`` index.
    """
    from planner.document import PlanDocument
    from planner.evaluation import evaluate_track
    from planner.track import TrackSamples

    document = PlanDocument.model_validate(nominal_plan)
    samples = TrackSamples.concatenate([leg.samples.track() for leg in document.legs])
    by_index = {v.index: v for v in variants}
    for row in rows:
        radars = by_index[row["variant"]].scenario.radars
        row[NOMINAL_ROUTE] = evaluate_track(
            samples, radars, document.scenario.vehicle
        ).expected_detections


def finish_table(
    rows: list[dict[str, Any]], nominal_plan: dict[str, Any] | None, variants: list[Variant]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Return the study's finished table and its summary.

    The table is by variant, with the nominal route's column when there is a nominal plan.
    """
    table = sorted((dict(r) for r in rows), key=lambda r: int(r["variant"]))
    if nominal_plan is not None:
        add_nominal_route(table, nominal_plan, variants)
    return table, summarize(table)


def columns(rows: list[dict[str, Any]]) -> list[str]:
    """Return the table's columns in a reader's order: variant, drawn values, figures, legs."""
    seen: dict[str, None] = {}
    for row in rows:
        seen.update(dict.fromkeys(row))
    names = list(seen)
    legs = sorted((n for n in names if n.startswith("leg_")),
                  key=lambda n: (int(n.split("_")[1]), n))  # fmt: skip
    # Each radar's north offset, then its east one, as they are drawn.
    radars = sorted((n for n in names if n.startswith("radar_")),
                    key=lambda n: (int(n.split("_")[1]), n.endswith("_de_km")))  # fmt: skip
    drawn = [*radars, *(n for n in DRAWN if n in seen)]
    rest = [n for n in names if n not in legs and n not in drawn and n != "variant"]
    return ["variant", *drawn, *rest, *legs]


#: Columns drawn for a variant besides the radar offsets.
DRAWN = ("speed_max_km_s", "guidance", "risk_weight")


class ParquetUnavailableError(RuntimeError):
    """Parquet needs pyarrow, an optional dependency (``pip install 'lowobs[parquet]'``)."""


def write_table(rows: list[dict[str, Any]], path: Path, kind: str) -> Path:
    """Write the table as ``kind`` ``csv`` (the standard library) or ``parquet`` (pyarrow).

    A missing value is an empty CSV field or a Parquet null; booleans are ``true``/``false``.

    Raises
    ------
    ValueError
        Another ``kind``.
    ParquetUnavailableError
        Parquet asked for without pyarrow installed.
    """
    names = columns(rows)
    if kind == "csv":
        with path.open("w", newline="", encoding="utf-8") as file:
            writer = csv.writer(file, quoting=csv.QUOTE_MINIMAL)
            writer.writerow(names)
            for row in rows:
                writer.writerow(["" if row.get(n) is None else
                                 str(row[n]).lower() if isinstance(row[n], bool) else row[n]
                                 for n in names])  # fmt: skip
        return path
    if kind != "parquet":
        raise ValueError(f"format: got {kind!r}, expected 'csv' or 'parquet'")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ParquetUnavailableError(
            "format: parquet needs pyarrow, which is not installed: pip install 'lowobs[parquet]'"
        ) from exc
    pq.write_table(pa.table({name: [row.get(name) for row in rows] for name in names}), path)
    return path


def plot_study(rows: list[dict[str, Any]], summary: dict[str, Any], path: Path, title: str) -> Path:
    """Draw the study: expected detections and time of the variants, and each leg's spread."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planner.rendering import literal, rendering

    planned = [r for r in rows if r.get("succeeded")]
    with rendering():
        fig, (ax_d, ax_t, ax_l) = plt.subplots(1, 3, figsize=(15, 4.8))
        detections = [r["expected_detections"] for r in planned]
        flown = [r[NOMINAL_ROUTE] for r in rows if r.get(NOMINAL_ROUTE) is not None]
        bins = np.histogram_bin_edges([*detections, *flown], bins=min(40, max(5, len(rows) // 5)))
        ax_d.hist(detections, bins=bins, color="indianred", alpha=0.8,
                  label="each variant re-planned")  # fmt: skip
        if flown:
            ax_d.hist(flown, bins=bins, histtype="step", color="black", lw=1.5,
                      label="the nominal route, flown among them")  # fmt: skip
        ax_d.set(xlabel="expected detections (reference evaluator)", ylabel="variants")
        ax_d.legend(fontsize=8)
        ax_t.scatter([r["mission_time_s"] for r in planned], detections, s=8, alpha=0.6)
        ax_t.set(xlabel="mission time (s)", ylabel="expected detections")
        legs = summary["legs"]
        x = [leg["leg"] + 1 for leg in legs]
        ax_l.bar(x, [leg["p50"] for leg in legs], color="steelblue", alpha=0.7, label="median")
        ax_l.errorbar(x, [leg["p50"] for leg in legs],
                      yerr=[[leg["p50"] - leg["p10"] for leg in legs],
                            [leg["p90"] - leg["p50"] for leg in legs]],
                      fmt="none", ecolor="black", capsize=3, label="p10-p90")  # fmt: skip
        p90_of = {leg["leg"]: leg["p90"] for leg in legs}
        for k in summary["sensitive_legs"]:
            ax_l.annotate("sensitive", (k + 1, p90_of[k]), ha="center", va="bottom", fontsize=7,
                          color="darkred")  # fmt: skip
        ax_l.set(xlabel="leg", ylabel="expected detections of the leg", xticks=x)
        ax_l.legend(fontsize=8)
        for ax in (ax_d, ax_t, ax_l):
            ax.grid(alpha=0.3)
        fig.suptitle(f"{literal(title)}: {summary['succeeded']} of {summary['variants']} "
                     "variants planned")  # fmt: skip
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return path
