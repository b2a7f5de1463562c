"""Guidance models: signature s(elevation, azimuth) and probability of detection PD(s, range).

Use :func:`load_guidance` to get a model by name; every model offers the same numpy and CasADi
interface (:class:`planner.guidance.base.GuidanceModel`).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the model classes (and CasADi) load with the first model, not with the names
    from planner.guidance.base import GuidanceModel

GUIDANCE_NAMES: tuple[str, ...] = (
    "table",
    "ann",
    "bspline",
    "ann_log",
    "ann_physics",
    "bspline_literal",
)


def _factories() -> dict[str, Callable[[], GuidanceModel]]:
    from planner.guidance.ann import LogAnnGuidance, PaperAnnGuidance, PhysicsAnnGuidance
    from planner.guidance.bspline import BSplineGuidance, LiteralBSplineGuidance
    from planner.guidance.table import TableGuidance

    return {
        "table": TableGuidance,
        "ann": PaperAnnGuidance,
        "bspline": BSplineGuidance,
        "ann_log": LogAnnGuidance,
        "ann_physics": PhysicsAnnGuidance,
        "bspline_literal": LiteralBSplineGuidance,
    }


@cache
def load_guidance(name: str) -> GuidanceModel:
    """Return the guidance model called ``name`` (cached; models are immutable).

    Parameters
    ----------
    name
        One of :data:`GUIDANCE_NAMES`.

    Raises
    ------
    ValueError
        If ``name`` is not a known model; the message lists the known ones.
    """
    factories = _factories()
    if name not in factories:
        raise ValueError(
            f"guidance: unknown model {name!r}; expected one of {list(GUIDANCE_NAMES)}"
        )
    return factories[name]()


__all__ = ["GUIDANCE_NAMES", "load_guidance"]
