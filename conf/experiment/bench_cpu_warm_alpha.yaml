# @package _global_
# bench_cpu_warm with L_a's weight in ours' fit lowered from 10 to 2.5 (stage.task.alpha_a): ours
# starts from BSupSoftK_s's chosen psi, which has already fitted k_s, so its 3 epochs lean on L_r
# rather than on more of L_a, whose further epochs memorise the left instrument's k_s noise
# (reports/bench-accuracy-warm.md: left t 2.37 mm warm against 2.12 cold; docs/networks.md,
# "Ours from BSupSoftK_s"). The baselines, the oracle and every other stage are bench_cpu's.
# reports/bench-accuracy-warm-alpha.md, seeds 0 and 1: ours ahead of both baselines on every column.
# Since then bench_cpu's own default: this experiment composes to bench_cpu.
defaults:
  - bench_cpu_warm

protocol:
  ours: [stage.task.alpha_a=2.5]
