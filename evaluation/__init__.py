"""BOP-format I/O, pose error functions and scoring.

This package imports no other package of the project (only the ``prima6d_common``
plumbing), so it can be installed (``pip install .``: the base install) and used on its
own: ``from evaluation import bop`` for datasets and results files,
``from evaluation.geometry import symmetry`` for symmetry sets.
"""
