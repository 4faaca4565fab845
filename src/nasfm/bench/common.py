"""What the benchmarks share: the machine's load average, and the figures written out as JSON."""

from __future__ import annotations

import json
import os
from typing import Any

__all__ = ["load_average", "print_load_and_save"]


def load_average() -> float:
    """The machine's load average over the last minute (NaN where the system has none)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def print_load_and_save(result: dict[str, Any], json_path: str | None) -> None:
    """Print ``result``'s load averages before and after; write it to ``json_path`` if given."""
    print(f"load average before/after: {result['load_before']:.2f} / {result['load_after']:.2f}")
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)
