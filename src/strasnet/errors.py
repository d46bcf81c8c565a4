"""The two kinds of error a user can cause, at the bottom of the floor plan.

:class:`UserError`: bad input (a file, a row, an option, a checkpoint); the CLI shows its message
on one line and exits 1 (``exit_code``), with no traceback unless ``STRASNET_DEBUG=1`` or
``--debug``. :class:`UsageError`: an option that cannot work (exit 2, like a bad flag).
Every other exception is a programming error and keeps its traceback. :class:`Interrupted`: a
SIGTERM or SIGINT that stopped a command cleanly (docs/reliability.md).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


class UserError(Exception):
    """Bad input; the message names the culprit and what would be valid."""

    exit_code = 1


class UsageError(UserError, ValueError):
    """An option value that cannot work (a size, a count, a seed); the message gives the limit."""

    exit_code = 2


class Interrupted(BaseException):
    """SIGTERM or SIGINT stopped a command after it cleaned up; exit 128 + the signal's number
    (143, 130). A BaseException, as KeyboardInterrupt: ``except Exception`` does not swallow it,
    and context managers that clean up on the way out (the dataset writer) still run."""

    def __init__(self, signum: int, message: str = ""):
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        name = signal.Signals(self.signum).name
        super().__init__(message or f"interrupted by {name}")


_handing_to_lightning = False


def _raise_interrupted(signum, frame) -> None:
    if not _handing_to_lightning:  # during a fit, Lightning's handler stops at the next step
        raise Interrupted(signum)


def raise_on_sigterm() -> None:
    """SIGTERM raises :class:`Interrupted` (as SIGINT raises KeyboardInterrupt), so that every
    command cleans up on the way out instead of dying where it stands."""
    signal.signal(signal.SIGTERM, _raise_interrupted)


# A SIGINT received during a fit, not yet acted on (see signals_to_lightning).
sigint_pending = [False]


def _defer_sigint(signum, frame) -> None:
    if sigint_pending[0]:  # a second Ctrl+C: stop where it stands
        raise KeyboardInterrupt
    sigint_pending[0] = True


@contextmanager
def signals_to_lightning() -> Iterator[None]:
    """While a Trainer runs: SIGTERM is Lightning's (it stops the loop at the next step, and
    keeps SLURM's auto-requeue); the handler above does nothing. SIGINT only sets
    :data:`sigint_pending`, which the fit's ``Interruption`` callback turns into a
    KeyboardInterrupt at the next batch boundary: raised wherever the signal happened to land
    (a ``__del__``, a garbage-collector callback), Python may print and swallow it, and the fit
    would run on; a second SIGINT stops at once."""
    global _handing_to_lightning
    saved, _handing_to_lightning = _handing_to_lightning, True
    main = threading.current_thread() is threading.main_thread()
    saved_int = signal.signal(signal.SIGINT, _defer_sigint) if main else None
    sigint_pending[0] = False
    try:
        yield
    finally:
        _handing_to_lightning = saved
        sigint_pending[0] = False
        if main:
            signal.signal(signal.SIGINT, saved_int)


class InputError(UserError, ValueError):
    """A file or folder that cannot serve (a dataset with one day for cross-validation, results
    with no rows); a ValueError too, as it was before strasnet had these classes."""
