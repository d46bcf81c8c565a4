# Root configuration of `strasnet test`: the fit configuration with its own task name, so that
# test runs land in logs/test/.
defaults:
  - config
  - _self_

task_name: test
