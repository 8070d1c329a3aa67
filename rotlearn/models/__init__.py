"""Networks, registered under the options of the ``model`` config group."""
from rotlearn.models import (
    cnn,  # noqa: F401  (registers "cnn")
    pointnet,  # noqa: F401  (registers "pointnet")
    resnet,  # noqa: F401  (registers "resnet")
)
from rotlearn.models.registry import MODELS, build_model, with_versioned_options

__all__ = ["MODELS", "build_model", "with_versioned_options"]
