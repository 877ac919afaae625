"""The LiMA policy: latent layout, latent bridge, Dreamer and Refiner, tokenizers, the trainer, the
asynchronous runtime and ``Policy``; the regression baseline beside it. Uses ``robots`` and ``recorder``.
"""

from robots.lazy_exports import lazy_exports

_PUBLIC = {
    "LimaConfig": "lima.configuration_lima",
    "preset": "lima.configuration_lima",
    "RegressionConfig": "lima.configuration_regression",
    "TrainConfig": "lima.train_config",
    "train": "lima.trainer",
    "load_model": "lima.checkpoint",
    "export_checkpoint": "lima.checkpoint",
    "Policy": "lima.policy",
    "load_policy": "lima.policy",
    "CheckpointMismatchError": "lima.errors",
    "CheckpointNotFoundError": "lima.errors",
    "LayoutError": "lima.errors",
}
__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
