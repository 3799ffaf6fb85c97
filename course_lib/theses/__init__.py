"""Reproductions of individual results of the two theses the course is built on (Son 1993, Høifødt 2011).

Each module reproduces one simulation, figure or claim, names the thesis's figure or equation it reproduces,
and uses only the public API of ``course_lib``.
"""
