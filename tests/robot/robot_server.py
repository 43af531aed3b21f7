"""Helpers of the service tests: ``engage serve`` in a subprocess, and a folder's fingerprint."""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def folder_hashes(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` (by relative path): equal means nothing changed."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def refused_over_http(learner, http, path: str, body: dict, status: int, words: list[str]) -> dict:
    """POST ``body``: ``status`` with ``words`` in the one-line error, nothing changed on disk."""
    files, events = folder_hashes(learner.folder), learner.core.seq
    answer = http.post(path, json=body)
    assert answer.status_code == status, answer.json()
    error = answer.json()
    assert set(error) == {"error", "field"} and "\n" not in error["error"]
    for word in words:
        assert word in error["error"], error["error"]
    assert folder_hashes(learner.folder) == files and learner.core.seq == events
    return error


def serve_command(folder: Path, port: int) -> list[str]:
    return [sys.executable, "-m", "engage.cli.main", "serve", str(folder), "--port", str(port)]


def server_env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    env.pop("COVERAGE_PROCESS_START", None)
    return env


class Server:
    """``engage serve FOLDER --port PORT`` in a subprocess (stderr in ``log``)."""

    def __init__(self, folder: Path, port: int, log: Path) -> None:
        self.folder, self.port, self.log = folder, port, log
        self.url = f"http://127.0.0.1:{port}"
        self._stderr = open(log, "ab")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            serve_command(folder, port),
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
            env=server_env(),
            cwd=ROOT,
        )

    def wait_healthy(self, timeout: float = 90.0) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"server exited {self.proc.returncode}: {self.stderr()}")
            try:
                return httpx.get(f"{self.url}/healthz", timeout=1.0).json()
            except httpx.TransportError:
                time.sleep(0.1)
        raise AssertionError(f"server not healthy after {timeout} s: {self.stderr()}")

    def stderr(self) -> str:
        return self.log.read_text(errors="replace")

    def kill(self) -> None:
        """SIGKILL: no shutdown at all."""
        self.proc.kill()
        self.proc.wait(30)
        self._stderr.close()

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """``sig`` (SIGTERM), then the exit status (SIGKILL after 30 s)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(30)
        self._stderr.close()
        return self.proc.returncode
