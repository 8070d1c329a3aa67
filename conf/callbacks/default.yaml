model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best-{epoch:03d}
  monitor: val/err_mean_deg
  mode: min
  save_top_k: 1
  save_last: true
  auto_insert_metric_name: false
epoch_history:
  _target_: rotlearn.callbacks.EpochHistory
  path: ${paths.output_dir}/history.csv
