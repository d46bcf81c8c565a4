"""A robot's recordings into a dataset (``strasnet import``): the joint log and its mapping
(``log.py``), frame times, interpolation and gaps (``sync.py``), the delay between video and log
(``offset.py``), the manifest of sessions (``manifest.py``), sessions -> a dataset
(``importer.py``) and a generated recording to test all of it against truth (``synth.py``).
The contract they share is in ``docs/own-robot.md``."""
