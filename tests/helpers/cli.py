"""`strasnet ARGS` run in the test's process through the real entry point (``strasnet.cli.main``:
one-line errors, exit codes), its output captured."""

from __future__ import annotations

import contextlib
import io
import signal
import sys

from strasnet.cli import main


def strasnet(*args: str) -> tuple[int, str]:
    """`strasnet ARGS` in this process: (exit code, stdout + stderr)."""
    out, err = io.StringIO(), io.StringIO()
    argv, sys.argv = sys.argv, ["strasnet", *args]
    sigterm = signal.getsignal(signal.SIGTERM)  # main() installs its own
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = argv
        signal.signal(signal.SIGTERM, sigterm)
    return code, out.getvalue() + err.getvalue()
