# Where a run writes: Hydra's run directory (outputs/<task_name>/...).
output_dir: ${hydra:runtime.output_dir}
