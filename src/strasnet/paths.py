"""Where the project's configuration lives (``conf/`` at the repository root), the
``${strasnet.cwd:}`` resolver of ``conf/paths/default.yaml``, and writing a file so that it is
either whole or as it was (:func:`write_atomically`)."""

import os
import uuid
from pathlib import Path
from typing import Callable

from omegaconf import OmegaConf

# The package is installed editable from the repository (``make install``), so ``conf/`` sits two
# levels above ``src/strasnet``. STRASNET_CONF points elsewhere for other layouts.
CONF_DIR = Path(os.environ.get("STRASNET_CONF", Path(__file__).resolve().parents[2] / "conf"))

# The folder the command runs in (Hydra's runtime.cwd with hydra.job.chdir=false), resolvable
# where ${hydra:runtime.cwd} is not: a multirun's launcher makes hydra.sweep.dir before Hydra's
# config is set, so `strasnet fit -m` / `strasnet cv` failed there with the default paths.
# Temporary files of write_atomically: ".<name>.tmp-<pid>-<hex>" beside the file.
TMP_MARK = ".tmp-"


def write_atomically(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` fills a hidden temporary file beside ``path``, which is flushed to disk and
    renamed over ``path``: a failed or killed write leaves ``path`` as it was (and, unless killed
    with SIGKILL, no temporary file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


if not OmegaConf.has_resolver("strasnet.cwd"):
    OmegaConf.register_new_resolver("strasnet.cwd", os.getcwd, use_cache=False)
