"""A robot's recordings (a video and a joint log on their own clocks) read into a dataset."""
