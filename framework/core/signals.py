"""SIGTERM / SIGINT as a stop request: a flag that a long loop checks at a point where stopping is safe.

Training checks it between optimizer steps (then checkpoints), evaluation between action chunks (then
keeps the finished episodes' records).
"""

from __future__ import annotations

import logging
import signal
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

log = logging.getLogger(__name__)

CHECKPOINT_ON_STOP = "finishing this step, then writing a checkpoint"  # the training loops' stop


class StopFlag:
    """A signal handler that remembers the first signal (``signum``); a second Ctrl-C aborts at once.

    Args:
        doing: What the process does now, logged after "received SIGTERM: ".
    """

    def __init__(self, doing: str) -> None:
        self.doing = doing
        self.signum: int | None = None

    def __call__(self, signum: int, frame: object) -> None:
        """The signal handler: remember the first signal; a second Ctrl-C raises KeyboardInterrupt."""
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # a second Ctrl-C aborts without waiting for the safe point
        self.signum = signum
        log.warning("received %s: %s", signal.Signals(signum).name, self.doing)


@contextmanager
def signals_to_flag(
    doing: str = CHECKPOINT_ON_STOP, signals: Sequence[int] = (signal.SIGTERM, signal.SIGINT)
) -> Iterator[StopFlag]:
    """Within the block, ``signals`` set the yielded flag (``flag.signum``) rather than stop the process.

    Python installs signal handlers in the main thread only (elsewhere this raises ValueError).

    Args:
        doing: What the process does once a signal arrived (logged).
        signals: The signals turned into the flag; the previous handlers come back at the block's end.
    """
    flag = StopFlag(doing)
    previous = {sig: signal.signal(sig, flag) for sig in signals}
    try:
        yield flag
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
