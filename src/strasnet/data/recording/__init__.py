"""Recording sessions of a robot (a video, a joint log, a mapping, masks) and their import as a dataset."""
