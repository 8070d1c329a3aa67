# Distributed data parallel on CPU processes (gloo): for testing DDP without GPUs.
defaults:
  - default
accelerator: cpu
strategy: ddp
devices: 2
