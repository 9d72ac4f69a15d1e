"""The design worker: a process of its own that runs one design at a time, and can be stopped.

A design runs for seconds on the batch engine, inside compiled kernels that no thread
can interrupt. So it runs in a child process (``python -m headingctl.web.worker``, started
on first use), and a design whose client goes away is cancelled by killing that process;
the next design starts a new one. The child imports no web framework: it takes a job
(plain, picklable values checked by :func:`headingctl.web.service.design_job`) over its
standard input and answers on a copy of its standard output (its own output goes to
standard error), as :class:`multiprocessing.connection.Connection` messages:
``("ok", document, warnings)``, ``("error", detail items, warnings)`` for an input the
design itself refuses (a speed at which no controller can settle the step), or
``("bug", text, warnings)``.

The child is started lazily: its first design also loads the batch engine's compiled
kernels (a few seconds); later ones reuse them.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import subprocess
import sys
import time
import warnings
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

__all__ = [
    "DesignCancelledError",
    "DesignTimeoutError",
    "DesignWorker",
    "WorkerDiedError",
    "child_main",
]

#: How often the server looks for the design's answer and for the client going away [s].
POLL = 0.05


def child_main(jobs: Connection, answers: Connection) -> None:
    """The worker's loop: one job in, one answer out, until the input closes."""
    from .service import run_design_job
    from .validation import ApiError

    while True:
        try:
            job = jobs.recv()
        except (EOFError, OSError):
            return
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                answer: tuple[Any, ...] = ("ok", run_design_job(job))
            except ApiError as e:
                answer = ("error", e.items)
            except Exception as e:  # reported as a bug by the server, on one line
                answer = ("bug", f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
        seen: list[str] = []
        for w in caught:
            text = str(w.message)
            if text not in seen:
                seen.append(text)
        try:
            answers.send((*answer, seen))
        except OSError:
            return


def _main() -> None:
    """``python -m headingctl.web.worker``: answer on a copy of stdout; print to stderr."""
    answers = Connection(os.dup(1), readable=False)
    os.dup2(2, 1)  # a stray print must not corrupt the answers
    child_main(Connection(os.dup(0), writable=False), answers)


class DesignCancelledError(Exception):
    """The client went away; the design was stopped."""


class DesignTimeoutError(Exception):
    """The design ran longer than allowed and was stopped."""


class WorkerDiedError(Exception):
    """The worker process ended without answering (its exit code)."""


@dataclass
class _Child:
    process: subprocess.Popen[bytes]
    send: Connection
    recv: Connection

    def close(self) -> None:
        for c in (self.send, self.recv):
            with contextlib.suppress(OSError):
                c.close()


class DesignWorker:
    """One design process, started when first needed, killed to cancel a design.

    Only one job at a time may use it (the server's design limiter runs one design at
    once); :attr:`cancelled` counts the designs stopped because their client left.
    """

    def __init__(self) -> None:
        self._child: _Child | None = None
        self.cancelled = 0
        self.timed_out = 0
        self.started = 0
        self.last_pid: int | None = None

    def _start(self) -> _Child:
        # the child imports this very package, wherever it was imported from
        here = str(Path(__file__).resolve().parents[2])
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])]),
        }
        proc = subprocess.Popen(
            [sys.executable, "-m", "headingctl.web.worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        assert proc.stdin is not None and proc.stdout is not None
        child = _Child(
            proc,
            Connection(os.dup(proc.stdin.fileno()), readable=False),
            Connection(os.dup(proc.stdout.fileno()), writable=False),
        )
        proc.stdin.close()
        proc.stdout.close()
        self.started += 1
        self._child = child
        return child

    @property
    def pid(self) -> int | None:
        """The process id of the running worker (``None`` when none runs)."""
        return self._child.process.pid if self._child is not None else None

    def stop(self) -> None:
        """Kill the worker (a design in it is lost); the next job starts a new one."""
        c, self._child = self._child, None
        if c is None:
            return
        c.process.kill()
        c.process.wait(5)
        c.close()

    async def run(
        self, job: dict[str, Any], *, gone: Callable[[], Awaitable[bool]], timeout: float
    ) -> tuple[str, Any, list[str]]:
        """Run ``job``; stop it as soon as ``gone()`` says the client left.

        Returns
        -------
        (kind, payload, warnings)
            See the module docstring.

        Raises
        ------
        DesignCancelledError, DesignTimeoutError, WorkerDiedError
        """
        c = self._child
        if c is None or c.process.poll() is not None:
            self.stop()
            c = self._start()
        self.last_pid = c.process.pid
        try:
            c.send.send(job)
        except OSError:
            self.stop()
            raise WorkerDiedError(None) from None
        t0 = time.monotonic()
        while True:
            if c.recv.poll():
                try:
                    return c.recv.recv()
                except (EOFError, OSError):
                    code = c.process.poll()
                    self.stop()
                    raise WorkerDiedError(code) from None
            if c.process.poll() is not None:
                code = c.process.returncode
                self.stop()
                raise WorkerDiedError(code)
            if await gone():
                self.stop()
                self.cancelled += 1
                raise DesignCancelledError
            if time.monotonic() - t0 > timeout:
                self.stop()
                self.timed_out += 1
                raise DesignTimeoutError
            await asyncio.sleep(POLL)


if __name__ == "__main__":
    _main()
