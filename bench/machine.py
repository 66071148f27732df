"""One line describing the machine a benchmark ran on (CPU model, cores, OS, load)."""
from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, or what platform knows."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine() or "?"


def describe_machine() -> str:
    """E.g. 'Intel(R) Xeon(R) Processor, 2 cpus, Linux 6.1, load 0.8' (load: 1-minute average)."""
    return (f"{cpu_model()}, {os.cpu_count()} cpus, {platform.system()} {platform.release()}, "
            f"load {os.getloadavg()[0]:.1f}")
