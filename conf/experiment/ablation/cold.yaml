# @package _global_
# bench_cpu with ours' psi from the trunk's weights, with the stage's own L_a weight and schedule.
defaults: [/experiment/bench_cpu, _self_]

protocol:
  ours: []
  ours_init: null
