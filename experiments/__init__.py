"""Result harnesses: the thesis's full experiments, ablations and comparisons.

Run from the repository root as modules, e.g. ``python -m experiments.mountain_car --full``.
One stack serves them all: :mod:`experiments.problems` (the problems and :func:`build`),
:mod:`experiments.recipe` (a learner as data and ``--change``), :mod:`experiments.recipes`
(every harness's recipes, ``--list``), :mod:`experiments.scoring` and
:mod:`experiments.rows` (chapter 6's scoring and its rows over processes). Each harness
prints the tables of the results page. The scripts in ``examples/`` show one recipe each,
top to bottom.
"""
