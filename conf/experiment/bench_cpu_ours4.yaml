# @package _global_
# bench_cpu with a fourth epoch for ours' fit (trainer.max_epochs=4 in protocol.ours): in every
# seed of reports/bench-accuracy.md ours' label-free criteria (val/select, mse_ks) still fell at
# its third and last epoch, so does one more epoch on top of BSupSoftK_s's psi help, by the
# label-free mse_ks first and then on the test? Every other stage is bench_cpu's (the baselines'
# own extra epochs on L_a alone made the left worse: docs/networks.md, "Ours from BSupSoftK_s");
# its seed folders are copies of bench-accuracy's with ours fitted again (`--rerun ours`).
defaults:
  - bench_cpu

protocol:
  ours: [stage.task.alpha_a=2.5, trainer.max_epochs=4]
