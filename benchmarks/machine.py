"""The line each benchmark prints first: the CPU it ran on and the dtype its figures used.

Figures compare only within one sitting on one machine (some CPUs here have AMX units, where
bfloat16 updates are fast, and some do not), so every output says which machine it came from.
"""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The CPU's model name as the kernel reports it (``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine_line(dtype: str) -> str:
    """``machine: <CPU model>, <N> cores; dtype: <dtype>``."""
    return f"machine: {cpu_model()}, {os.cpu_count()} cores; dtype: {dtype}"


def update_dtypes() -> str:
    """What the update dtypes are here: ``auto`` resolves to bfloat16 only with AMX units."""
    from hdreprel.learning.dtypes import native_bfloat16

    amx = native_bfloat16()
    return (
        f"AMX {'yes' if amx else 'no'}, so --update-dtype auto = {'bfloat16' if amx else 'float32'}"
    )
