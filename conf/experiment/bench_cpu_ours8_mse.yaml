# @package _global_
# bench_cpu with eight epochs in ours' fit, its checkpoint chosen by the label-free mse_ks (k_hat
# against k_s on the validation split) instead of val/select: with a fourth epoch
# (experiment=bench_cpu_ours4) ours' criteria still fell at its last epoch, and with eight chosen
# by val/select (seed 0, 2026-12-24) val/select fell at every epoch while mse_ks turned after the
# fourth: select, which falls with phi's L_r, chose the eighth. The baselines' val/select and
# mse_ks choose the same epoch in every seed of reports/bench-accuracy.md (their last), so ours
# alone is fitted again. Chosen, or not, by mse_ks at the chosen epoch against the three- and
# four-epoch fits, then read on the test split; its seed folders are copies of bench-accuracy's
# with ours fitted again (`--rerun ours`).
defaults:
  - bench_cpu

protocol:
  ours: [stage.task.alpha_a=2.5, trainer.max_epochs=8, stage.task.select=mse_ks]
