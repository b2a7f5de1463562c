"""The order a leg's starts are solved in, and when the rest are dropped.

:func:`solve_in_start_order` takes a leg's :class:`~planner.leg.multistart.LegStarts` through
its starts in three steps: the previous flight (a re-plan's warm start), the zone-free flight,
then the bows in threads. Results are taken in the order of the starts, and once one reaches the
leg's floor (the lower-bound cost) the rest are dropped, so the chosen plan does not depend on
which thread finished first.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial

from planner.leg.candidates import Candidate
from planner.leg.multistart import LegStarts

#: Called after each start of a leg with (starts done, starts of the leg).
StartsDone = Callable[[int, int], None]


class _StartLog:
    """The candidates solved so far, with the progress callback and the floor check."""

    def __init__(self, starts: LegStarts, total: int, starts_done: StartsDone | None) -> None:
        self.starts, self.total, self.starts_done = starts, total, starts_done
        self.candidates: list[Candidate] = []

    def done(self, candidate: Candidate) -> bool:
        """Record ``candidate``; whether it reached the floor (nothing can beat it)."""
        self.candidates.append(candidate)
        if self.starts_done:
            self.starts_done(len(self.candidates), self.total)
        return candidate.solution.success and self.starts.references.reaches_floor(
            candidate.flight.cost
        )


def solve_in_start_order(starts: LegStarts, starts_done: StartsDone | None) -> list[Candidate]:
    """Solve the leg from every start (in threads), in start order, until one reaches the floor.

    A previous flight (a re-plan's warm start) is solved first and, where it converges,
    alone (with ``previous_alone`` False: queued first beside the bows, and no zone-free
    start, the previous flight being the better guess). The zone-free start, where there is
    one and no previous flight, is solved next and alone: it usually reaches the floor, and a
    bow solved beside it would hold the leg until it ended. The bows are then queued at once, so
    a slow start does not hold a whole batch back.

    Parameters
    ----------
    starts
        The leg with one set of modelled radars, its bows and its previous flight.
    starts_done
        Called after each start with (starts done, starts of the leg), or None.

    Returns
    -------
    list of Candidate
        Every start solved, in start order (those dropped after a floor are not in it).
    """
    log = _StartLog(starts, len(starts.offsets) + (starts.previous is not None), starts_done)
    jobs: list[Callable[[], Candidate]] = []
    if starts.previous is not None and starts.previous_alone:
        warm = _from_previous(starts)
        if log.done(warm) or warm.solution.success:
            return log.candidates
    elif starts.previous is not None:
        jobs.append(partial(_from_previous, starts))  # beside the bows: they run in any case
    if starts.previous is None and starts.zone_free is not None:
        log.total += 1
        zone_free = starts.strategy.solve_path(starts.zone_free)
        if log.done(starts.candidate(0.0, zone_free, "zone_free")):
            return log.candidates
    jobs += [partial(_bowed, starts, offset) for offset in starts.offsets]
    _solve_in_threads(jobs, starts.scenario.solver.parallel_starts, log)
    return log.candidates


def _from_previous(starts: LegStarts) -> Candidate:
    """Solve the start from the previous flight (a re-plan's warm start)."""
    assert starts.previous is not None
    return starts.candidate(0.0, starts.strategy.solve_path(starts.previous), "previous")


def _bowed(starts: LegStarts, offset_km: float) -> Candidate:
    """Solve the start bowed ``offset_km`` to the side (0: the straight line)."""
    return starts.candidate(offset_km, starts.strategy.solve(offset_km))


def _solve_in_threads(
    jobs: list[Callable[[], Candidate]], parallel_starts: int, log: _StartLog
) -> None:
    """Run ``jobs`` ``parallel_starts`` at a time, taking results in order until a floor."""
    width = max(1, min(parallel_starts, len(jobs)))
    with ThreadPoolExecutor(width) as pool:
        futures = [pool.submit(job) for job in jobs]
        try:
            for future in futures:
                if log.done(future.result()):
                    break  # nothing can beat this one
        finally:
            for future in futures:
                future.cancel()  # those not started yet
