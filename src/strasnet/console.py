"""What a run shows on the console: progress bars, tables and strasnet's own lines; its log
file (``<run>/train.log``, Hydra's job logging) keeps everything.

:func:`route_to_log` (called by the `strasnet` application) sends every warning into logging
(``logging.captureWarnings``) and Lightning's own lines into the root logger, where Hydra's job
logging writes them to the run's log file and to the console. The console handler carries
:class:`QuietConsole` (``conf/hydra/default.yaml``): it drops the warnings in
:data:`KNOWN_WARNINGS` and Lightning's INFO lines. `strasnet --verbose` (``STRASNET_VERBOSE=1``)
shows them on the console too.
"""

from __future__ import annotations

import logging
import os
import re
import sys

VERBOSE_ENV = "STRASNET_VERBOSE"

# Warnings known to be harmless here, by their message.
KNOWN_WARNINGS = {
    # Lightning calling a torch.utils._pytree API that torch deprecated
    "leafspec": r"`isinstance\(treespec, LeafSpec\)` is deprecated",
    # the frozen stages (rho, beta, the perceptual network) stay in eval mode on purpose
    "eval_mode": r"Found \d+ module\(s\) in eval mode at the start of training",
    # the model summary's size estimate under bf16 (the parameters' count is exact)
    "summary_bf16": r"Precision bf16-mixed is not supported by the model summary",
    # FreshKinematics splits its draws between workers itself (data/pairs.py): the length holds
    "iterable_len": r"Your `IterableDataset` has `__len__` defined",
}
_KNOWN = re.compile("|".join(f"(?:{p})" for p in KNOWN_WARNINGS.values()))
LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric")


def verbose() -> bool:
    return os.environ.get(VERBOSE_ENV, "") not in ("", "0")


def known_warning(message: str) -> bool:
    return _KNOWN.search(message) is not None


class QuietConsole(logging.Filter):
    """The console handler's filter: no known warning and no Lightning INFO line, unless verbose."""

    def filter(self, record: logging.LogRecord) -> bool:
        if verbose():
            return True
        if record.name == "py.warnings":
            return not known_warning(record.getMessage())
        if record.name.split(".")[0] == "lightning":
            return record.levelno >= logging.WARNING
        return True


_routing = False  # set by route_to_log: the `strasnet` application's process


def route_to_log() -> None:
    """Warnings into logging (the ``py.warnings`` logger) and Lightning's lines into the root
    logger. Until a Hydra job configures logging (its console and log file), the root logger
    writes to stderr through :class:`QuietConsole`. Idempotent."""
    global _routing
    _routing = True
    logging.captureWarnings(False)  # (re)install logging's showwarning over whatever replaced it
    logging.captureWarnings(True)
    root = logging.getLogger()
    if not root.handlers:
        handler = logging.StreamHandler()
        handler.addFilter(QuietConsole())
        root.addHandler(handler)
    if "lightning" in sys.modules:
        route_lightning()


def route_lightning() -> None:
    """In the `strasnet` application's process, Lightning's own stderr handlers go: its lines
    reach the root logger alone. Called again once Lightning is imported (tasks/registry.py)."""
    if not _routing:
        return
    for name in LIGHTNING_LOGGERS:
        logger = logging.getLogger(name)
        for h in [h for h in logger.handlers if isinstance(h, logging.StreamHandler)]:
            logger.removeHandler(h)
        logger.propagate = True
