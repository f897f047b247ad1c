"""Example data shipped with jointsom (as scikit-learn ships its small
datasets): one short take, so that the whole-take workflow runs on a fresh
machine (``jointsom demo``). Its licence is in ``LICENSE.md`` beside it."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["example_take"]


def example_take() -> Path:
    """Path of the bundled take: CMU subject 03, trial 01 (walking on uneven
    terrain), 215 frames at 60 fps, on a Character Creator rig of 100 joints."""
    return Path(str(resources.files(__name__) / "cmu_03_01_cc.bvh"))
