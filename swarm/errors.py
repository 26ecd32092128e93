"""One exception family for the whole project.

Every error that a user can cause (bad scenario, bad argument, bad data file, bad message) derives
from :class:`SwarmError`, so a CLI can map it to exit code 2 without catching anything else.
"""

from __future__ import annotations


class SwarmError(Exception):
    """Base of every error raised on purpose by swarm."""


class InputError(SwarmError):
    """Invalid user input (scenario, arguments, data file); the CLI exits 2.

    Parameters
    ----------
    problems
        One line per problem: ``field: expected ..., got ...``.
    """

    def __init__(self, problems: list[str] | str) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class ScenarioError(InputError):
    """A scenario file or an override that fails validation."""


class DataFileError(InputError):
    """A recorded-data file that cannot be used at all."""


class MessageError(SwarmError):
    """An inbound message that fails decoding or validation; it is dropped and counted."""


class EstimationError(SwarmError):
    """The estimator was asked for something it cannot compute (e.g. a fit with no samples)."""


class DiskError(SwarmError):
    """A run folder or checkpoint that cannot be written (full, read-only, gone); exit 1. What was
    written before the fault stays readable: the writer cuts its files back to their last whole
    line (:mod:`swarm.runfiles`, :mod:`swarm.jsonl`)."""

    def __init__(self, path: object, exc: OSError) -> None:
        self.path = str(path)
        super().__init__(f"{path}: expected to write it, got {exc.strerror or exc} (errno {exc.errno})")


class ProcessFailure(SwarmError):
    """A child process of a run failed; ``name`` is the process, ``log_tail`` its last lines."""

    def __init__(self, name: str, detail: str, log_tail: str = "") -> None:
        self.name = name
        self.log_tail = log_tail
        super().__init__(f"process {name!r} failed: {detail}")
