"""What the sweep and cross-validation summaries share: the job folders of a Hydra multirun,
override strings, and :class:`MultirunSummary`, the Hydra callback base that writes a summary
(and its figure) once every job of a multirun has returned."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("strasnet")


def job_dirs(multirun_dir: str | Path) -> list[Path]:
    """The job folders of a multirun (those Hydra wrote a ``.hydra/`` into), in job order."""
    root = Path(multirun_dir)
    jobs = [p for p in root.iterdir() if p.is_dir() and (p / ".hydra").is_dir()] if root.is_dir() else []
    return sorted(jobs, key=lambda p: (0, int(p.name), "") if p.name.isdigit() else (1, 0, p.name))


def split_override(override: str) -> tuple[str, str]:
    """``key=value`` -> (key, value), the key without Hydra's ``+`` / ``~`` prefixes."""
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


def override_key(override: str) -> str:
    return split_override(override)[0]


def multirun_dir_of(config: DictConfig) -> Path | None:
    """The multirun folder (``hydra.sweep.dir``) of a Hydra config, or None."""
    try:
        value = OmegaConf.select(config, "hydra.sweep.dir")
    except Exception:  # an interpolation that cannot resolve here
        return None
    return Path(str(value)) if value else None


class MultirunSummary(Callback):
    """A Hydra callback that writes a summary of a finished multirun (and its figure).

    Subclasses name the writer (``root -> summary or None`` when the multirun is not theirs),
    the figure and the file the log points to. A failing summary never fails the finished jobs.
    """

    what = "multirun summary"
    summary_file = ""

    def __init__(self, figure: bool = True):
        self.figure = figure

    def write(self, root: Path) -> dict | None:
        raise NotImplementedError

    def draw(self, summary: dict, root: Path) -> None:
        raise NotImplementedError

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        root = multirun_dir_of(config)
        if root is None or not root.is_dir():
            return
        try:
            summary = self.write(root)
            if summary is None:
                return
            log.info("%s: %s", self.what, root / self.summary_file)
            if self.figure:
                self.draw(summary, root)
        except Exception as e:  # never turn finished jobs into a failed command
            log.warning("%s of %s failed: %s", self.what, root, e)
