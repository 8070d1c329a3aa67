# The matrix Fisher belief (Mohlin, Sullivan & Bianchi, NeurIPS 2020): the network outputs F (3x3,
# row-major), p(R) ∝ exp(tr(F^T R)); the rotation is the special orthogonalisation of F (as rep=svd9),
# computed as the min-eigenvector of a 4x4 matrix by the A layer (rep.solver, rep.gap_eps_rel as for
# rep=A; rep.concentration=log adds a log-scale output for the concentration). Train the belief with
# loss=nll. Options and defaults: rotlearn/config_schema.py FisherRep.
defaults:
  - /schema/rep/fisher@_here_
  - _self_
