"""One training folder from several recording folders, without copying or touching a recorded file.

Recording runs go to separate folders (parallel processes, sessions on different days, corrections
recorded by ``lima takeover``), while training reads one folder of ``episode_NNNNNN.h5``. Collecting
hard-links the finished episodes into a new folder under fresh consecutive names, so nothing is copied
and no recorded byte can change; on a file system without hard links it copies and says so. Each file
is validated first (``inspect_episode``), and with ``successful_only`` the episodes recorded with
``success=False`` are left out and counted, never silently dropped.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from recorder import schema
from recorder.episode_file import inspect_episode
from recorder.errors import EpisodeNotFoundError

MANIFEST = "collected_from.json"


@dataclass
class Collection:
    """What ``collect_episodes`` did: each new name with its source, and what it left out and why."""

    out: Path
    linked: list[tuple[str, str]] = field(default_factory=list)  # (new name, source path)
    skipped_unsuccessful: list[str] = field(default_factory=list)
    copied: bool = False  # True where hard links were impossible and the files were copied

    def format(self) -> str:
        how = "copied" if self.copied else "hard-linked"
        lines = [f"{len(self.linked)} episodes {how} into {self.out}"]
        if self.skipped_unsuccessful:
            lines.append(f"left out {len(self.skipped_unsuccessful)} recorded with success=False:")
            lines += [f"  {p}" for p in self.skipped_unsuccessful]
        return "\n".join(lines)


def _episode_files(source: Path) -> list[Path]:
    if source.is_file():
        return [source]
    if not source.is_dir():
        raise EpisodeNotFoundError(f"{source}: no such episode folder or file")
    files = sorted(source.glob(f"episode_*{schema.FINAL_SUFFIX}"))
    if not files:
        raise EpisodeNotFoundError(f"{source}: no finished episodes (episode_*{schema.FINAL_SUFFIX})")
    return files


def collect_episodes(sources: list[str | Path], out: str | Path, successful_only: bool = False) -> Collection:
    """Link every finished episode of ``sources`` (folders or files, in the order given) into ``out``.

    ``out`` must not hold episodes already: a collection is made once, in one go, so its names say
    where each file came from (``collected_from.json``). Raises ``FileExistsError`` otherwise, and
    ``EpisodeFormatError`` (before linking anything) for a file that does not validate.
    """
    out = Path(out)
    if out.is_dir() and any(out.glob("episode_*")):
        raise FileExistsError(f"{out}: already holds episodes; collect into a new folder")
    files = [f for s in sources for f in _episode_files(Path(s))]
    summaries = [inspect_episode(f) for f in files]  # every file validated before anything is linked
    out.mkdir(parents=True, exist_ok=True)
    result = Collection(out=out)
    for f, s in zip(files, summaries, strict=True):
        if successful_only and not s.success:
            result.skipped_unsuccessful.append(str(f))
            continue
        name = f"episode_{len(result.linked):06d}{schema.FINAL_SUFFIX}"
        try:
            os.link(f, out / name)
        except OSError:  # another file system, or no hard links: a full copy (metadata kept)
            shutil.copy2(f, out / name)
            result.copied = True
        result.linked.append((name, str(f.resolve())))
    manifest = {
        "sources": [str(Path(s).resolve()) for s in sources],
        "successful_only": successful_only,
        "episodes": dict(result.linked),
        "left_out_unsuccessful": result.skipped_unsuccessful,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return result
