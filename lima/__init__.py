"""The LiMA policy: latent layout, latent bridge, Dreamer and Refiner, tokenizers, the trainer, the
asynchronous runtime and ``Policy``; the regression baseline beside it. Uses ``robots`` and ``recorder``.
"""

_PUBLIC = {
    "LimaConfig": "lima.configuration_lima",
    "preset": "lima.configuration_lima",
    "RegressionConfig": "lima.configuration_regression",
    "TrainConfig": "lima.train_config",
    "train": "lima.trainer",
    "load_model": "lima.checkpoint",
    "Policy": "lima.policy",
    "load_policy": "lima.policy",
    "CheckpointMismatchError": "lima.errors",
    "CheckpointNotFoundError": "lima.errors",
    "LayoutError": "lima.errors",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    """The public names, imported on first use (so importing one module does not load them all)."""
    import importlib

    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)


def __dir__() -> list[str]:
    return sorted(__all__)
