"""How fast this machine runs right now: a planning probe and the CPU time others took.

This 2-core machine is a virtual one, and its speed drifts by 2-3x within an hour: on
2026-12-21 fig9 planned in 4.0-5.6 s (medians of 5) while 12-29 % of the machine's CPU time went
to the hypervisor's other guests ("steal"). A bench prints :class:`MachineWatch`'s line at its
end, so a figure from a contended hour is marked as one.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field

import psutil

from planner.mission import plan_mission
from planner.scenario import load_scenario


def machine_probe_s() -> float:
    """Return fig7's plan time (median of 5, warm): how fast this machine plans right now.

    0.07-0.09 s on 2026-12-21's quieter hours; printed at a bench's start and end so that runs on
    different days can be compared.
    """
    fig7 = load_scenario("fig7")
    plan_mission(fig7)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        plan_mission(fig7)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _cpu_s() -> tuple[float, float, float]:
    """Return the machine's CPU seconds since boot: all, idle (with I/O wait), stolen."""
    times = psutil.cpu_times()
    # Linux counts a guest's time inside user and nice as well; other systems have no steal.
    guest = float(getattr(times, "guest", 0.0)) + float(getattr(times, "guest_nice", 0.0))
    idle = times.idle + float(getattr(times, "iowait", 0.0))
    return sum(times) - guest, idle, float(getattr(times, "steal", 0.0))


@dataclass
class MachineWatch:
    """The CPU time of the whole machine from its creation: how much of it went to others.

    Steal is CPU time the hypervisor ran other guests while this one had work; it slows a
    bench as much as a second program on the same cores would, and nothing inside the
    machine sees it but this counter.
    """

    _start: tuple[float, float, float] = field(default_factory=_cpu_s)

    def shares(self) -> tuple[float, float]:
        """Return the shares (0-1) of the CPU time since the watch began: busy here, stolen."""
        total, idle, steal = (now - then for now, then in zip(_cpu_s(), self._start, strict=True))
        if total <= 0:
            return 0.0, 0.0
        return (total - idle - steal) / total, steal / total

    def line(self) -> str:
        """Return the bench's machine line: CPU time used and stolen since the watch began."""
        busy, steal = self.shares()
        return (
            f"machine: {100 * busy:.0f} % of its CPU time busy, {100 * steal:.0f} "
            f"% stolen by the hypervisor's other guests (over 10 % marks a contended hour: its "
            f"times are slower than the machine's own)"
        )
