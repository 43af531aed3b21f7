"""Run the ``engage`` command for a test: in this process (fast) or as a real subprocess.

Starting an interpreter costs several seconds (torch, BoTorch); most tests only need
:func:`engage.cli.main.main`'s exit status and output, so they run it in-process. Each CLI test
module keeps at least one ``in_process=False`` call, which goes through the console entry for real.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import warnings

from engage.cli.main import main


def run_cli(*args: object, in_process: bool = True) -> subprocess.CompletedProcess:
    """``engage ARGS``: its exit status, standard output and standard error."""
    argv = [str(a) for a in args]
    if not in_process:
        env = os.environ | {"PYTHONWARNINGS": "ignore"}
        command = [sys.executable, "-m", "engage.cli.main", *argv]
        return subprocess.run(command, capture_output=True, text=True, env=env)
    out, err = io.StringIO(), io.StringIO()
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")
        code = main(argv)
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())
