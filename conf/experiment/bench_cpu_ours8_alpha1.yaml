# @package _global_
# bench_cpu_ours8 with L_a weighed 1 instead of 2.5 in ours' eight epochs (bench_cpu's setting
# since, 2026-12-24): in bench_cpu_ours8's eight epochs (reports/bench-accuracy-ours8.md) the right
# instrument's validation error fell to the last epoch while the left's rose after the fourth, as
# a psi that follows k_s's larger left noise does; with three epochs (experiment=bench_cpu_alpha1)
# L_a weighed 1 helped left t but its first epochs were worse, while phi was still poor. Does a
# lighter L_a over eight epochs keep the left? Chosen, or not, by the label-free mse_ks at the
# chosen checkpoint against bench_cpu_ours8's; its seed folders were copies of bench-accuracy's
# (then bench_cpu_ours8's) with ours fitted again (`--rerun ours`).
defaults:
  - bench_cpu_ours8

protocol:
  ours: [stage.task.alpha_a=1.0, trainer.max_epochs=8, stage.task.select=loss_r_frozen0]
