"""Son's printed closed form and its errata: moved to :mod:`course_lib.theses.son_closed_form`.

This name stays so that ``from course_lib import son_closed_form`` (notebook 02, the tests) keeps
working: importing it gives the module itself.
"""
import sys

from .theses import son_closed_form as _moved

sys.modules[__name__] = _moved
