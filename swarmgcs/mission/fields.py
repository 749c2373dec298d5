"""Schema field constraints: what :mod:`swarmgcs.mission.loader` enforces, declared without it.

The schema's dataclasses carry their ranges in field metadata; this module builds those fields
and imports nothing else, so the control core can import the config dataclasses without the
YAML loader (issue 14).
"""

from __future__ import annotations

import dataclasses
from typing import Any


def param(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A dataclass field with a default and range bounds the loader enforces.

    Raises:
        TypeError: a mutable default (a list or dict).
    """
    meta = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    if isinstance(default, (list, dict)):
        raise TypeError("mutable default")
    return dataclasses.field(default=default, metadata=meta)
