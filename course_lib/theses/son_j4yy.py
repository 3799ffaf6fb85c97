"""Son (1993): the header's J4yy against Table 3.4's, and how fragile the STC results are (course_lib/data/stc/j4yy_table.csv).

Son's header ``PUMA_SPEC_DEF.h`` computes link 4's pseudo-inertia ``J4yy = 0.5*m4*(21.1+31.6-21.1)``, i.e.
``1/2 m4 * 31.6 cm^2``, while eq 3.10 with his Table 3.4 row (31.6, 21.1, 31.6) gives ``1/2 m4 * 42.1 cm^2``; the
other 17 pseudo-inertias agree. The course's ``puma600`` uses the header value (what his program computed).
The change moves ``D33`` by about 0.1 %. The independent feasibility study used the table value, and its counts
of bounded and good runs differ from the course's in one cell by five seeds in twenty (0.8 Hz, Test2).

:func:`puma_with_table_j4yy` is the course's PUMA with the table value; :func:`j4yy_table` runs the STC tests
with both values over many seeds (:func:`course_lib.theses.son_stc.seed_table` rows, the variant named in the
``reading`` column as ``"<reading> | J4yy table"``); :func:`compare` counts and tests them; :func:`main` writes
``course_lib/data/stc/j4yy_table.csv``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from course_lib.theses.son_stc import READINGS, SEED_TABLE_PATH, read_seed_table, seed_table, write_seed_table
from course_lib.robot import load_robot, parallel_axis

__all__ = ["J4YY_HEADER_CM2", "J4YY_TABLE_CM2", "J4YY_READINGS", "J4YY_SEEDS", "J4YY_TABLE_PATH", "second_moments",
           "puma_with_table_j4yy", "variant_name", "j4yy_table", "compare", "read_table", "main"]

#: ``J4yy / (m4 / 2)`` [cm^2] in the header (21.1 + 31.6 - 21.1) and from eq 3.10 with Table 3.4 (31.6 - 21.1 + 31.6).
J4YY_HEADER_CM2 = 31.6
J4YY_TABLE_CM2 = 42.1
#: Readings of the committed table.
J4YY_READINGS = ("R*", "0.8Hz T12")
#: Noise seeds of the committed table.
J4YY_SEEDS = tuple(range(100))
#: The committed table.
J4YY_TABLE_PATH = SEED_TABLE_PATH.parent / "j4yy_table.csv"


def second_moments(link) -> np.ndarray:
    """Diagonal of Son's pseudo-inertia about the link-frame origin, ``(int x^2, int y^2, int z^2) dm`` [kg m^2]."""
    c = np.asarray(link.com, dtype=float)
    I_o = np.asarray(link.inertia, dtype=float) + parallel_axis(link.mass, c)
    return 0.5 * np.trace(I_o) - np.diag(I_o)


def puma_with_table_j4yy(robot=None):
    """The PUMA 600 with ``J4yy = 1/2 m4 * 42.1 cm^2`` (eq 3.10 and Table 3.4) instead of the header's 31.6.

    Raising ``int y^2 dm`` of link 4 by ``d`` raises ``Ixx`` and ``Izz`` (about any point) by ``d`` and leaves ``Iyy``.
    """
    robot = load_robot("puma600") if robot is None else robot
    links = list(robot.links)
    link4 = links[3]
    d = 0.5 * link4.mass * (J4YY_TABLE_CM2 - J4YY_HEADER_CM2) * 1e-4
    inertia = np.asarray(link4.inertia, dtype=float) + np.diag([d, 0.0, d])
    import dataclasses
    links[3] = dataclasses.replace(link4, inertia=tuple(map(tuple, inertia)))
    return robot.replace(links=tuple(links), name=robot.name + " (J4yy from Table 3.4)")


def variant_name(reading: str, table_j4yy: bool) -> str:
    """The ``reading`` column of a row: ``"R*"`` (header J4yy, the course's) or ``"R* | J4yy table"``."""
    return f"{reading} | J4yy table" if table_j4yy else reading


def j4yy_table(readings=J4YY_READINGS, tests=(1, 2, 3), seeds=J4YY_SEEDS):
    """Rows of :func:`course_lib.theses.son_stc.seed_table` for each reading with both J4yy values."""
    header, table = load_robot("puma600"), puma_with_table_j4yy()
    rows = []
    for name in readings:
        for robot, flag in ((header, False), (table, True)):
            r = READINGS[name].replace(name=variant_name(name, flag))
            rows += seed_table(r, tests, seeds, robot=robot)
    return rows


def compare(rows, seeds=None):
    """Per (reading, test): bounded and good counts with both J4yy values and Fisher's exact p for each.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`j4yy_table` (or of :func:`course_lib.theses.son_stc.read_seed_table` on the committed file).
    seeds : iterable of int, optional
        Use only these seeds (e.g. ``range(20)``, the seeds of ``seed_table.csv``).
    """
    from scipy.stats import fisher_exact
    keep = None if seeds is None else set(int(s) for s in seeds)
    groups = {}
    for row in rows:
        if keep is not None and row["seed"] not in keep:
            continue
        name, flag = row["reading"].split(" | ")[0], row["reading"].endswith(" | J4yy table")
        groups.setdefault((name, row["test"]), {}).setdefault(flag, []).append(row)
    out = []
    for (name, test), by in sorted(groups.items()):
        h, t = by.get(False, []), by.get(True, [])
        entry = {"reading": name, "test": test, "n_header": len(h), "n_table": len(t)}
        for key in ("bounded", "good"):
            a, b = sum(r[key] for r in h), sum(r[key] for r in t)
            entry[f"{key}_header"], entry[f"{key}_table"] = a, b
            entry[f"p_{key}"] = float(fisher_exact([[a, len(h) - a], [b, len(t) - b]])[1]) if h and t else float("nan")
        entry["same_outcome"] = sum(x["bounded"] == y["bounded"] and x["good"] == y["good"]
                                    for x, y in zip(sorted(h, key=lambda r: r["seed"]), sorted(t, key=lambda r: r["seed"])))
        out.append(entry)
    return out


def main(argv=None) -> Path:
    """Regenerate ``course_lib/data/stc/j4yy_table.csv`` (or ``--out PATH``); several minutes on one core."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--out", type=Path, default=J4YY_TABLE_PATH)
    parser.add_argument("--seeds", type=int, default=len(J4YY_SEEDS), help="noise seeds 0..N-1")
    args = parser.parse_args(argv)
    rows = j4yy_table(seeds=range(args.seeds))
    write_seed_table(rows, args.out)
    print(f"wrote {len(rows)} rows to {args.out}")
    return args.out


def read_table(path=None):
    """Rows of the committed table (:func:`course_lib.theses.son_stc.read_seed_table`)."""
    return read_seed_table(J4YY_TABLE_PATH if path is None else path)


if __name__ == "__main__":
    main()
