"""Where the project's configuration lives (``conf/`` at the repository root)."""

import os
from pathlib import Path

# The package is installed editable from the repository (``make install``), so ``conf/`` sits two
# levels above ``src/strasnet``. STRASNET_CONF points elsewhere for other layouts.
CONF_DIR = Path(os.environ.get("STRASNET_CONF", Path(__file__).resolve().parents[2] / "conf"))
