"""
The spin loop and the run-and-shut-down idiom shared by the package's nodes.

Both use rclpy, so they are not part of the pure core.
"""

import gc
import os
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.task import Future

from sinaflex_master_kinematics.core.geometry import config_path

# Fast DDS (2.14, Jazzy) reads its XML profiles from this file when the first participant is
# created.
FASTDDS_PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def use_package_dds_profile(environ=os.environ):
    """
    Point Fast DDS at the package's profile unless a profile is chosen; return its path or None.

    Only under rmw_fastrtps (Jazzy's default RMW) and only when FASTRTPS_DEFAULT_PROFILES_FILE
    is not set: a user's own profile is left alone. config/fastdds_profiles.xml says what the
    profile changes and why (a reliable reader of 1 kHz topics cost the node a thread wake-up
    per sample).
    """
    rmw = environ.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'
    if not rmw.startswith('rmw_fastrtps') or FASTDDS_PROFILES_ENV in environ:
        return None
    path = config_path('fastdds_profiles.xml')
    if not os.path.isfile(path):
        return None
    environ[FASTDDS_PROFILES_ENV] = path
    return path


def spin_until_shutdown(executor, period_s: float = 1.0):
    """
    Spin the executor until the context shuts down (Ctrl-C, SIGTERM, shutdown()).

    Spins in slices of ``period_s`` rather than with ``spin()``, whose EventsExecutor version
    hangs with the rclpy 7.1.6 wheels; each slice is ``spin_until_future_complete`` on a
    future that never completes, which stays in the executor's loop for the whole slice
    (``spin_once`` returns to Python after every event: ~5 us a message more at 4 kHz).
    Slices of 1 s, not 0.1 s: with 0.1 s, 2 of 6 runs of bench/node_bench.py at 1 kHz per
    stream lost a burst of 20-70 samples while the CPUs sat idle (re-entering the
    EventsExecutor is not free); with 1 s, none of 6. Shutdown wakes the executor at once.
    A callback cut off by Ctrl-C (the context is gone) is a shutdown, not a failure; anything
    raised while the context lives is a real error and propagates.
    """
    never = Future()
    while rclpy.ok():
        try:
            executor.spin_until_future_complete(never, timeout_sec=period_s)
        except Exception:  # noqa: BLE001
            if rclpy.ok():
                raise
            break


def make_executor(kind: str = 'events', realtime_priority: int = 0, logger=None):
    """
    Return an EventsExecutor ('events') or a SingleThreadedExecutor ('single').

    ``realtime_priority`` > 0 first puts the process under SCHED_FIFO at that priority, as
    ros2_control does for its loop: then the node is not held off by ordinary processes (the
    simulator, a recorder) long enough to overflow its queues. Without the privilege it
    says so (``logger.warn``) and runs with the normal scheduler.
    """
    if realtime_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime_priority))
        except OSError as exc:
            if logger is not None:
                logger.warn(f'cannot set SCHED_FIFO priority {realtime_priority} ({exc}); '
                            f'running with the normal scheduler')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def run_node(argv, make_node, make_executor, on_exit=None) -> int:
    """
    ``rclpy.init``, spin one node until shutdown, clean up (the Jazzy idiom); the exit code.

    The package's Fast DDS profile is used unless one is chosen (``use_package_dds_profile``).

    Ctrl-C and an external shutdown end it quietly (0). A SystemExit from the node ends it
    with its integer code, or, carrying a message, prints the message and returns 1.
    ``make_executor(node)`` gives the executor. ``on_exit(node)`` runs before the node is
    destroyed (a closing summary, for instance).
    """
    use_package_dds_profile()
    try:
        rclpy.init(args=argv)
    except Exception as exc:  # noqa: BLE001 - rcl's own argument errors (RCLError)
        detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
        print(f'{os.path.basename(argv[0])}: bad ROS arguments ({detail})', file=sys.stderr)
        return 1
    node = None
    code = 0
    try:
        node = make_node()
        executor = make_executor(node)
        executor.add_node(node)
        # Everything built so far (modules, the generated programs, the node: ~42,000
        # objects) lives until exit. Frozen, it is not scanned again: a full collection, which
        # CPython runs once enough long-lived objects accumulate (hours into an operation),
        # took 12-32 ms over them (50-130 samples at 4,000 a second); now microseconds.
        gc.collect()
        gc.freeze()
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
        if not isinstance(exc.code, int):
            print(exc, file=sys.stderr)
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
