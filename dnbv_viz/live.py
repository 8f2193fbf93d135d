"""`dnbv serve --live ros1|ros2`: the app on a live cell. The node (`dnbv live`) runs in its own
process — the app never blocks it — and the app watches the cell beside it
(`planner.io.ros.live_view.LiveView`, fed by the transport's ``watch``, ROS 1's
`planner.io.ros.ros1_transport` or ROS 2's `planner.io.ros.ros2_transport`, in a thread of its
own): the sensors' clouds, the arm at /joint_states, the node's decisions. The live cell is one
more sequence in the Scene folder; playing it shows its newest frame (≥ 10 frames per second: a
drawn frame is counted and thinned in the app, 20-40 ms), the view the node holds there, and its
decisions as the timeline."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

from planner.base.errors import InputError

LIVE_NAME = "live"
WAIT_S = 120.0  # how long opening the live cell waits for its cell and a first frame
APP_NICE = 10  # the app's drawing yields the CPU to the node (`yield_to_node`)


def yield_to_node() -> None:
    """Lower the CPU priority of the calling thread, and of every thread it starts after, by
    `APP_NICE` (Linux's nice is per thread; new threads inherit it): `dnbv serve --live` calls it
    once the node's process and the watcher have started, so the app's drawing (its server and
    workers, started after) never takes a core the node needs. Where the OS refuses, nothing."""
    try:
        os.nice(APP_NICE)
    except (OSError, AttributeError):
        pass


def node_argv(args) -> list[str]:
    """`dnbv live`'s arguments from `dnbv serve --live`'s (the same option names)."""
    argv = ["live", f"--{args.live}", "--policy", args.policy, "--start", str(args.start)]
    for option in ("world_frame", "topics", "rate", "tolerance", "calibration", "base_frame", "cell", "joints_topic"):
        value = getattr(args, option, None)
        if value is not None:
            argv += ["--" + option.replace("_", "-"), str(value)]
    return argv + (["--dry-run"] if args.dry_run else [])


def start_live(args):
    """(catalogue entries, the entry to open, stop()): the node started (unless ``--no-node``),
    the watcher running. InputError (one line) for bad options, before anything starts."""
    from planner.cli import live_command
    from planner.cli.main import build_parser
    from planner.io.ros.live_view import LiveView

    if not args.world_frame:
        raise InputError("--live: --world-frame is required")
    argv = node_argv(args)
    settings = live_command.node_settings(build_parser().parse_args(argv))
    transport = live_command.transport_module(args.live == "ros1")  # a one-line error naming what is missing
    view = LiveView(settings, LIVE_NAME)
    node = None if args.no_node else subprocess.Popen([sys.executable, "-m", "planner.cli", *argv])
    stop = threading.Event()
    thread = threading.Thread(target=transport.watch, args=(view, stop), daemon=True, name="live-watch")
    thread.start()

    def finish() -> None:
        stop.set()
        thread.join(5)
        if node is not None and node.poll() is None:
            node.send_signal(signal.SIGINT)  # Ctrl-C: the node prints its summary
            try:
                node.wait(30)
            except subprocess.TimeoutExpired:
                node.kill()

    entry = ("sequence", lambda progress=None: view.wait(WAIT_S, progress))
    return {LIVE_NAME: entry}, LIVE_NAME, finish
