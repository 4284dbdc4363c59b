"""Runs the platform the way a user does: a subprocess from the repo root."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_platform(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "platform.run", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def sqlite_uri(path: Path) -> str:
    return f"sqlite:///{path}"


def start_platform(*args: str, log: Path) -> subprocess.Popen:
    """A platform run in the background (for jobs that should share the machine's cores)."""
    return subprocess.Popen([sys.executable, "-m", "platform.run", *args], cwd=ROOT, stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, text=True)
