"""A recorded flight: the arrays both the simulator and the ground station fill, and their files
(here, below both, since issue 14: the flight runner does not import the simulator)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass
class Trajectory:
    """Per-tick records of N vehicles, preallocated for ``capacity`` ticks; ``length`` are filled.

    Mission frame, SI units. ``p``/``v``/``p_d``/``v_d``/``held`` are ``(T, N, 3)``;
    ``fired``/``sent`` ``(T, N)`` bool; ``threshold`` ``(T, N)`` m; ``t_star`` ``(T, N)`` each
    position's closest-point parameter on the centreline (NaN where not recorded), so the metrics
    need not search for it again.
    """

    ids: tuple[int, ...]
    leader_index: int
    capacity: int
    length: int = 0
    t: Array = field(init=False)
    p: Array = field(init=False)
    v: Array = field(init=False)
    p_d: Array = field(init=False)
    v_d: Array = field(init=False)
    held: Array = field(init=False)
    threshold: Array = field(init=False)
    fired: NDArray[np.bool_] = field(init=False)
    sent: NDArray[np.bool_] = field(init=False)
    t_star: Array = field(init=False)

    def __post_init__(self) -> None:
        n, c = len(self.ids), self.capacity
        self.t = np.zeros(c)
        for name in ("p", "v", "p_d", "v_d", "held"):
            setattr(self, name, np.zeros((c, n, 3)))
        self.threshold = np.zeros((c, n))
        self.fired = np.zeros((c, n), dtype=bool)
        self.sent = np.zeros((c, n), dtype=bool)
        self.t_star = np.full((c, n), np.nan)

    def record(
        self,
        t: float,
        p: Array,
        v: Array,
        p_d: Array,
        v_d: Array,
        held: Array,
        threshold: Array,
        fired: NDArray[np.bool_],
        sent: NDArray[np.bool_],
        t_star: Array | None = None,
    ) -> None:
        k = self.length
        self.t[k] = t
        self.p[k] = p
        self.v[k] = v
        self.p_d[k] = p_d
        self.v_d[k] = v_d
        self.held[k] = held
        self.threshold[k] = threshold
        self.fired[k] = fired
        self.sent[k] = sent
        if t_star is not None:
            self.t_star[k] = t_star
        self.length = k + 1

    def view(self) -> Trajectory:
        """A trimmed copy holding only the filled ticks."""
        out = Trajectory(self.ids, self.leader_index, self.length)
        out.length = self.length
        for name in ("t", "p", "v", "p_d", "v_d", "held", "threshold", "fired", "sent", "t_star"):
            setattr(out, name, getattr(self, name)[: self.length].copy())
        return out

    def save(self, folder: Path) -> None:
        """Write ``trajectory.npz`` (numpy) and ``trajectory.csv`` (one row a tick, for pandas)."""
        tr = self.view()
        np.savez_compressed(
            folder / "trajectory.npz",
            ids=np.array(self.ids),
            leader_index=self.leader_index,
            t=tr.t,
            p=tr.p,
            v=tr.v,
            p_d=tr.p_d,
            v_d=tr.v_d,
            held=tr.held,
            threshold=tr.threshold,
            fired=tr.fired,
            sent=tr.sent,
        )
        cols = ["t_s"]
        blocks: list[np.ndarray] = [tr.t[:, None]]
        for i, vid in enumerate(self.ids):
            for name, arr in (("p", tr.p), ("v", tr.v), ("pd", tr.p_d), ("a_held", tr.held)):
                cols += [f"uav{vid}_{name}_{ax}" for ax in "xyz"]
                blocks.append(arr[:, i, :])
            cols += [f"uav{vid}_threshold_m", f"uav{vid}_fired", f"uav{vid}_sent"]
            blocks += [tr.threshold[:, i : i + 1], tr.fired[:, i : i + 1], tr.sent[:, i : i + 1]]
        np.savetxt(
            folder / "trajectory.csv", np.hstack(blocks), delimiter=",", header=",".join(cols), comments="", fmt="%.6g"
        )
