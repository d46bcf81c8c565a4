"""Helpers that tests hand to strasnet's commands through Hydra (``+callbacks.x._target_=...``)."""
