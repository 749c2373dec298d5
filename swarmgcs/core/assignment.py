"""Who flies which slot (issue 12 part 4): the Hungarian assignment for a form-up without crossings.

The mission lists a set of slots; the vehicles start from their staging points. Assigning them
by minimum summed *squared* distance (Hungarian method, ``scipy.optimize.linear_sum_assignment``)
makes straight, simultaneous staging-to-slot paths keep apart: swapping the slots of two vehicles
whose paths come close would lower the sum (Turpin, Michael & Kumar, *CAPT: Concurrent assignment
and planning of trajectories for multiple robots*, IJRR 2014). Pure functions, no I/O.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def assign_slots(start_m: Array, slot_points_m: Array, leader: int) -> NDArray[np.int64]:
    """The slot each vehicle flies: ``order[i]`` is the index (into ``slot_points_m``) of vehicle
    ``i``'s slot; the leader keeps its own (``order[leader] == leader``).

    ``start_m`` ``(N, 3)`` where each vehicle is (its staging point), ``slot_points_m`` ``(N, 3)``
    where each slot is at form-up (m). The followers are matched to the other slots by minimum
    summed squared distance; among equally good assignments (to a part in 10⁹) each vehicle keeps
    its listed slot where it can (the cross of the article is symmetric: up and down cost the same
    from a line abreast at the leader's height).
    """
    from scipy.optimize import linear_sum_assignment

    n = len(start_m)
    others = np.array([i for i in range(n) if i != leader], dtype=np.int64)
    order = np.arange(n, dtype=np.int64)
    if len(others) == 0:
        return order
    diff = start_m[others][:, None, :] - slot_points_m[others][None, :, :]
    cost = np.einsum("ijk,ijk->ij", diff, diff)
    cost += 1e-9 * max(float(cost.max()), 1.0) * (1.0 - np.eye(len(others)))  # ties: as listed
    rows, cols = linear_sum_assignment(cost)
    order[others[rows]] = others[cols]
    return order


def closest_approach(start_m: Array, end_m: Array) -> Array:
    """Closest approach of every pair on straight paths flown at once: ``(N, N)`` m (inf on the
    diagonal). Vehicle ``i`` is at ``a_i + τ(b_i − a_i)``, ``τ ∈ [0, 1]``, for starts ``a``
    ``(N, 3)`` and ends ``b`` ``(N, 3)``; the minimum of ``‖Δa + τ·Δd‖`` over τ, in closed form."""
    da = start_m[:, None, :] - start_m[None, :, :]
    dd = (end_m - start_m)[:, None, :] - (end_m - start_m)[None, :, :]
    dd2 = np.einsum("ijk,ijk->ij", dd, dd)
    tau = np.clip(-np.einsum("ijk,ijk->ij", da, dd) / np.where(dd2 > 0.0, dd2, 1.0), 0.0, 1.0)
    gap = da + tau[..., None] * dd
    out = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap))
    np.fill_diagonal(out, np.inf)
    return out


def segments_cross(start_m: Array, end_m: Array, tolerance_m: float) -> bool:
    """Whether any two straight paths ``start → end`` ``(N, 3)`` pass within ``tolerance_m`` of one
    another *anywhere* (not necessarily at the same time): their segments' closest distance."""
    n = len(start_m)
    for i in range(n):
        for j in range(i + 1, n):
            if _segment_distance(start_m[i], end_m[i], start_m[j], end_m[j]) < tolerance_m:
                return True
    return False


def _segment_distance(p0: Array, p1: Array, q0: Array, q1: Array) -> float:
    """Closest distance between segments ``p0p1`` and ``q0q1`` (sampled finely: a test helper's
    accuracy, 1/400 of the longer segment)."""
    s = np.linspace(0.0, 1.0, 401)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    diff = a[:, None, :] - b[None, :, :]
    return float(np.sqrt(np.einsum("ijk,ijk->ij", diff, diff).min()))
