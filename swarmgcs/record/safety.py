"""What the safety filter did in a flight (issue 12 part 5), counted tick by tick.

The simulator and the ground station count the same way, so ``safety`` in ``sim``, ``bench``
and ``fly`` metrics means one thing: ticks and vehicles where the filter changed a command,
and setpoints sent because what a vehicle held had stopped being safe.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class SafetyCount:
    """What the safety filter did in a flight (issue 12 part 5): ticks and vehicles it acted on."""

    def __init__(self, n: int) -> None:
        self.ticks = 0  #: ticks where it changed some vehicle's command
        self.vehicle_ticks = 0  #: vehicle-ticks where it changed the command
        self.forced = 0  #: setpoints sent because what was held had stopped being safe
        self.vehicles = np.zeros(n, dtype=bool)  #: vehicles it ever acted on

    def record(self, acted: NDArray[np.bool_], unsafe_held: NDArray[np.bool_]) -> None:
        k = int(np.count_nonzero(acted))
        if k:
            self.ticks += 1
            self.vehicle_ticks += k
            self.vehicles |= acted
        self.forced += int(np.count_nonzero(unsafe_held))

    def metrics(self) -> dict[str, int]:
        return {
            "acted_ticks": self.ticks,
            "acted_vehicle_ticks": self.vehicle_ticks,
            "vehicles_acted_on": int(self.vehicles.sum()),
            "forced_sends": self.forced,
        }
