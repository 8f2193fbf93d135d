"""`dnbv plan` (one scene, one start: the next view, text or JSON) and `dnbv demo-scene`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from planner.base.errors import InputError
from planner.base.validate import cli_integer
from planner.cli.options import add_labeller_option, int_list, load_scene_argument, parse_weights


def plan_json(frame, decision) -> dict:
    """The `dnbv plan --json` object (1-based view indices, angles in rad, lengths in m)."""
    from planner.cell.robot import TOOL_FRAME, URDF_NAME

    dome, kin, terms = frame.dome, frame.kinematics, decision.terms

    def number(value):
        return None if value is None or not np.isfinite(value) else float(value)

    views = []
    for i in range(dome.n_views):
        reachable = bool(kin.reachable[i])
        views.append(
            {
                "index": i + 1,
                "position": dome.positions_in_world[i].tolist(),
                "direction": dome.directions[i].tolist(),
                "theta": float(dome.theta[i]),
                "occluders": int(decision.occluders[i]),
                "occluded": bool(decision.occluded[i]),
                "reachable": reachable,
                "unreachable_reason": None if reachable else kin.reasons[i],
                "joints": kin.joints[i].tolist() if reachable else None,
                "geodesic_distance": float(frame.geodesic[decision.start, i] * dome.radius),
                "joint_distance": number(kin.joint_distance_from(decision.start)[i]),
                "p_vis": float(terms.p_vis[i]),
                "p_nocc": float(terms.p_nocc[i]),
                "p_dist": float(terms.p_dist[i]),
                "p_jt": float(terms.p_jt[i]),
                "p_total": float(terms.p_total[i]),
            }
        )
    return {
        "scene": frame.scene.name,
        "start": decision.start + 1,
        "next": decision.next + 1,
        "m0": decision.m0,
        "weights": decision.weights.as_dict(),
        "theta_lim": dome.theta_lim,
        "radius": dome.radius,
        "subdivisions": dome.subdivisions,
        "target": dome.target_in_world.tolist(),
        "sigma_jt": float(kin.sigma_jt),
        "all_occluded": bool(decision.all_occluded),
        "unreachable": [int(i) + 1 for i in np.flatnonzero(~kin.reachable)],
        "robot": {
            "urdf": URDF_NAME,
            "tool_frame": TOOL_FRAME,
            "base_pose": frame.scene.mount.transform_base_to_world.tolist(),
            "camera_mount": frame.scene.mount.transform_camera_to_tool.tolist(),
        },
        "views": views,
    }


def plan_text(frame, decision, top: int = 8) -> str:
    dome, kin, terms = frame.dome, frame.kinematics, decision.terms
    lines = [
        f"scene {frame.scene.name}: {dome.n_views} views, {int(kin.reachable.sum())} reachable, "
        f"{int(decision.occluded.sum())} occluded (m0 = {decision.m0})"
    ]
    if decision.all_occluded:
        lines.append("warning: every reachable view is occluded; answering with the best of the bad")
    stay = decision.next == decision.start
    lines.append(
        f"start {decision.start + 1} -> next {decision.next + 1}"
        + (
            " (stay)"
            if stay
            else f" (move {frame.geodesic[decision.start, decision.next] * dome.radius * 100:.1f} cm on the dome)"
        )
    )
    lines.append(
        f"{'view':>4} {'theta':>6} {'m':>4} {'occ':>3} {'P_vis':>6} {'P_nocc':>6} {'P_dist':>6} {'P_jt':>6} "
        f"{'P_total':>7}"
    )
    for i in decision.ranking()[:top]:
        lines.append(
            f"{i + 1:>4} {math.degrees(dome.theta[i]):>5.1f}° {decision.occluders[i]:>4} "
            f"{'yes' if decision.occluded[i] else 'no':>3} {terms.p_vis[i]:6.3f} {terms.p_nocc[i]:6.3f} "
            f"{terms.p_dist[i]:6.3f} {terms.p_jt[i]:6.3f} {terms.p_total[i]:7.4f}"
        )
    unreachable = np.flatnonzero(~kin.reachable)
    if len(unreachable):
        lines.append("unreachable: " + ", ".join(f"{i + 1} ({kin.reasons[i]})" for i in unreachable))
    return "\n".join(lines)


def command_plan(args) -> int:
    from planner.core.decision import next_view
    from planner.core.objective import Weights
    from planner.perception.frame_preparation import prepare_frame

    weights = parse_weights(args.weights) if args.weights else Weights.paper()
    if args.m0 < 1:
        raise InputError(f"--m0: expected an integer ≥ 1, got {args.m0}")
    occlude = int_list(args.occlude, "--occlude") if args.occlude else []
    scene = load_scene_argument(args.scene, args.clean)
    frame = prepare_frame(scene, args.labeller)
    n = frame.dome.n_views
    if not 1 <= args.start <= n:
        raise InputError(f"--start {args.start}: expected a view index in 1..{n}")
    for k in occlude:
        if not 1 <= k <= n:
            raise InputError(f"--occlude {k}: no such view (expected 1..{n})")
    decision = next_view(frame, args.start - 1, weights, args.m0, tuple(k - 1 for k in occlude))
    if args.json:
        print(json.dumps(plan_json(frame, decision)))
    else:
        print(plan_text(frame, decision))
    return 0


def command_demo_scene(args) -> int:
    from planner.base.checked_files import check_output_folder
    from planner.cell.scene_spec import write_scene
    from planner.io.synth.kinect_simulator import demo_scene

    check_output_folder(args.directory)  # before the (slow) simulation
    path = write_scene(demo_scene(), Path(args.directory))
    print(path)
    return 0


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    plan = sub.add_parser("plan", help="next best view for one scene and start view")
    plan.add_argument("scene", help="scene spec (JSON/TOML) or 'demo' for the built-in demo scene")
    plan.add_argument("--start", type=cli_integer, required=True, help="current view, 1-based")
    plan.add_argument("--weights", help="NOCC,VIS,DIST,JT (≥ 0, summing to 1); default: the paper's")
    plan.add_argument("--m0", type=cli_integer, default=3, help="occlusion threshold (voxels), default 3")
    add_labeller_option(plan)
    plan.add_argument("--occlude", help="views to force occluded, e.g. 1,2,5")
    plan.add_argument("--clean", action="store_true", help="drop NaN/inf/zero points and crop clouds to the workcell")
    plan.add_argument("--json", action="store_true", help="print one JSON object")
    plan.set_defaults(run=command_plan)

    demo = sub.add_parser("demo-scene", help="write the built-in demo scene (spec + PLY clouds) to a folder")
    demo.add_argument("directory")
    demo.set_defaults(run=command_demo_scene)
