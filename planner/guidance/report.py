"""Fit errors and physical sanity of every guidance model, measured against the tables.

Measures (all at the table entries unless said otherwise):

- signature: RMS and max abs error of log10 s (predictions clamped to [1e-6, 1] first, as the
  evaluator does), and the paper's measure, the sum of squared errors of s itself;
- PD: RMS, max abs error and sum of squared errors of PD;
- off-sample: RMS and max abs error against the reference evaluator on dense grids;
- sanity on dense grids: PD within [0, 1], PD non-increasing in range, PD non-decreasing in
  signature, s symmetric in +-azimuth (and s > 0), each with the worst violation and where it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.arrays import FloatArray
from planner.guidance import GUIDANCE_NAMES, load_guidance
from planner.guidance.base import SIGNATURE_MAX, SIGNATURE_MIN, GuidanceModel
from planner.tables import load_detection_table, load_signature_table

#: Changes smaller than this are float noise, not violations.
SANITY_TOLERANCE = 1e-9


@dataclass(frozen=True)
class SanityGrids:
    """Dense grids the sanity checks and off-sample errors are evaluated on."""

    elevation_deg: FloatArray
    azimuth_deg: FloatArray  # 0 ... 180; the check mirrors it
    signature: FloatArray  # log-spaced, ascending
    range_km: FloatArray  # ascending


def default_grids() -> SanityGrids:
    """1 deg in elevation, 0.25 deg in azimuth, 20 signatures a decade, 0.5 km in range."""
    return SanityGrids(
        elevation_deg=np.arange(-90.0, 90.0 + 1e-9, 1.0),
        azimuth_deg=np.arange(0.0, 180.0 + 1e-9, 0.25),
        signature=np.logspace(-6.0, 0.0, 121),
        range_km=np.arange(0.5, 500.0 + 1e-9, 0.5),
    )


def _log10_clamped(s: FloatArray) -> FloatArray:
    out: FloatArray = np.log10(np.clip(s, SIGNATURE_MIN, SIGNATURE_MAX))
    return out


def _worst(values: FloatArray, where: dict[str, FloatArray]) -> dict[str, Any]:
    """Largest entry of ``values`` (a violation amount), with the grid coordinates it sits at."""
    index = np.unravel_index(int(np.argmax(values)), values.shape)
    amount = float(values[index])
    out: dict[str, Any] = {"violated": amount > SANITY_TOLERANCE, "worst": amount}
    out["at"] = {k: float(v[index]) for k, v in where.items()}
    out["count"] = int(np.sum(values > SANITY_TOLERANCE))
    return out


def signature_errors(model: GuidanceModel) -> dict[str, Any]:
    """Signature fit at the 77 table entries, plus off-sample error on a dense grid."""
    e_deg, a_deg, s_true = load_signature_table().samples()
    s_pred = model.signature(np.radians(e_deg), np.radians(a_deg))
    err_log = _log10_clamped(s_pred) - np.log10(s_true)
    return {
        "params": model.signature_params,
        "rmse_log10": float(np.sqrt(np.mean(err_log**2))),
        "max_abs_log10": float(np.max(np.abs(err_log))),
        "sse": float(np.sum((s_pred - s_true) ** 2)),
        "samples": int(s_true.size),
    }


def pd_errors(model: GuidanceModel) -> dict[str, Any]:
    """PD fit at the 28 table entries."""
    s, r, pd_true = load_detection_table().samples()
    err = model.pd(s, r) - pd_true
    return {
        "params": model.pd_params,
        "rmse": float(np.sqrt(np.mean(err**2))),
        "max_abs": float(np.max(np.abs(err))),
        "sse": float(np.sum(err**2)),
        "samples": int(pd_true.size),
    }


def sanity(model: GuidanceModel, reference: GuidanceModel, grids: SanityGrids) -> dict[str, Any]:
    """Physical sanity of ``model`` on dense grids, and its off-sample error vs ``reference``."""
    e, a = np.meshgrid(
        np.radians(grids.elevation_deg), np.radians(grids.azimuth_deg), indexing="ij"
    )
    s_pos = model.signature(e, a)
    s_neg = model.signature(e, -a)
    ang = {"elevation_deg": np.degrees(e), "azimuth_deg": np.degrees(a)}
    s_ref = reference.signature(e, a)
    sig, rng = np.meshgrid(grids.signature, grids.range_km, indexing="ij")
    pd = model.pd(sig, rng)
    pd_ref = reference.pd(sig, rng)
    at = {"signature": sig, "range_km": rng}
    mid = {k: (v[:, 1:] + v[:, :-1]) / 2 for k, v in at.items()}
    mid_s = {k: (v[1:, :] + v[:-1, :]) / 2 for k, v in at.items()}
    log_err = _log10_clamped(s_pos) - np.log10(s_ref)
    return {
        "pd_below_0": _worst(-pd, at),
        "pd_above_1": _worst(pd - 1.0, at),
        "pd_increasing_in_range": _worst(np.diff(pd, axis=1), mid),
        "pd_decreasing_in_signature": _worst(-np.diff(pd, axis=0), mid_s),
        "signature_asymmetry_abs": _worst(np.abs(s_pos - s_neg), ang),
        "signature_nonpositive": _worst(-s_pos, ang),
        "off_sample": {
            "signature_rmse_log10": float(np.sqrt(np.mean(log_err**2))),
            "signature_max_abs_log10": float(np.max(np.abs(log_err))),
            "pd_rmse": float(np.sqrt(np.mean((pd - pd_ref) ** 2))),
            "pd_max_abs": float(np.max(np.abs(pd - pd_ref))),
        },
    }


def build_report(
    names: tuple[str, ...] = GUIDANCE_NAMES, grids: SanityGrids | None = None
) -> dict[str, Any]:
    """Build the report document: ``{"models": {name: {"signature", "pd", "sanity"}}}``."""
    grids = grids or default_grids()
    reference = load_guidance("table")
    models: dict[str, Any] = {}
    for name in names:
        model = load_guidance(name)
        models[name] = {
            "description": model.description,
            "signature": signature_errors(model),
            "pd": pd_errors(model),
            "sanity": sanity(model, reference, grids),
        }
    return {"models": models}


def format_report(report: dict[str, Any]) -> str:
    """Human-readable tables of a report document."""
    lines = [
        "Fit at the table entries (77 signature, 28 PD). log10 errors use s clamped to [1e-6, 1];",
        "SSE is the paper's training measure (sum of squared errors of s, of PD).",
        "",
        f"{'model':<16}{'s params':>9}{'rms log10':>11}{'max log10':>11}{'SSE s':>11}"
        f"{'PD params':>10}{'rms PD':>10}{'max PD':>10}{'SSE PD':>11}",
    ]
    for name, m in report["models"].items():
        s, p = m["signature"], m["pd"]
        lines.append(
            f"{name:<16}{s['params']:>9}{s['rmse_log10']:>11.3g}{s['max_abs_log10']:>11.3g}"
            f"{s['sse']:>11.3g}{p['params']:>10}{p['rmse']:>10.3g}{p['max_abs']:>10.3g}{p['sse']:>11.3g}"
        )
    lines += ["", "Off the samples, against the reference evaluator on dense grids:", ""]
    lines.append(f"{'model':<16}{'rms log10 s':>12}{'max log10 s':>12}{'rms PD':>10}{'max PD':>10}")
    for name, m in report["models"].items():
        o = m["sanity"]["off_sample"]
        lines.append(
            f"{name:<16}{o['signature_rmse_log10']:>12.3g}{o['signature_max_abs_log10']:>12.3g}"
            f"{o['pd_rmse']:>10.3g}{o['pd_max_abs']:>10.3g}"
        )
    lines += ["", "Physical sanity on dense grids (worst violation, where; 'ok' if none):", ""]
    checks = [
        "pd_below_0",
        "pd_above_1",
        "pd_increasing_in_range",
        "pd_decreasing_in_signature",
        "signature_asymmetry_abs",
        "signature_nonpositive",
    ]
    for name, m in report["models"].items():
        parts = []
        for check in checks:
            c = m["sanity"][check]
            if c["violated"]:
                where = ", ".join(f"{k}={v:.3g}" for k, v in c["at"].items())
                parts.append(f"  {check}: {c['worst']:.3g} at {where} ({c['count']} grid points)")
        lines.append(f"{name}: " + ("ok" if not parts else ""))
        lines.extend(parts)
    return "\n".join(lines)
