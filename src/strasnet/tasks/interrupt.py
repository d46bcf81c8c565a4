"""A fit stopped by SIGTERM or SIGINT, and run folders of runs that failed on bad input.

Lightning stops a fit at the next step on SIGTERM (``SIGTERMException``); a SIGINT is held
until the next batch boundary (``errors.signals_to_lightning``), where :class:`Interruption`
raises the KeyboardInterrupt that Lightning turns into ``sys.exit(1)``. It remembers which it
was, so that the caller can write ``fit.json`` with ``"status": "interrupted"`` and exit 143 / 130
(docs/reliability.md).
:func:`user_errors_of_run`: a run that a user error stops before it wrote anything of its own
leaves no stub run folder behind, and its error reaches the CLI as one line.
"""

from __future__ import annotations

import logging
import shutil
import signal
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import lightning as L
from hydra.errors import InstantiationException
from lightning.pytorch.utilities.exceptions import SIGTERMException

from strasnet.errors import Interrupted, UsageError, UserError, sigint_pending

# What Hydra writes into a run folder before the task runs.
HYDRA_OWN = {".hydra", "train.log"}
# Whether the current run's training began (its folder is then kept whatever happens).
training_started = [False]


class Interruption(L.Callback):
    """Records the signal that stopped the fit (``signum``; None while it runs)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def on_train_start(self, trainer, pl_module) -> None:
        training_started[0] = True  # from here on, the run folder holds the run's work

    def _stop_on_sigint(self, *_) -> None:
        if sigint_pending[0]:  # set by the SIGINT handler of signals_to_lightning
            raise KeyboardInterrupt

    on_train_batch_start = on_train_batch_end = on_validation_batch_start = _stop_on_sigint

    def on_exception(self, trainer, pl_module, exception: BaseException) -> None:
        if isinstance(exception, SIGTERMException):
            self.signum = int(signal.SIGTERM)
        elif isinstance(exception, KeyboardInterrupt):
            self.signum = int(signal.SIGINT)

    def error(self, step: int, run_dir: Path, in_process: bool = False) -> Interrupted:
        """What the command stops with: the signal, the step reached and how to continue (a stage
        of a multi-stage job: its job is run again)."""
        name = signal.Signals(self.signum).name
        how = "" if in_process else f"; continue with `strasnet fit <same arguments> resume={run_dir}`"
        return Interrupted(self.signum, f"fit interrupted by {name} at step {step}; {run_dir / 'fit.json'} says "
                           f"where{how}")


def is_fresh(folder: Path) -> bool:
    """Nothing in ``folder`` but what Hydra wrote for this run (or no folder)."""
    return not folder.exists() or all(p.name in HYDRA_OWN for p in folder.iterdir())


def as_user_error(e: BaseException) -> BaseException | None:
    """``e`` if a user caused it (a :class:`UserError`, an OSError, an interruption), a
    :class:`UsageError` for an option that a constructor refused through Hydra's instantiate
    (``data.batch_size=0``), else None (a programming error)."""
    if isinstance(e, (UserError, OSError, Interrupted)):
        return e
    if isinstance(e, InstantiationException) and isinstance(e.__cause__, (ValueError, UserError)):
        key = next((ln.split(":", 1)[1].strip() for ln in str(e).splitlines() if ln.startswith("full_key:")), "")
        return UsageError(f"{key}: {e.__cause__}" if key else str(e.__cause__))
    return None


@contextmanager
def user_errors_of_run(folder: Path) -> Iterator[None]:
    """Around the task of a Hydra run: on a user error before training began, remove ``folder``
    if it held nothing but Hydra's files when the run started (no stub run folder; a full disk
    after some epochs keeps the folder and what it holds), and raise the error as one a user
    caused (:func:`as_user_error`); any other exception passes unchanged."""
    fresh, training_started[0] = is_fresh(folder), False
    try:
        yield
    except BaseException as e:
        err = as_user_error(e)
        if err is None:
            raise
        if fresh and not training_started[0] and folder.exists() and not isinstance(err, Interrupted):
            for handler in logging.getLogger().handlers:  # train.log: closed before removal
                if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename).parent == folder:
                    handler.close()
            shutil.rmtree(folder, ignore_errors=True)
        if err is e:
            raise
        else:
            raise err from e


