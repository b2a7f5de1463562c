"""The paper's guidance data: Table 1 (signature) and Table 2 (detection ranges), as printed.

The CSV files in ``planner/data`` hold the tables exactly as the paper prints them; this module
loads them into immutable arrays and expands them into the sample sets that approximators are fitted
to and scored on.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from planner.arrays import FloatArray


def _read_csv(name: str) -> tuple[list[str], list[list[str]]]:
    """Read a packaged CSV data file, skipping ``#`` comment lines."""
    text = resources.files("planner").joinpath("data", name).read_text(encoding="utf-8")
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    return rows[0], rows[1:]


def _frozen(values: FloatArray) -> FloatArray:
    values = np.array(values, dtype=np.float64)
    values.setflags(write=False)
    return values


@dataclass(frozen=True)
class SignatureTable:
    """Table 1: signature ``s`` on a grid of elevation and |azimuth|.

    Attributes
    ----------
    elevation_deg
        Row grid, ascending (-90 ... +90 deg).
    abs_azimuth_deg
        Column grid, ascending (0 ... 180 deg); each column holds for both signs of azimuth.
    signature
        ``signature[i, j]`` is s at ``elevation_deg[i]`` and ``abs_azimuth_deg[j]`` (unitless).
    """

    elevation_deg: FloatArray
    abs_azimuth_deg: FloatArray
    signature: FloatArray

    def samples(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """All table entries with both signs of azimuth, as flat arrays.

        Returns
        -------
        elevation_deg, azimuth_deg, signature
            One entry per (row, signed column); azimuth 0 appears once, and both -180 and +180
            appear (they are the same direction, but both are columns of the printed table).
        """
        signed = np.concatenate([-self.abs_azimuth_deg[:0:-1], self.abs_azimuth_deg])
        values = np.concatenate([self.signature[:, :0:-1], self.signature], axis=1)
        elev, azim = np.meshgrid(self.elevation_deg, signed, indexing="ij")
        return elev.ravel(), azim.ravel(), values.ravel()


@dataclass(frozen=True)
class DetectionTable:
    """Table 2: slant range at which PD takes each column's value, for each signature row.

    Attributes
    ----------
    signature
        Row grid, ascending (1e-6 ... 1).
    pd
        Column grid, descending as printed (0.99, 0.50, 0.10, 0.01).
    range_km
        ``range_km[i, j]`` is the slant range (km) at which PD = ``pd[j]`` for ``signature[i]``;
        increasing along each row.
    """

    signature: FloatArray
    pd: FloatArray
    range_km: FloatArray

    def samples(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """All table entries as flat arrays ``(signature, range_km, pd)``."""
        sig = np.repeat(self.signature, self.pd.size)
        pd = np.tile(self.pd, self.signature.size)
        return sig, self.range_km.ravel(), pd


@lru_cache(maxsize=1)
def load_signature_table() -> SignatureTable:
    """Load Table 1 from the package data.

    Returns
    -------
    SignatureTable
        Rows sorted by ascending elevation.
    """
    header, rows = _read_csv("signature_table.csv")
    azimuth = np.array([float(h) for h in header[1:]])
    elevation = np.array([float(r[0]) for r in rows])
    values = np.array([[float(v) for v in r[1:]] for r in rows])
    order = np.argsort(elevation)
    return SignatureTable(_frozen(elevation[order]), _frozen(azimuth), _frozen(values[order]))


@lru_cache(maxsize=1)
def load_detection_table() -> DetectionTable:
    """Load Table 2 from the package data.

    Returns
    -------
    DetectionTable
        Rows sorted by ascending signature; columns in the printed order.
    """
    header, rows = _read_csv("detection_table.csv")
    pd = np.array([float(h) for h in header[1:]])
    signature = np.array([float(r[0]) for r in rows])
    ranges = np.array([[float(v) for v in r[1:]] for r in rows])
    order = np.argsort(signature)
    return DetectionTable(_frozen(signature[order]), _frozen(pd), _frozen(ranges[order]))
