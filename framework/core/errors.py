"""Errors with a user-facing message and a CLI exit code.

The CLI maps :class:`InvalidInputError` (bad experiment file, bad dataset, bad argument) to exit code 2
and every other :class:`DcvlaError` to exit code 1. Messages name the file, the key or field and what
was expected, so that a user can fix the input without reading a traceback.
"""

from __future__ import annotations

import difflib
import warnings
from collections.abc import Iterable


class DcvlaError(Exception):
    """A failure that is reported to the user as a message (exit code 1)."""

    exit_code = 1


class InvalidInputError(DcvlaError):
    """The user's input is invalid: an experiment file, a dataset, a CLI argument (exit code 2)."""

    exit_code = 2


class ConfigError(InvalidInputError):
    """An experiment file or override does not validate.

    Args:
        source: The file (or "--set") the bad value came from.
        key_path: Dotted key path of the offending value, e.g. ``"train.lr"`` ("" for the whole file).
        message: What was wrong and what was expected.
    """

    def __init__(self, source: str, key_path: str, message: str) -> None:
        self.source = source
        self.key_path = key_path
        self.message = message
        where = f"{source}: {key_path}" if key_path else source
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple:
        """Pickle with the constructor's arguments (e.g. from a DataLoader worker to the main process)."""
        return type(self), (self.source, self.key_path, self.message)


class DatasetError(InvalidInputError):
    """A dataset on disk is malformed or does not match what was asked for.

    Args:
        path: The file or directory that is wrong.
        message: What was wrong and what was expected (name the episode / key where it applies).
    """

    def __init__(self, path: object, message: str) -> None:
        self.path = str(path)
        self.message = message
        super().__init__(f"{path}: {message}")

    def __reduce__(self) -> tuple:
        """Pickle with the constructor's arguments (e.g. from a DataLoader worker to the main process)."""
        return type(self), (self.path, self.message)


class NonFiniteLossError(DcvlaError):
    """Training produced a NaN/inf loss; the run stops and the last good checkpoint is kept."""


class Interrupted(DcvlaError):
    """A signal stopped a long job cleanly; ``exit_code`` is 128 + the signal number.

    ``resume_flag``: the flag the same command needs to resume (None: the command as it was resumes).

    Args:
        signum: The signal received.
        what: What was kept, appended to "interrupted by SIGTERM".
    """

    resume_flag: str | None = None

    def __init__(self, signum: int, what: str) -> None:
        import signal

        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"interrupted by {signal.Signals(signum).name} {what}")


class TrainingInterrupted(Interrupted):
    """SIGTERM/SIGINT arrived and a checkpoint was written.

    Args:
        signum: The signal received.
        step: The last completed optimizer step (the checkpoint's step).
        checkpoint: The checkpoint directory written.
    """

    resume_flag = "--resume"

    def __init__(self, signum: int, step: int, checkpoint: object) -> None:
        self.step = step
        self.checkpoint = checkpoint
        super().__init__(signum, f"at step {step}; checkpoint {checkpoint}")


class EvaluationInterrupted(Interrupted):
    """SIGTERM arrived during an evaluation: the finished episodes are recorded, the ones in flight dropped.

    A rerun of the same command resumes with the episodes that have no record.

    Args:
        signum: The signal received.
        recorded: Episodes with a record (of this evaluation's episodes).
        total: This evaluation's episodes.
        records: The ``episodes.jsonl`` holding the records.
    """

    def __init__(self, signum: int, recorded: int, total: int, records: object) -> None:
        self.recorded = recorded
        self.total = total
        self.records = records
        super().__init__(
            signum,
            f"with {recorded} of {total} episode(s) recorded in {records} (the episodes in flight were "
            "dropped, not recorded as failures)",
        )


class RandomFrozenWeightsWarning(UserWarning):
    """A full-size frozen encoder was built without weights: its features are random and stay random."""


def warn_random_frozen(network: str, field: str) -> None:
    """Warn loudly that a full-size frozen network has random weights (it is never trained).

    Args:
        network: What was built, e.g. ``"V-JEPA 2 ViT-L demo encoder"``.
        field: The config field that takes its weights, e.g. ``"encoder_pretrained"``.
    """
    warnings.warn(
        f"RANDOM WEIGHTS: the frozen {network} was built without weights ({field} is not set); its "
        "outputs are meaningless and never trained. Set the weights, or `allow_random_frozen: true` to run "
        "such a file anyway.",
        RandomFrozenWeightsWarning,
        stacklevel=3,
    )


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest candidate, or ``""`` when nothing is close."""
    matches = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{matches[0]}'?)" if matches else ""
