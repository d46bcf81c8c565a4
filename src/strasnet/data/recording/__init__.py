"""A robot's recordings into a dataset (``strasnet import``): the joint log and its mapping
(``log.py``), frame times, interpolation and gaps (``sync.py``), the delay between video and log
(``offset.py``, called through ``search.py``), the manifest of sessions (``manifest.py``), masks and
backgrounds (``assets.py``), sessions -> a dataset (``importer.py``), and a generated recording to
test all of it against truth (``synth.py``, ``synth_log.py``). The formats are in
``docs/own-robot.md`` and ``docs/recordings.md``."""
