# @package _global_
# Search the learning rate with Hydra's Optuna sweeper (TPE), minimising the validation error that
# train(cfg) returns (optimized_metric):
#   python train.py hparams_search=optuna_lr                       # 20 trials, one at a time
#   python train.py hparams_search=optuna_lr hydra.sweeper.n_trials=50 hydra/launcher=joblib \
#       hydra.sweeper.n_jobs=4                                     # 4 trials in parallel per batch
# A failed trial (error.txt in its directory) returns +inf, so the study goes on; the best trial is
# in <sweep dir>/optimization_results.yaml, every trial in <sweep dir>/sweep_summary.csv.
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: val/err_mean_deg

hydra:
  mode: MULTIRUN
  sweeper:
    direction: minimize
    study_name: lr_${rep.name}_${data.name}
    storage: null             # e.g. sqlite:///optuna.db to keep the study across sweeps
    n_trials: 20
    n_jobs: 1                 # trials per batch (run in parallel with a parallel launcher)
    max_failure_rate: 1.0     # failed trials return +inf and never stop the study
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 5
    params:
      optim.lr: tag(log, interval(1.0e-5, 1.0e-2))
