"""rotlearn: deep learning of 3D rotations with uncertainty.

The symmetric-matrix representation A of SO(3) (Peretroukhin et al., RSS 2020), its baselines,
the matrix Fisher belief, losses, data modules and OOD methods, wired into a Lightning + Hydra
experiment framework.
"""
from rotlearn.representations import (
    REPRESENTATIONS,
    BeliefRepresentation,
    Representation,
    belief_representations,
    build_representation,
)

__version__ = "0.1.0"
__all__ = ["REPRESENTATIONS", "BeliefRepresentation", "Representation", "belief_representations",
           "build_representation", "__version__"]
