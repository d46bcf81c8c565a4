"""Where the project's configuration lives (``conf/`` at the repository root), and the
``${strasnet.cwd:}`` resolver of ``conf/paths/default.yaml``."""

import os
from pathlib import Path

from omegaconf import OmegaConf

# The package is installed editable from the repository (``make install``), so ``conf/`` sits two
# levels above ``src/strasnet``. STRASNET_CONF points elsewhere for other layouts.
CONF_DIR = Path(os.environ.get("STRASNET_CONF", Path(__file__).resolve().parents[2] / "conf"))

# The folder the command runs in (Hydra's runtime.cwd with hydra.job.chdir=false), resolvable
# where ${hydra:runtime.cwd} is not: a multirun's launcher makes hydra.sweep.dir before Hydra's
# config is set, so `strasnet fit -m` / `strasnet cv` failed there with the default paths.
if not OmegaConf.has_resolver("strasnet.cwd"):
    OmegaConf.register_new_resolver("strasnet.cwd", os.getcwd, use_cache=False)
