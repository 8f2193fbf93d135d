"""`dnbv serve`: registered with the `dnbv` command through the ``dnbv.commands`` entry point, so
that planner/ never imports dnbv_viz/ (the planner's CLI only loads whatever plugins are installed)."""

from __future__ import annotations

from pathlib import Path

from planner.base.errors import InputError


def command_serve(args) -> int:
    """The Viser app (dnbv_viz); prints its URL, runs until Ctrl-C."""
    if args.dataset is not None and not Path(args.dataset).is_dir():
        raise InputError(f"--dataset {args.dataset}: folder not found")
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port {args.port}: expected 0..65535 (0: any free port)")
    extra, first = {}, None
    if args.live and args.bag:
        raise InputError("--live and --bag: one source at a time")
    if args.live:
        from dnbv_viz.live import start_live, yield_to_node

        extra, first, stop = start_live(args)
        yield_to_node()  # the app's threads (started below) yield the CPU to the node
        try:
            from dnbv_viz.app import serve

            return serve(
                Path(args.dataset) if args.dataset else None, host=args.host, port=args.port, extra=extra, first=first
            )
        finally:
            stop()
    if args.bag:  # a recording, replayed through the live planner: one more sequence in the Scene folder
        from planner.cli.options import open_bag_argument

        sequence = open_bag_argument(args)
        extra, first = {sequence.name: ("sequence", lambda progress=None: sequence)}, sequence.name
    from dnbv_viz.app import serve

    for option in ("mocap_benchmark_dir", "mocap"):
        value = getattr(args, option)
        if value is not None and not Path(value).is_dir():
            raise InputError(f"--{option.replace('_', '-')} {value}: folder not found")
    return serve(
        Path(args.dataset) if args.dataset else None,
        host=args.host,
        port=args.port,
        extra=extra,
        first=first,
        mocap_benchmark=Path(args.mocap_benchmark_dir) if args.mocap_benchmark_dir else None,
        mocap_dir=Path(args.mocap) if args.mocap else None,
    )


def register(subcommands) -> None:
    """Add `serve` to the `dnbv` argument parser's subcommands."""
    serve = subcommands.add_parser(
        "serve", help="the web app (Viser): scene, dome, UR10, live weights, labelling, export"
    )
    serve.add_argument("--dataset", help="dataset folder (default: the repository's datasets/)")
    serve.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)"
    )
    serve.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    from planner.cli.options import add_bag_options

    serve.add_argument("--bag", help="a ROS 1 / ROS 2 bag of the cell's sensors, played through the live planner")
    add_bag_options(serve, world_required=False)
    serve.add_argument(
        "--live",
        choices=("ros1", "ros2"),
        help="a live cell: starts `dnbv live` (its own process) and shows its sensors and decisions",
    )
    serve.add_argument("--policy", default="predictive", help="--live: the node's policy (default predictive)")
    serve.add_argument("--start", type=int, default=11, help="--live: the 1-based view the arm is at (default 11)")
    serve.add_argument("--dry-run", action="store_true", help="--live: the node publishes no trajectory")
    serve.add_argument("--no-node", action="store_true", help="--live: watch a `dnbv live` already running")
    serve.add_argument(
        "--mocap-benchmark-dir",
        metavar="DIR",
        help="the recorded people's benchmark: its built sequences (DIR/generated) in the Scene folder as "
        "mocap-<name> (default <dataset>/benchmark-mocap)",
    )
    serve.add_argument("--mocap", metavar="DIR", help="their motion-capture recordings (default ../shared/mocap)")
    serve.set_defaults(run=command_serve)
