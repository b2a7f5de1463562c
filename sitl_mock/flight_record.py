"""What the mock flew: the model's state once a simulated second, placed by the flight's home.

:class:`FlightRecord` keeps one flight's samples (:class:`FlownSample`, in latitude, longitude
and altitude) and when its mission finished, so the track up to the mission's end can be told
from the final loiter or RTL after it; AUTO mode begins and finishes it, the simulation loop
records into it, telemetry reads the aircraft's position from it.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.geodesy import local_to_geodetic
from planner.scenario import Origin
from sitl_mock.flight import FixedWingModel


@dataclass
class FlownSample:
    """One recorded instant of the flight (sim time from the start command)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float


class FlightRecord:
    """The samples of one flight of ``model``, from :meth:`begin` at its home."""

    def __init__(self, model: FixedWingModel) -> None:
        self.model = model
        #: Where the flight started: its local frame's origin (None before the first flight).
        self.home: Origin | None = None
        #: The flight's samples, one per simulated second.
        self.samples: list[FlownSample] = []
        #: Sim time at which the mission finished (completed or joined its final loiter).
        self.finished_at_s: float | None = None

    def begin(self, home: Origin) -> None:
        """Start a new flight's record at ``home`` (the samples of the last one are dropped)."""
        self.home, self.samples, self.finished_at_s = home, [], None

    def finish(self) -> None:
        """Mark the mission finished now (what follows is its final loiter or RTL)."""
        self.finished_at_s = self.model.sim_time_s

    def geodetic(self) -> tuple[float, float, float] | None:
        """Return where the aircraft is (latitude, longitude in degrees, altitude in m), or None."""
        if self.home is None:
            return None
        position = self.model.position_m / 1000.0
        geo = local_to_geodetic(self.home, position[0], position[1])
        return float(geo.lat_deg), float(geo.lon_deg), float(self.model.alt_m)

    def add_sample(self) -> None:
        """Add the aircraft's state now to the samples."""
        position = self.geodetic()
        assert position is not None
        self.samples.append(FlownSample(self.model.sim_time_s, *position, *self.model.velocity_m_s))

    @property
    def mission_samples(self) -> list[FlownSample]:
        """The samples up to the mission's end (without the final loiter or RTL)."""
        end = self.finished_at_s
        return [s for s in self.samples if end is None or s.t_s <= end + 1e-9]
