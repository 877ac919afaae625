"""A short description of the machine a benchmark or an evaluation ran on, for its results file."""

from __future__ import annotations

import os
import platform
from importlib import metadata


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def describe() -> dict[str, str | int]:
    info: dict[str, str | int] = {
        "cpu": cpu_model(),
        "logical_cpus": os.cpu_count() or 0,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    for pkg in ("mujoco", "numpy", "torch"):
        try:
            info[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return info


def summary() -> str:
    """One line: CPU, logical CPUs, GPU (if torch sees one), Python (an evaluation report's ``machine``)."""
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{cpu_model()}, {os.cpu_count()} logical CPUs, {gpu}, Python {platform.python_version()}"
