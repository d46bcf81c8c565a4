"""The benchmarks, run as `strasnet bench accuracy|ceiling|speed|train-step|uncertainty|criteria|mask-leak`
(``strasnet.cli.bench``): the method's accuracy (Table II on a fixed semi-synthetic dataset, its
ceiling, the uncertainty scores, the checkpoint criteria, beta's hole masks) and strasnet's own
speed. A leaf: no product module imports it.
"""
