# `python eval.py ckpt_path=PATH [data=... data.corrupt_fraction=... ood=dt|ae|all ood.q=...]`.
# Without data=..., the data config of the checkpoint's training run is used (its config.yaml),
# with any data.* overrides given here on top.
defaults:
  - _self_
  - model: null            # the network comes from the checkpoint; before data, whose image configs set it
  - data: synthetic
  - ood: dt
  - paths: default

task_name: eval
ckpt_path: ???
device: auto               # auto | cpu | cuda
seed: 0
plots: true
belief_plots: 4            # beliefs.png: the beliefs of the first n test samples (belief reps; 0: none)
calibrate: none            # none | temperature: fit the belief's concentration scale on the validation split
eval_grid: null            # rep=ipdf: the evaluation grid's level (72 * 8^level points) instead of the checkpoint's
                           # rep.eval_grid (scripts/grid_error.py tells whether a finer one changes the result)

hydra:
  run:
    dir: outputs/eval/runs/${now:%Y-%m-%d_%H-%M-%S}_${data.name}_${ood.name}
  sweep:
    dir: outputs/eval/multiruns/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: eval               # the log: eval.log (the task function lives in rotlearn/cli.py)
    chdir: false
