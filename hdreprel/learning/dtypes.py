"""The dtypes an update may run in, and which one this CPU runs fastest: torch is imported only
when that is asked, so that reading a config (``hdreprel plan``) loads no torch."""

from __future__ import annotations

UPDATE_DTYPES = ("float32", "bfloat16")


def native_bfloat16() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (Intel AMX tiles), where a
    bfloat16 update is the faster one (docs/benchmarks.md)."""
    import torch

    probe = getattr(torch.cpu, "_is_amx_tile_supported", None)
    return bool(probe()) if probe is not None else False
