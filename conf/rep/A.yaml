# The symmetric-matrix representation A (Peretroukhin et al. 2020): rotation = min-eigenvector.
name: A
solver: fast               # fast (closed-form 4x4 solver, exact eigh fallback) | eigh (torch.linalg.eigh)
gap_eps_rel: 1.0e-6        # eigengap guard of the backward pass (relative to max |eigenvalue|)
