"""Write the example mesh tunnel that missions/pipe.yaml flies (issue 15, part 4).

An 80 m pipe of 12 m radius, bent 8 m sideways like the article's tunnel, with three inward
bumps (2-3 m high) on its wall: a stand-in for a scanned culvert. Binary STL, mission frame
(x along the tunnel, y left, z up, metres), 30,720 triangles (1.5 MB, so generated, not committed).

    python3 tools/make_mesh_tunnel.py [--out missions/scans/pipe.stl]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from swarmgcs.world.mesh_shapes import bent_pipe

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "missions" / "scans" / "pipe.stl")
    args = ap.parse_args()
    mesh = bent_pipe(
        start_m=(10.0, 0.0, 20.0),
        length_m=80.0,
        bend_m=8.0,
        radius_m=12.0,
        bumps=((22.0, 0.5, 2.5), (45.0, 3.5, 3.0), (63.0, 2.0, 2.0)),
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(args.out)
    print(f"{args.out}: {len(mesh.faces)} triangles, watertight but for its two portals")


if __name__ == "__main__":
    main()
