"""Son's printed closed form and its errata: moved to :mod:`course_lib.theses.son_closed_form`.

This name stays so that ``from course_lib import son_closed_form`` (notebook 02) keeps working; it
holds the public names of the moved module.
"""
from .theses.son_closed_form import *  # noqa: F401,F403
from .theses.son_closed_form import __all__  # noqa: F401
