"""
Session bags as rosbag2 writes them (for tests and bench/replay_bench.py).

The package's own writer, re-exported under the name the tests use.
"""

from sinaflex_master_analysis.replay.synthetic_session import T0_NS, write_session  # noqa: F401
