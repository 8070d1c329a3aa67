# Synthetic Wahba problems (NOTES.md 4.1): fresh training data every epoch.
name: synthetic
phi_max: 180.0              # maximum rotation angle, degrees, (0, 180]
sigma: 0.01                 # noise std; or [lo, hi] drawn log-uniformly per problem
rotations_per_batch: 100
matches_per_rotation: 100
batches_per_epoch: 5
n_val: 100
n_test: 100
eval_batch_size: 100
corrupt_fraction: 0.0        # OOD study: fraction of test problems redrawn with corrupt_sigma
corrupt_sigma: 0.2
seed: ${seed}
