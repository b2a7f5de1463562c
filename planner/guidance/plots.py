"""Figures of the guidance models, after the paper's Figs. 5-6, plus slices through the jumps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on a server
import matplotlib.pyplot as plt
import numpy as np

from planner.guidance import GUIDANCE_NAMES, load_guidance
from planner.guidance.base import SIGNATURE_MAX, SIGNATURE_MIN
from planner.rendering import rendered
from planner.tables import load_detection_table, load_signature_table


def _log10s(values: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.log10(np.clip(values, SIGNATURE_MIN, SIGNATURE_MAX))
    return out


@rendered
def plot_surfaces(name: str, path: Path) -> Path:
    """Plot s(azimuth, elevation) and PD(log10 s, range) surfaces with the table entries marked."""
    model = load_guidance(name)
    fig = plt.figure(figsize=(13, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    azim, elev = np.meshgrid(np.arange(-180.0, 180.1, 1.0), np.arange(-90.0, 90.1, 3.0))
    z = _log10s(model.signature(np.radians(elev), np.radians(azim)))
    ax.plot_surface(azim, elev, z, cmap="viridis", linewidth=0, antialiased=True, alpha=0.85)
    e_deg, a_deg, s = load_signature_table().samples()
    ax.scatter(a_deg, e_deg, np.log10(s), color="red", s=12, depthshade=False, label="Table 1")
    ax.set(xlabel="azimuth (deg)", ylabel="elevation (deg)", zlabel="log10 s (clamped)")
    ax.set_title(f"{name}: signature ({model.signature_params} params)")
    ax.legend(loc="upper left")

    ax = fig.add_subplot(1, 2, 2, projection="3d")
    # Range on a log axis: by the radar equation the PD contours are then straight lines.
    log_s, log_r = np.meshgrid(
        np.linspace(-6.0, 0.0, 61), np.linspace(np.log10(5.0), np.log10(500.0), 241)
    )
    z = model.pd(10.0**log_s, 10.0**log_r)
    ax.plot_surface(log_s, log_r, z, cmap="magma", linewidth=0, antialiased=True, alpha=0.85)
    ps, pr, pp = load_detection_table().samples()
    ax.scatter(
        np.log10(ps), np.log10(pr), pp, color="cyan", s=14, depthshade=False, label="Table 2"
    )
    ax.view_init(elev=40, azim=-80)
    ax.set(xlabel="log10 s", ylabel="log10 slant range (km)", zlabel="PD")
    ax.set_title(f"{name}: probability of detection ({model.pd_params} params)")
    ax.legend(loc="upper left")
    fig.suptitle(model.description)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@rendered
def plot_signature_jumps(path: Path, names: tuple[str, ...] = GUIDANCE_NAMES) -> Path:
    """log10 s against azimuth through the 30/31 and 159/160 deg jumps, at three elevations."""
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), sharey="row")
    table = load_signature_table()
    for row, elev_deg in enumerate((0.0, -20.0, -45.0)):
        for col, (lo, hi) in enumerate(((20.0, 41.0), (149.0, 170.0))):
            ax = axes[row, col]
            azim = np.linspace(lo, hi, 800)
            for name in names:
                s = load_guidance(name).signature(np.radians(elev_deg), np.radians(azim))
                style = {"color": "black", "lw": 2.5} if name == "table" else {"lw": 1.2}
                ax.plot(azim, _log10s(s), label=name, **style)
            i = int(np.flatnonzero(table.elevation_deg == elev_deg)[0])
            cols = (table.abs_azimuth_deg >= lo) & (table.abs_azimuth_deg <= hi)
            ax.plot(
                table.abs_azimuth_deg[cols],
                np.log10(table.signature[i, cols]),
                "ro",
                ms=7,
                label="Table 1",
            )
            ax.set_title(f"elevation {elev_deg:+.0f} deg, azimuth {lo:.0f}-{hi:.0f} deg")
            ax.set_xlabel("azimuth (deg)")
            ax.set_ylabel("log10 s (clamped)")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, ncol=2)
    fig.suptitle(
        "Signature through the nose-on/beam (30/31 deg) and beam/tail-on (159/160 deg) jumps"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@rendered
def plot_pd_curves(path: Path, names: tuple[str, ...] = GUIDANCE_NAMES) -> Path:
    """PD against slant range for every Table 2 row, one panel per model."""
    table = load_detection_table()
    cols = 3
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(15, 4.5 * rows), squeeze=False)
    rng = np.linspace(0.0, 500.0, 1001)
    colours = plt.cm.viridis(np.linspace(0, 0.9, table.signature.size))
    for ax, name in zip(axes.ravel(), names, strict=False):
        model = load_guidance(name)
        for colour, sig, ranges in zip(colours, table.signature, table.range_km, strict=True):
            ax.plot(
                rng,
                model.pd(np.full_like(rng, sig), rng),
                color=colour,
                lw=1.3,
                label=f"s={sig:.0e}",
            )
            ax.plot(ranges, table.pd, "o", color=colour, ms=5)
        ax.axhline(0.0, color="grey", lw=0.6)
        ax.axhline(1.0, color="grey", lw=0.6)
        ax.set(xscale="log", xlim=(5, 500), xlabel="slant range (km)", ylabel="PD", title=name)
        ax.grid(alpha=0.3, which="both")
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("PD(range) per Table 2 row: curves are the models, dots the table entries")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_guidance_plots(directory: Path, names: tuple[str, ...] = GUIDANCE_NAMES) -> list[Path]:
    """Write every guidance figure into ``directory`` (created if missing)."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [plot_surfaces(name, directory / f"surfaces_{name}.png") for name in names]
    paths.append(plot_signature_jumps(directory / "signature_jumps.png", names))
    paths.append(plot_pd_curves(directory / "pd_curves.png", names))
    return paths
