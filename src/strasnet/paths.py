"""Where the project's configuration lives (``conf/`` at the repository root), the
``${strasnet.cwd:}`` resolver of ``conf/paths/default.yaml``, and writing a file so that it is
either whole or as it was (:func:`write_atomically`)."""

import os
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Mapping

from omegaconf import OmegaConf

# The package is installed editable from the repository (``make install``), so ``conf/`` sits two
# levels above ``src/strasnet``. STRASNET_CONF points elsewhere for other layouts.
CONF_DIR = Path(os.environ.get("STRASNET_CONF", Path(__file__).resolve().parents[2] / "conf"))

# The folder the command runs in (Hydra's runtime.cwd with hydra.job.chdir=false), resolvable
# where ${hydra:runtime.cwd} is not: a multirun's launcher makes hydra.sweep.dir before Hydra's
# config is set, so `strasnet fit -m` / `strasnet cv` failed there with the default paths.
# Temporary files of write_atomically: ".<name>.tmp-<pid>-<hex>" beside the file.
TMP_MARK = ".tmp-"


def temporary_sibling(path: str | os.PathLike, suffix: str = "") -> Path:
    """A hidden name beside ``path`` for writing it before it appears:
    ``.<name>.tmp-<pid>-<hex><suffix>`` (the pid tells a stale one from a live writer's)."""
    path = Path(path)
    return path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")


@contextmanager
def atomic_file(path: str | os.PathLike, keep_suffix: bool = False) -> Iterator[Path]:
    """The temporary file behind :func:`write_atomically`, for writers that stream (a video):
    the ``with`` body fills the yielded hidden path beside ``path``; on a clean exit it is flushed
    to disk and renamed over ``path``, on an exception removed. ``keep_suffix`` ends the
    temporary name with ``path``'s suffix (for libraries that choose a format by extension)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path, path.suffix if keep_suffix else "")
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomically(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` fills a hidden temporary file beside ``path``, which is flushed to disk and
    renamed over ``path``: a failed or killed write leaves ``path`` as it was (and, unless killed
    with SIGKILL, no temporary file)."""
    with atomic_file(path) as tmp:
        write(tmp)
    return Path(path)


def write_texts(texts: Mapping[str | os.PathLike, str]) -> list[Path]:
    """Each ``path: text`` of ``texts`` written with :func:`write_atomically` (its folder made if
    needed), in order: a report's JSON and Markdown. Returns the paths."""
    paths = []
    for path, text in texts.items():
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        paths.append(write_atomically(path, lambda tmp, text=text: tmp.write_text(text)))
    return paths

if not OmegaConf.has_resolver("strasnet.cwd"):
    OmegaConf.register_new_resolver("strasnet.cwd", os.getcwd, use_cache=False)
