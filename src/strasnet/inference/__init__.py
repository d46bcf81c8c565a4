"""Inference products of a trained regressor: the self-contained model file (``model_file``)."""
