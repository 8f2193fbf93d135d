"""Plan one scene: the next best view from a start view (paper eq. 15).

    python examples/plan_a_scene.py                 # the built-in demo scene, from view 20
    python examples/plan_a_scene.py scene.json 7    # your own spec (dnbv-scene/1), from view 7

Views are 1-based where a person reads them, 0-based inside the arrays.
"""

from __future__ import annotations

import sys

from planner import Weights, load_scene, next_view, prepare_frame
from planner.io.synth.kinect_simulator import demo_scene


def main(argv: list[str]) -> int:
    scene = load_scene(argv[0]) if argv else demo_scene()
    start = int(argv[1]) if len(argv) > 1 else 20
    frame = prepare_frame(scene)  # voxel map, occluders projected onto the dome, the UR10's IK per view
    decision = next_view(frame, start - 1, Weights.paper(), m0=3)
    occluded = [v + 1 for v in range(frame.dome.n_views) if decision.occluded[v]]
    print(f"{scene.name}: {frame.dome.n_views} views, occluded {occluded}")
    print(f"from view {start}: next view {decision.next + 1} (P_total {decision.terms.p_total[decision.next]:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
