"""One error tree for verifly.

Library code raises these; the CLI catches `VeriflyError` once, prints its one-line
message and returns the error's exit code. Each error says what it is about (a file, a
key, a line) in its message, so the user never needs the traceback.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Exit codes of the `verifly` command."""

    OK = 0
    FAILURE = 1
    BAD_INPUT = 2
    UNREACHABLE = 3
    ENGINE = 4
    SIMULATOR = 5
    COLLISION = 6
    REFUTED = 7  # verifly sweep: the flights fall short of the certified probability
    UNSAFE = 8  # the flight's audit: closer to an object or a drone than the radius allows
    INTERRUPTED = 130
    BROKEN_PIPE = 141  # the reader of stdout went away (128 + SIGPIPE, as a shell reports)


class VeriflyError(Exception):
    """Root of every error verifly raises on purpose."""

    exit_code: ExitCode = ExitCode.FAILURE


class InputError(VeriflyError):
    """The user's input is wrong; the message names where and why."""

    exit_code = ExitCode.BAD_INPUT


class ScenarioError(InputError):
    """A scenario file is malformed or inconsistent.

    `problems` holds every problem found, each already prefixed with its location, so a
    user can fix them all in one pass.
    """

    def __init__(self, path: str, problems: list[str]) -> None:
        self.path = path
        self.problems = list(problems)
        if len(self.problems) == 1:
            text = f"{path}: {self.problems[0]}"
        else:
            listed = "; ".join(self.problems)
            text = f"{path}: {len(self.problems)} problems: {listed}"
        super().__init__(text)


class ObjectFileError(InputError):
    """A line of an object file is malformed."""

    def __init__(self, path: str, line: int | None, reason: str) -> None:
        self.path = path
        self.line = line
        self.reason = reason
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {reason}")


class ModelTooLargeError(InputError):
    """The model would exceed the configured state limit before it is built."""


class EngineError(VeriflyError):
    """The model checker failed: parse error, crash or time-out, with its own message."""

    exit_code = ExitCode.ENGINE


class EngineTimeout(EngineError):
    """The model checker did not answer within its time-out."""


class EngineUnavailable(EngineError):
    """The requested engine is not installed or does not run."""


class UnreachableGoal(VeriflyError):
    """No safe path to the goal exists (a normal outcome in the CLI, exit 3)."""

    exit_code = ExitCode.UNREACHABLE


class SimulatorError(VeriflyError):
    """The simulator (built-in or AirSim) failed or could not be reached."""

    exit_code = ExitCode.SIMULATOR


class ConnectionLost(SimulatorError):
    """The link to the simulator is down."""


class CollisionError(VeriflyError):
    """The drone collided during a mission."""

    exit_code = ExitCode.COLLISION
