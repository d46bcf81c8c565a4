# Machine-independent paths; put machine-specific ones in the git-ignored conf/local/.
root_dir: ${oc.env:STRASNET_ROOT,${strasnet.cwd:}}
data_dir: ${paths.root_dir}/data
log_dir: ${paths.root_dir}/logs
# The run's own folder: checkpoints, TensorBoard files, results.
output_dir: ${hydra:runtime.output_dir}
