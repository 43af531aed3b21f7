"""`make lab`: JupyterLab on notebooks/ with the project's environment as the kernel.

The test starts the server the way the Makefile's ``lab`` target does (``jupyter lab
--notebook-dir=notebooks``, from this environment's Python), headless on a free port of
127.0.0.1 with a random token, and checks through the REST API that every notebook is listed and
opens, and that a kernel starts. A client then asks the kernel for
``sys.prefix``: it must be this environment's. The server is always terminated.
"""

import ast
import json
import os
import re
import secrets
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
HOST = "127.0.0.1"
START_TIMEOUT_S = 60.0
KERNEL_TIMEOUT_S = 45.0


def _kernel_prefix(connection_file: Path) -> str:
    """``repr(sys.prefix)`` as the kernel of ``connection_file`` evaluates it."""
    from jupyter_client import BlockingKernelClient

    deadline = time.monotonic() + KERNEL_TIMEOUT_S
    while not connection_file.exists():
        assert time.monotonic() < deadline, f"no connection file {connection_file}"
        time.sleep(0.1)
    client = BlockingKernelClient(connection_file=str(connection_file))
    client.load_connection_file()
    client.start_channels()
    try:
        client.wait_for_ready(timeout=KERNEL_TIMEOUT_S)
        msg_id = client.execute("import sys", user_expressions={"prefix": "sys.prefix"})
        while True:
            reply = client.get_shell_msg(timeout=KERNEL_TIMEOUT_S)
            if reply["parent_header"].get("msg_id") == msg_id:
                break
        assert reply["content"]["status"] == "ok", reply["content"]
        return reply["content"]["user_expressions"]["prefix"]["data"]["text/plain"]
    finally:
        client.stop_channels()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((HOST, 0))
        return sock.getsockname()[1]


class _Lab:
    """A JupyterLab server under test: ``request`` talks to its REST API with the token."""

    def __init__(self, process: subprocess.Popen, port: int, token: str, runtime: Path, log: Path):
        self.process, self.port, self.token = process, port, token
        self.runtime, self.log = runtime, log

    def request(self, method: str, path: str, body: dict | None = None, timeout: float = 10.0):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(
            f"http://{HOST}:{self.port}{path}",
            data=data,
            method=method,
            headers={"Authorization": f"token {self.token}", "Content-Type": "application/json"},
        )
        with urllib.request.urlopen(req, timeout=timeout) as response:
            text = response.read().decode()
            return response.status, (json.loads(text) if text else None)

    def output(self) -> str:
        return self.log.read_text(errors="replace")[-4000:]


def test_makefile_lab_target_runs_jupyter_lab_on_the_notebooks():
    makefile = (ROOT / "Makefile").read_text()
    recipe = re.search(r"^lab:.*\n((?:\t.*\n)+)", makefile, flags=re.MULTILINE)
    assert recipe, "the Makefile has a lab target"
    assert "$(BIN)/jupyter lab --notebook-dir=notebooks" in recipe.group(1)


@pytest.fixture()
def lab(tmp_path):
    port, token = _free_port(), secrets.token_hex(16)
    env = dict(os.environ)
    env.update(
        JUPYTER_CONFIG_DIR=str(tmp_path / "config"),  # no user configuration, nothing written there
        JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"),
        JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "workspaces"),
    )
    log = tmp_path / "lab.log"
    command = [
        sys.executable,
        "-m",
        "jupyter",
        "lab",
        "--no-browser",
        "--notebook-dir=notebooks",
        f"--ServerApp.ip={HOST}",
        f"--ServerApp.port={port}",
        "--ServerApp.port_retries=0",
        f"--IdentityProvider.token={token}",
        "--ServerApp.open_browser=False",
        "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
    ]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        command.append("--allow-root")  # containers and CI often run as root
    with log.open("w") as sink:
        process = subprocess.Popen(
            command, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=sink, stderr=sink
        )
    server = _Lab(process, port, token, tmp_path / "runtime", log)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if process.poll() is not None:
                pytest.fail(f"jupyter lab exited with {process.returncode}:\n{server.output()}")
            try:
                status, _ = server.request("GET", "/api/status", timeout=2.0)
                if status == 200:
                    break
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            if time.monotonic() > deadline:
                pytest.fail(
                    f"jupyter lab did not answer in {START_TIMEOUT_S:.0f} s:\n{server.output()}"
                )
            time.sleep(0.25)
        yield server
    finally:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)


def test_lab_lists_the_notebooks_and_starts_a_kernel(lab):
    status, info = lab.request("GET", "/api/status")
    assert status == 200 and "started" in info

    # every committed notebook is listed at the root, and opens as a notebook
    status, listing = lab.request("GET", "/api/contents")
    assert status == 200 and listing["type"] == "directory"
    listed = {item["name"] for item in listing["content"] if item["type"] == "notebook"}
    expected = {p.name for p in NOTEBOOKS.glob("*.ipynb")}
    assert expected and expected <= listed
    for name in sorted(expected):
        status, model = lab.request("GET", f"/api/contents/{name}?content=1")
        assert status == 200 and model["type"] == "notebook" and model["content"]["cells"]

    # the environment's own Python kernel is there and starts
    status, specs = lab.request("GET", "/api/kernelspecs")
    assert status == 200 and "python3" in specs["kernelspecs"]
    status, kernel = lab.request("POST", "/api/kernels", {"name": "python3"}, timeout=30.0)
    assert status == 201 and kernel["name"] == "python3"
    try:
        status, state = lab.request("GET", f"/api/kernels/{kernel['id']}")
        assert status == 200 and state["id"] == kernel["id"] and state["name"] == "python3"
        status, kernels = lab.request("GET", "/api/kernels")
        assert kernel["id"] in {k["id"] for k in kernels}
        # the kernel answers, and runs in this environment (JupyterLab's own clients talk to it
        # over a websocket; here jupyter_client speaks ZeroMQ through its connection file)
        prefix = ast.literal_eval(_kernel_prefix(lab.runtime / f"kernel-{kernel['id']}.json"))
        assert os.path.realpath(prefix) == os.path.realpath(sys.prefix)  # (a .venv may be a link)
        deadline = time.monotonic() + 10.0  # the server reads the kernel's status asynchronously
        while state["execution_state"] == "starting" and time.monotonic() < deadline:
            time.sleep(0.1)
            status, state = lab.request("GET", f"/api/kernels/{kernel['id']}")
        assert state["execution_state"] in ("idle", "busy"), state
    finally:
        status, _ = lab.request("DELETE", f"/api/kernels/{kernel['id']}", timeout=30.0)
    assert status == 204
    status, kernels = lab.request("GET", "/api/kernels")
    assert kernel["id"] not in {k["id"] for k in kernels}
