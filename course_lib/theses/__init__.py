"""Reproductions of the two theses' experiments and printed results (Son 1993, Hoifodt 2011).

They need the thesis text (``$COURSE_SEEDS_DIR``) or replay a thesis's experiments, and are kept
apart from the textbook stack, which never imports them (the notebooks and :mod:`course_lib.adaptive`
re-export a few names for convenience):

son_stc           Son's self-tuning-controller Tests 1-3 on the PUMA 600, over seeds and readings
son_closed_form   Son's printed Appendix 7 closed form, read from the thesis text, and its errata
"""
