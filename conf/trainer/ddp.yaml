# Distributed data parallel on GPUs (multi-node through Lightning's usual environment variables).
defaults:
  - default
accelerator: gpu
strategy: ddp
devices: -1
sync_batchnorm: true
