"""Formation consensus, the ``F_consensus`` input of the between-trigger law (article §2.3.8).

The article prints ``Σ_j a_ij·w1·(p_j − p_i + w2·(v_j − v_i))``; plain position consensus pulls
the vehicles into one point and fights the formation. The spec's Choice, used here, is consensus
on formation offsets::

    F_i = Σ_j a_ij·[w1·((p_j − p_i) − δ_ij^d) + w2·(v_j − v_i)],   δ_ij^d = o_j − o_i

with ``o_i`` vehicle i's desired offset from a common reference (e.g. ``p_i^d − p_l``), so
``(p_j − p_i) − δ_ij^d = (p_j − o_j) − (p_i − o_i)``. ``a_ij`` is the weight of what i hears
from j (row i, column j; zero diagonal). Arrays are ``(..., N, 3)`` (m, m/s) and ``(..., N, N)``;
the result is ``(..., N, 3)`` in m (w1 part) plus m/s (w2 part) weighted, which ``k_c`` turns
into m/s² in :func:`swarmgcs.core.laws.between_trigger_law`. Pure: no state, no clock.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def formation_consensus(
    p_m: ArrayLike,
    v_mps: ArrayLike,
    offsets_m: ArrayLike,
    adjacency: ArrayLike,
    w1: float,
    w2: float,
) -> Array:
    """``F_consensus`` (§2.3.8, spec's Choice) from the true (or locally known) states.

    ``p_m``, ``v_mps``, ``offsets_m``: ``(..., N, 3)``; ``adjacency``: ``(..., N, N)`` weights
    ``a_ij`` (bool or float; the diagonal is ignored). Returns ``(..., N, 3)``.
    """
    p = np.asarray(p_m, float)
    v = np.asarray(v_mps, float)
    a = np.asarray(adjacency, float).copy()
    n = p.shape[-2]
    a[..., np.arange(n), np.arange(n)] = 0.0
    q = p - np.asarray(offsets_m, float)  # formation-corrected positions: q_j − q_i = (p_j − p_i) − δ_ij
    deg = a.sum(axis=-1)[..., None]
    return w1 * (a @ q - deg * q) + w2 * (a @ v - deg * v)


def formation_consensus_received(
    p_m: ArrayLike,
    v_mps: ArrayLike,
    offsets_m: ArrayLike,
    received_p_m: ArrayLike,
    received_v_mps: ArrayLike,
    valid: ArrayLike,
    adjacency: ArrayLike,
    w1: float,
    w2: float,
) -> Array:
    """``F_consensus`` (§2.3.8) with the neighbour states *as last received* over the bus.

    ``p_m``, ``v_mps``: each vehicle's own state ``(..., N, 3)``; ``offsets_m``: desired offsets
    ``(..., N, 3)`` of all vehicles (known to every vehicle from the mission and the leader's
    state); ``received_p_m``/``received_v_mps``: ``(..., N, N, 3)``, row i holding what vehicle i
    last received from each j; ``valid``: ``(..., N, N)`` bool, false where i holds nothing fresh
    from j (never heard, stale, itself); ``adjacency``: ``(..., N, N)`` ``a_ij``. A term is used only
    where ``a_ij·valid_ij ≠ 0``; invalid entries may hold anything, NaN included. One agent
    alone uses :func:`agent_consensus`. Returns ``(..., N, 3)``.
    """
    p = np.asarray(p_m, float)
    v = np.asarray(v_mps, float)
    o = np.asarray(offsets_m, float)
    rp = np.asarray(received_p_m, float)
    rv = np.asarray(received_v_mps, float)
    w = np.asarray(adjacency, float) * np.asarray(valid, bool)
    n = p.shape[-2]
    if w.shape[-1] == w.shape[-2] == n:
        w = w.copy()
        w[..., np.arange(n), np.arange(n)] = 0.0
    # Entries that are not valid may hold anything (NaN included): zero them before weighting.
    mask = w[..., None] != 0.0
    dq = np.where(mask, (rp - o[..., None, :, :]) - (p - o)[..., :, None, :], 0.0)
    dv = np.where(mask, rv - v[..., :, None, :], 0.0)
    return np.einsum("...ij,...ijk->...ik", w, w1 * dq + w2 * dv)


def agent_consensus(
    own_index: int,
    p_m: ArrayLike,
    v_mps: ArrayLike,
    offsets_m: ArrayLike,
    received_p_m: ArrayLike,
    received_v_mps: ArrayLike,
    valid: ArrayLike,
    adjacency_row: ArrayLike,
    w1: float,
    w2: float,
) -> Array:
    """``F_consensus`` ``(3,)`` for one vehicle (distributed mode), from its own bus table.

    ``p_m``, ``v_mps``: this vehicle's own state ``(3,)``; ``offsets_m``: ``(N, 3)`` all offsets;
    ``received_*``: ``(N, 3)`` the table in mission order; ``valid``, ``adjacency_row``: ``(N,)``
    (row ``own_index`` of the topology). The own entry is ignored.
    """
    o = np.asarray(offsets_m, float)
    w = np.asarray(adjacency_row, float) * np.asarray(valid, bool)
    w = w.copy()
    w[own_index] = 0.0
    mask = w[:, None] != 0.0
    p = np.asarray(p_m, float)
    v = np.asarray(v_mps, float)
    dq = np.where(mask, (np.asarray(received_p_m, float) - o) - (p - o[own_index]), 0.0)
    dv = np.where(mask, np.asarray(received_v_mps, float) - v, 0.0)
    return w @ (w1 * dq + w2 * dv)
