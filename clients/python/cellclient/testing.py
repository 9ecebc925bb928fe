"""Runs a real ``cell-server`` process for tests and scripts, and records streams.

::

    config = write_mock_cell_config(work_dir / "mock-cell.toml", real_time_factor=5.0)
    with ServerProcess(binary, data_dir, work_dir,
                       extra_args=["--mock-cell-config", str(config)]) as server:
        with CellClient(server.address) as cell:
            with Recorder(cell.stream_robot_state()) as states:
                ...
            print(len(states.items))
    assert server.returncode == 0

The server listens on a free loopback port (``--listen 127.0.0.1:0``) and reports the port it
bound through ``--ready-file``, so any number of servers can run side by side.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
import contextlib
from pathlib import Path
from typing import (IO, Any, Callable, Generic, Iterable, Iterator, List, Optional, Sequence,
                    TypeVar)

_T = TypeVar("_T")

#: Interval of every poll loop in this module.
POLL_INTERVAL_S = 0.02


class ServerProcess:
    """One ``cell-server`` child process.

    Args:
        binary: Path of the ``cell-server`` executable.
        data_dir: ``--data-dir`` of the server (created by the server if missing).
        work_dir: Directory for the ready file and the server's log (``server.log``).
        extra_args: Further command-line arguments.
        ready_timeout_s: How long :meth:`start` waits for the server to serve.
    """

    def __init__(
        self,
        binary: os.PathLike | str,
        data_dir: os.PathLike | str,
        work_dir: os.PathLike | str,
        extra_args: Sequence[str] = (),
        ready_timeout_s: float = 10.0,
    ) -> None:
        self.binary = Path(binary)
        self.data_dir = Path(data_dir)
        self.work_dir = Path(work_dir)
        self.ready_file = self.work_dir / "ready"
        self.log_path = self.work_dir / "server.log"
        self.extra_args = list(extra_args)
        self.ready_timeout_s = ready_timeout_s
        self.address = ""
        self.process: Optional[subprocess.Popen[bytes]] = None
        self._log: Optional[IO[bytes]] = None

    @property
    def command(self) -> List[str]:
        """The full command line of the server."""
        return [
            str(self.binary),
            "--listen", "127.0.0.1:0",
            "--data-dir", str(self.data_dir),
            "--ready-file", str(self.ready_file),
            *self.extra_args,
        ]

    @property
    def pid(self) -> int:
        """Process id of the running server."""
        assert self.process is not None, "the server was not started"
        return self.process.pid

    @property
    def returncode(self) -> Optional[int]:
        """Exit status once the process ended (negative: killed by that signal), else None."""
        return None if self.process is None else self.process.poll()

    def log(self) -> str:
        """What the server wrote to stdout and stderr so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def start(self) -> "ServerProcess":
        """Starts the server and waits until its ready file names the bound address.

        Raises:
            RuntimeError: the process exited, or was not ready within ``ready_timeout_s``
                (it is then killed); the message includes the server log.
        """
        if not self.binary.is_file():
            raise RuntimeError(f"cell-server binary {self.binary} does not exist")
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.ready_file.unlink(missing_ok=True)
        self._log = open(self.log_path, "wb")
        self.process = subprocess.Popen(
            self.command, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + self.ready_timeout_s
        while True:
            # The server writes the file atomically (rename), so any content is complete.
            if self.ready_file.exists():
                address = self.ready_file.read_text().strip()
                if address:
                    self.address = address
                    return self
            code = self.process.poll()
            if code is not None:
                raise RuntimeError(
                    f"cell-server exited with status {code} before it was ready:\n{self.log()}"
                )
            if time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(
                    f"cell-server was not ready within {self.ready_timeout_s} s:\n{self.log()}"
                )
            time.sleep(POLL_INTERVAL_S)

    def send_signal(self, signum: int) -> None:
        """Sends ``signum`` (e.g. ``signal.SIGTERM``) to the server."""
        assert self.process is not None, "the server was not started"
        self.process.send_signal(signum)

    def wait(self, timeout_s: float) -> Optional[int]:
        """Waits up to ``timeout_s`` for the process to end; returns its status or None."""
        assert self.process is not None, "the server was not started"
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout_s: float = 10.0) -> int:
        """Sends SIGTERM and waits for the exit; kills the process if it overstays.

        Returns the exit status (negative when the process had to be killed).
        """
        if self.process is None:
            raise RuntimeError("the server was not started")
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        code = self.wait(timeout_s)
        if code is None:
            self.kill()
            code = self.process.wait()
        self._close_log()
        return code

    def kill(self) -> None:
        """Kills the process at once (SIGKILL) and reaps it."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        self._close_log()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> "ServerProcess":
        return self.start() if self.process is None else self

    def __exit__(self, *exc_info: object) -> None:
        if self.process is not None and self.process.poll() is None:
            self.stop()
        self._close_log()


def binary_from_env(variable: str) -> Path:
    """The binary under test named by the environment `variable` (CELL_SERVER, CELLCTL, set by
    CTest). A missing binary is an error, never a skipped test."""
    value = os.environ.get(variable, "")
    if not value or not Path(value).is_file():
        raise RuntimeError(f"set {variable} to the binary under test (got {value!r})")
    return Path(value)


@contextlib.contextmanager
def running_server(work: Path, extra_args: Sequence[str] = ()) -> Iterator["ServerProcess"]:
    """The cell-server of $CELL_SERVER on a free port, data in `work`/data, for the block; on
    leaving it the server gets SIGTERM and must exit 0 (its log in the assertion otherwise)."""
    process = ServerProcess(binary_from_env("CELL_SERVER"), work / "data", work,
                            extra_args=list(extra_args))
    process.start()
    try:
        yield process
    finally:
        code = process.stop(timeout_s=10.0)
        assert code == 0, f"cell-server exited with {code}:\n{process.log()}"


#: ``extra_toml`` for :func:`write_mock_cell_config`: the mock cell's arm without its kinematic
#: errors (link lengths, twists, joint zeros, gear compliance), its repeatability and the sensors'
#: defects kept. For tests of the clients, whose procedures must pass their gates whatever the
#: arm's errors do to them; their accuracy against those errors is the server tests' concern.
KINEMATIC_ERRORS_OFF_TOML = """[robot.kinematic_errors]
link_length_sigma_mm = 0.0
twist_sigma_deg = 0.0
joint_zero_sigma_deg = 0.0
compliance_urad_per_nm = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
"""


def write_mock_cell_config(
    path: os.PathLike | str, real_time_factor: float = 1.0, extra_toml: str = ""
) -> Path:
    """Writes a mock cell configuration (``--mock-cell-config``) and returns its path.

    Every key not given keeps its default (``deploy/mock-cell.toml`` documents them).

    Args:
        path: The TOML file to write.
        real_time_factor: ``[clock] real_time_factor``: simulated seconds per wall second.
        extra_toml: Further tables, e.g. ``"[scanner]\npoints_per_profile = 64\n"``; must not
            repeat ``[clock]``.
    """
    path = Path(path)
    path.write_text(f"[clock]\nreal_time_factor = {real_time_factor!r}\n\n{extra_toml}")
    return path


class Recorder(Generic[_T]):
    """Reads an iterable (e.g. a :class:`cellclient.Stream`) on a thread into :attr:`items`.

    ``stop()`` (or leaving the ``with`` block) cancels the stream if it has ``cancel`` and
    joins the thread; a failure of the stream is kept in :attr:`error`, or raised by
    :meth:`check`.

    Args:
        stream: What to read.
        on_item: Called on the reader thread with each item after it is appended.
    """

    def __init__(
        self, stream: Iterable[_T], on_item: Optional[Callable[[_T], None]] = None
    ) -> None:
        self.items: List[_T] = []
        self.error: Optional[BaseException] = None
        self._stream = stream
        self._on_item = on_item
        self._changed = threading.Condition()
        self._ended = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for item in self._stream:
                with self._changed:
                    self.items.append(item)
                    self._changed.notify_all()
                if self._on_item is not None:
                    self._on_item(item)
        except BaseException as exc:  # kept for the test thread
            self.error = exc
        finally:
            with self._changed:
                self._ended = True
                self._changed.notify_all()

    @property
    def ended(self) -> bool:
        """True once the stream ended (or failed)."""
        return self._ended

    def wait_for(self, predicate: Callable[[List[_T]], bool], timeout_s: float) -> bool:
        """Waits until ``predicate(items)`` holds (True) or the stream ended or ``timeout_s``
        passed (False)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not predicate(self.items):
                remaining = deadline - time.monotonic()
                if self._ended or remaining <= 0:
                    return predicate(self.items)
                self._changed.wait(remaining)
            return True

    def stop(self, timeout_s: float = 10.0) -> List[_T]:
        """Cancels the stream, joins the thread and returns the items."""
        cancel: Any = getattr(self._stream, "cancel", None)
        if cancel is not None:
            cancel()
        self._thread.join(timeout_s)
        return self.items

    def check(self) -> None:
        """Raises the stream's failure, if any."""
        if self.error is not None:
            raise self.error

    def __enter__(self) -> "Recorder[_T]":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
