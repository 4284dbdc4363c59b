"""Runs the platform the way a user does: a subprocess from the repo root."""
from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_platform(*args: str, timeout: float = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "platform.run", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


def sqlite_uri(path: Path) -> str:
    return f"sqlite:///{path}"


def start_platform(*args: str, log: Path) -> subprocess.Popen:
    """A platform run in the background (for jobs that should share the machine's cores)."""
    return subprocess.Popen([sys.executable, "-m", "platform.run", *args], cwd=ROOT, stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, text=True)


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@contextlib.contextmanager
def mlflow_server(tmp: Path):
    """``make server`` (a real MLflow tracking server on loopback, sqlite backend, artifacts served)
    on a free port with its store in ``tmp``; yields its URI. Stopped, port closed, on exit."""
    import os
    import signal
    import time
    import urllib.request

    port = free_port()
    server = subprocess.Popen(["make", "--no-print-directory", "server", f"PORT={port}", f"SERVER_STORE={tmp}"],
                              cwd=ROOT, stdout=open(tmp / "server.log", "w"), stderr=subprocess.STDOUT,
                              start_new_session=True)  # its own process group: make, mlflow and its workers
    uri = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                with urllib.request.urlopen(uri + "/health", timeout=2):
                    break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, (tmp / "server.log").read_text()[-2000:]
                time.sleep(0.5)
        yield uri
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(server.pid, signal.SIGTERM)
        deadline = time.monotonic() + 30  # make, then mlflow's workers, which may outlive it a moment
        while (server.poll() is None or port_open(port)) and time.monotonic() < deadline:
            time.sleep(0.2)
        with contextlib.suppress(ProcessLookupError):  # whatever of the group is left
            os.killpg(server.pid, signal.SIGKILL)
        server.wait()
