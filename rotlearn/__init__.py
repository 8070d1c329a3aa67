"""rotlearn: deep learning of 3D rotations with uncertainty.

The symmetric-matrix representation A of SO(3) (Peretroukhin et al., RSS 2020), its baselines,
the matrix Fisher belief, losses, data modules and OOD methods, wired into a Lightning + Hydra
experiment framework.

Importing the package loads nothing: the representations' names below are imported from
:mod:`rotlearn.representations` on first use (PEP 562), so ``import rotlearn.so3`` or
``import rotlearn.nn`` costs torch and no more (no Lightning, Hydra or OmegaConf). ``rotlearn.load(ckpt_path)``
(:func:`rotlearn.predict.load`: a trained model's predictor, ``.predict(inputs)``) loads the framework on first use.
"""
import importlib

__version__ = "0.1.0"
__all__ = ["REPRESENTATIONS", "BeliefRepresentation", "Representation", "belief_representations",
           "build_representation", "load", "__version__"]


def __getattr__(name: str):
    if name == "load":
        return importlib.import_module("rotlearn.predict").load
    if name in __all__:
        return getattr(importlib.import_module("rotlearn.representations"), name)
    raise AttributeError(f"module 'rotlearn' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
