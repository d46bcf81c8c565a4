# @package _global_
# bench_cpu with the tolerance t in units of each joint's k_s noise sigma: 0.49 sigma.
defaults: [/experiment/bench_cpu, _self_]

tolerance: 0.49
tolerance_unit: noise
