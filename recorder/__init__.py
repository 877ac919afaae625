"""Crash-safe HDF5 episode files: writing, inspection, recovery, collection, LeRobotDataset export and
the training-side reader.
"""

_PUBLIC = {
    "EpisodeWriter": "recorder.episode_writer",
    "EpisodeMeta": "recorder.episode_writer",
    "RecorderConfig": "recorder.episode_writer",
    "inspect_episode": "recorder.episode_file",
    "load_episode": "recorder.episode_file",
    "recover_directory": "recorder.episode_file",
    "collect_episodes": "recorder.episode_collection",
    "EpisodeDataset": "recorder.dataset",
    "WindowConfig": "recorder.dataset",
    "export_lerobot": "recorder.lerobot_export",
    "EpisodeFormatError": "recorder.errors",
    "EpisodeNotFoundError": "recorder.errors",
    "RecorderError": "recorder.errors",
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
