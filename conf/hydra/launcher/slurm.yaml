# rotlearn's SLURM defaults on top of hydra-submitit-launcher's submitit_slurm: one trial per job,
# one GPU, 8 CPU cores, 32 GB, 12 hours. Every key can be overridden, e.g.
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu hydra.launcher.timeout_min=240 \
#       trainer=gpu rep=quat,6D,A seed=0,1,2
# Multi-GPU DDP per trial: hydra.launcher.gpus_per_node=4 hydra.launcher.tasks_per_node=4 trainer=ddp
# trainer.devices=4 (Lightning picks up SLURM's environment). Logs: <sweep dir>/.submitit/<job id>/.
defaults:
  - submitit_slurm

partition: null             # the SLURM partition (null: the cluster's default)
account: null
qos: null
timeout_min: 720            # wall-clock limit per trial, minutes
nodes: 1
gpus_per_node: 1
tasks_per_node: 1           # = trainer.devices for DDP inside a job
cpus_per_task: 8            # data loading workers + the main process
mem_gb: 32
constraint: null            # e.g. a GPU type, "a100"
array_parallelism: 64       # trials running at once
max_num_timeout: 0          # resubmissions after a timeout (resume then needs ckpt_path=last)
setup: null                 # shell lines run before the job, e.g. ["module load cuda/12.4"]
additional_parameters: {}   # other sbatch options, e.g. {mail-type: END}
