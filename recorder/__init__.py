"""Crash-safe HDF5 episode files: writing, inspection, recovery, collection, LeRobotDataset export and
the training-side reader.
"""

from robots.lazy_exports import lazy_exports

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

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
