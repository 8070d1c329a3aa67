# The symmetric-matrix representation A (Peretroukhin et al. 2020): rotation = min-eigenvector.
# rep.solver: auto (default): the closed-form 4x4 solver with an exact eigh fallback (C kernel on CPU,
#   torch ops on GPU), except CPU batches < 512 without the kernel, which take eigh (the fastest there);
#   fast: the closed-form solver at every batch size; eigh: torch.linalg.eigh.
# rep.gap_eps_rel: the backward's eigengap guard, eps = gap_eps_rel * ||A||_F (Frobenius norm).
# rep.concentration: linear (default, the paper's 10 outputs) or log (11 outputs: A's direction and the log of
#   its scale; for likelihood training, docs/belief.md).
# Options and defaults: rotlearn/config_schema.py ARep.
defaults:
  - /schema/rep/A@_here_
  - _self_
