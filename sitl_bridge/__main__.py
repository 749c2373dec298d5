"""``python -m sitl_bridge``: same as the ``sitl-bridge`` console script."""

from .cli import main

raise SystemExit(main())
