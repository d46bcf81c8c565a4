"""A fit stopped by SIGTERM or SIGINT, and run folders of runs that failed on bad input.

Lightning stops a fit at the next step on SIGTERM (``SIGTERMException``) and turns SIGINT into
``sys.exit(1)``; :class:`Interruption` remembers which it was, so that the caller can write
``fit.json`` with ``"status": "interrupted"`` and exit 143 / 130 (docs/reliability.md).
:func:`removed_on_user_error`: a run that a user error stops before it wrote anything of its
own leaves no stub run folder behind.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import lightning as L
from lightning.pytorch.utilities.exceptions import SIGTERMException

from strasnet.errors import Interrupted, UserError

# What Hydra writes into a run folder before the task runs.
HYDRA_OWN = {".hydra", "train.log"}


class Interruption(L.Callback):
    """Records the signal that stopped the fit (``signum``; None while it runs)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def on_exception(self, trainer, pl_module, exception: BaseException) -> None:
        if isinstance(exception, SIGTERMException):
            self.signum = int(signal.SIGTERM)
        elif isinstance(exception, KeyboardInterrupt):
            self.signum = int(signal.SIGINT)


def is_fresh(folder: Path) -> bool:
    """Nothing in ``folder`` but what Hydra wrote for this run (or no folder)."""
    return not folder.exists() or all(p.name in HYDRA_OWN for p in folder.iterdir())


@contextmanager
def removed_on_user_error(folder: Path) -> Iterator[None]:
    """Remove ``folder`` if the block fails on a user error (or OSError: a full disk, a folder
    that cannot be written) and the folder held nothing but Hydra's files when it started."""
    fresh = is_fresh(folder)
    try:
        yield
    except (UserError, OSError):
        if fresh and folder.exists():
            for handler in logging.getLogger().handlers:  # train.log: closed before removal
                if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename).parent == folder:
                    handler.close()
            shutil.rmtree(folder, ignore_errors=True)
        raise


def write_json(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path``, written to a temporary name and renamed."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


# Errors of a single run's task, raised again by the caller once Hydra has returned (Hydra would
# print its own "Error executing job" line on top of the one-line message).
deferred: list[BaseException] = []


@contextmanager
def deferred_to_caller(single_run: bool) -> Iterator[None]:
    """In a single run (not a multirun job), keep a user error or interruption for the caller."""
    try:
        yield
    except (UserError, OSError, Interrupted) as e:
        if not single_run:
            raise
        deferred.append(e)
