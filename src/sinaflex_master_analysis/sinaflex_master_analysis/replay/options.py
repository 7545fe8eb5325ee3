"""
What one replay is asked to do.

the bag-independent options, checked before any work.

The CLI builds one ``ReplayOptions`` from its flags; a fleet task builds it directly. Every check
here raises ``OptionsError`` with one line that names the option, so a bad value never reaches the
pipeline (where it would be a traceback or a silent wrong number).
"""

from dataclasses import dataclass, field
from functools import lru_cache
import math
import re
from typing import Dict, Optional, Tuple

from sinaflex_master_kinematics.core.pairing import POLICIES

INDEX_CHOICES = ('manipulability', 'translational', 'rotational')
HANDLES = ('left', 'right')
# The node's defaults (its parameter table, ros/node_parameters.py, which the analysis may not
# import; test_bags checks that these equal it). A recording made with other values is
# replayed by passing them here.
DEFAULT_BASE_FRAME = 'console_base'
DEFAULT_MAX_SKEW_S = 0.02
DEFAULT_PAIRING_POLICY = 'cycle'
DEFAULT_PAIRING_TIMEOUT_S = 0.005
REPLAY_POLICIES = tuple(p for p in POLICIES if p != 'timer')   # timer needs the node's clock
DEFAULT_MAX_CHUNK_BYTES = 1 << 30
_NAME_TOKEN = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


class OptionsError(ValueError):
    """An option that cannot be used (one line naming it)."""


def resolve_topic(name: str, what: str = 'topic') -> str:
    """
    Fully qualify a topic name as ROS resolves it in the root namespace.

    A name without a leading slash is relative to ``/`` (``left/motor/joint_states`` is
    ``/left/motor/joint_states``); each token must be a valid ROS name token. Raises
    OptionsError for a name ROS would refuse (empty, ``//``, ``~``, bad characters).
    """
    if not isinstance(name, str) or not name.strip('/'):
        raise OptionsError(f'{what} {name!r}: not a topic name')
    full = name if name.startswith('/') else '/' + name
    tokens = full[1:].rstrip('/').split('/')
    for token in tokens:
        if not _NAME_TOKEN.match(token):
            raise OptionsError(f'{what} {name!r}: {token!r} is not a valid ROS name token')
    return '/' + '/'.join(tokens)


@lru_cache(maxsize=4096)
def bag_topic_key(name: str) -> str:
    """Return the resolved form of a topic name as written in a bag ('' when it is not valid)."""
    try:
        return resolve_topic(name)
    except OptionsError:
        return ''


def _finite_non_negative(value, what):
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise OptionsError(f'{what} {value!r}: not a number') from None
    if not math.isfinite(v) or v < 0:
        raise OptionsError(f'{what} {value!r}: must be a finite number >= 0')
    return v


@dataclass
class ReplayOptions:
    """
    Options of one replay (the CLI's flags; a fleet task passes one per bag).

    Topics default to the live node's inputs, resolved in the root namespace; the
    ``*_topics`` maps override them per handle. ``start_s``/``end_s`` are seconds from the
    bag's first message; ``write_bag`` is a rosbag2 folder to create with the recomputed
    outputs, as the node publishes them (frame ``base_frame``, near-singular with the node's
    hysteresis on ``warning_index``).
    """

    handles: Tuple[str, ...] = HANDLES
    motor_topics: Dict[str, str] = field(default_factory=dict)
    encoder_topics: Dict[str, str] = field(default_factory=dict)
    geometry: Optional[str] = None
    start_s: Optional[float] = None
    end_s: Optional[float] = None
    pairing_policy: str = DEFAULT_PAIRING_POLICY
    max_skew_s: float = DEFAULT_MAX_SKEW_S
    warning_index: str = 'translational'
    warning_threshold: float = 0.10
    figures: bool = True
    write_bag: Optional[str] = None
    base_frame: str = DEFAULT_BASE_FRAME
    progress: bool = True
    max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES
    interactive: bool = True                  # report.html with the plotly views
    # Processes computing the handles of this replay: None, one per handle up to the cores;
    # 1 in a fleet task, where the cluster's workers are the parallelism (and a daemonic
    # worker process may not fork).
    handle_processes: Optional[int] = None

    def checked(self):
        """Return a copy with every value checked and topics resolved (OptionsError)."""
        handles = tuple(self.handles)
        if not handles:
            raise OptionsError('--handle: no handle given')
        for h in handles:
            if h not in HANDLES:
                raise OptionsError(f'--handle {h!r}: must be left or right')
        if len(set(handles)) != len(handles):
            raise OptionsError(f'--handle {",".join(handles)}: a handle is named twice')
        topics = {}
        for flag, default, given in (('--motor-topic', 'motor', self.motor_topics),
                                     ('--encoder-topic', 'encoder', self.encoder_topics)):
            for h in given:
                if h not in HANDLES:
                    raise OptionsError(f'{flag} {h}=...: handle must be left or right')
            topics[default] = {h: resolve_topic(given.get(h, f'{h}/{default}/joint_states'),
                                                flag) for h in handles}
        start = _finite_non_negative(self.start_s, '--start')
        end = _finite_non_negative(self.end_s, '--end')
        if start is not None and end is not None and end <= start:
            raise OptionsError(f'--start {start:g} --end {end:g}: the end must come after '
                               f'the start')
        skew = _finite_non_negative(self.max_skew_s, '--max-skew')
        if self.pairing_policy not in REPLAY_POLICIES:
            raise OptionsError(f'--pairing-policy {self.pairing_policy!r}: one of '
                               f'{REPLAY_POLICIES}')
        if self.warning_index not in INDEX_CHOICES:
            raise OptionsError(f'--warning-index {self.warning_index!r}: one of '
                               f'{INDEX_CHOICES}')
        threshold = _finite_non_negative(self.warning_threshold, '--warning-threshold')
        frame = self.base_frame
        if not isinstance(frame, str) or not frame or any(c.isspace() for c in frame):
            raise OptionsError(f'--base-frame {frame!r}: a frame id without spaces')
        if not (isinstance(self.max_chunk_bytes, int) and self.max_chunk_bytes > 0):
            raise OptionsError(f'max_chunk_bytes {self.max_chunk_bytes!r}: a positive integer')
        procs = self.handle_processes
        if procs is not None and not (type(procs) is int and procs >= 1):
            raise OptionsError(f'handle_processes {procs!r}: None or an integer >= 1')
        return ReplayOptions(handles, topics['motor'], topics['encoder'], self.geometry,
                             start, end, self.pairing_policy, skew, self.warning_index,
                             threshold, bool(self.figures), self.write_bag, frame,
                             bool(self.progress), self.max_chunk_bytes, bool(self.interactive),
                             procs)
