"""PRISM's process: find the launcher, run it with a time-out, read its failure in one line.

PRISM's launcher is a shell script that starts a JVM, so it runs in its own process
group, killed whole on verifly's time-out and on any exception (Ctrl-C, SIGTERM raised
as `KeyboardInterrupt`); killing only the script would leave the JVM running.
`check_run` turns a failed run into one line naming what happened and the model file:
PRISM's time-out, Java's memory, Java missing, PRISM's `Error:`, an exit status.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from verifly.engines.prism.parsers import parse_errors
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable

ENV_EXECUTABLE = "VERIFLY_PRISM"


def resolve_executable(executable: str | None = None) -> str | None:
    """The PRISM launcher: the given path or name, else $VERIFLY_PRISM, else `prism` on PATH."""
    candidate = executable or os.environ.get(ENV_EXECUTABLE) or "prism"
    if os.sep in candidate or (os.altsep and os.altsep in candidate):
        p = Path(candidate).expanduser()
        return str(p) if p.is_file() and os.access(p, os.X_OK) else None
    return shutil.which(candidate)


JVM_START_MARGIN = 5.0  # s a loaded machine may take to start PRISM's JVM


@dataclass
class PrismRun:
    """What one PRISM run printed (stdout and stderr together), its exit code, its time."""

    output: str
    returncode: int
    seconds: float


def missing_message(requested: str | None) -> str:
    """Why no PRISM launcher was found, naming where verifly looked."""
    if requested:
        return f"PRISM executable {requested!r} not found or not executable"
    if os.environ.get(ENV_EXECUTABLE):
        return (
            f"PRISM executable {os.environ[ENV_EXECUTABLE]!r} (from ${ENV_EXECUTABLE}) "
            "not found or not executable"
        )
    return (
        f"PRISM not on PATH: install PRISM (prismmodelchecker.org), set "
        f"${ENV_EXECUTABLE} or planning.prism_path, or use the Storm engine"
    )


def run_prism(cmd: list[str], cwd: Path, timeout: float) -> PrismRun:
    """Run PRISM in its own process group; on time-out kill the whole group.

    PRISM's launcher is a shell script that starts a JVM; killing only the script
    would leave the JVM running, hence the process group.
    """
    start = time.perf_counter()
    try:
        proc = subprocess.Popen(
            cmd,
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            text=True,
            errors="replace",
            start_new_session=True,
        )
    except OSError as exc:
        raise EngineUnavailable(f"cannot start PRISM ({cmd[0]}): {exc}") from None
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_group(proc)
        out, _ = proc.communicate()
        raise EngineTimeout(
            f"PRISM did not finish within {timeout:.3g} s and was stopped "
            f"(command: {' '.join(cmd)})"
        ) from None
    except BaseException:
        kill_group(proc)
        proc.communicate()
        raise
    return PrismRun(out or "", proc.returncode, time.perf_counter() - start)


def check_run(run: PrismRun, model_file: Path, memory: str) -> None:
    """One line naming what went wrong and the model file; raises, or returns if fine."""
    where = f"(model {model_file}; log {model_file.parent / 'prism.log'})"
    out = run.output
    errors = parse_errors(out)
    timeouts = [e for e in errors if e.startswith("Timeout")]
    if "java.lang.OutOfMemoryError" in out:  # the cause, though PRISM's timer may end the JVM
        raise EngineError(
            f"PRISM ran out of Java memory (-javamaxmem {memory}; "
            f"raise it with PRISM_JAVAMAXMEM, e.g. 8g, or use Storm) {where}"
        )
    if timeouts:  # "Timeout (after N seconds)." (progress lines may follow: dropped)
        first = timeouts[0].split(").", 1)[0] + ")."
        raise EngineTimeout(f"PRISM timed out: {first} {where}")
    if run.returncode == 127 or re.search(r"java: (command )?not found|/java: No such", out):
        raise EngineUnavailable(
            f"PRISM cannot start Java (install Java 17 or set PRISM_JAVA): {last_line(out)} {where}"
        )
    if errors:
        raise EngineError(f"PRISM error: {errors[0]}{_more(errors)} {where}")
    if run.returncode != 0:
        raise EngineError(f"PRISM exited with status {run.returncode}: {last_line(out)} {where}")


def last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1][:200] if lines else "(no output)"


def _more(errors: list[str]) -> str:
    return f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""


def kill_group(proc: subprocess.Popen[str]) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
