"""The package's data files (robots, precomputed modules, tables), read through importlib.resources.

Everything the library and the notebooks read lives in ``course_lib/data`` and ships in the wheel:

``robots/*.toml``           the robot files (:func:`course_lib.load_robot`)
``derived/``                the generated dynamics modules of the 6-joint robots and ``summary.json``
``stc/seed_table.csv``      Son's self-tuning-controller tests over 20 noise seeds
``identification/*.toml``   the optimised exciting trajectories
``son1993_errata.csv``      the errata of Son's printed closed form (columns: ``son1993_errata.md``)

``python -m course_lib regenerate`` rewrites the generated ones.
"""
from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["data_path"]


def data_path(*parts: str) -> Path:
    """The path of a file or folder of the package data, e.g. ``data_path("robots", "puma600.toml")``."""
    return Path(str(files("course_lib").joinpath("data", *parts)))
