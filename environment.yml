# Conda / Binder environment for the course. The dependencies live in pyproject.toml;
# this file only provides Python and pip, then installs the course package from this
# folder (keep the file at the repository root so that "." is the repository).
# Binder (repo2docker) reads it from the root, as no binder/ folder exists.
name: robot-dynamics-course
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e .[lab]
