"""Experiments built on :func:`ftcbf_mj.api.run`: sweeps, the paper's reproduction, the stress suite, the bench.

* :mod:`.sweep`: a grid of scene variations x seeds, run in parallel, resumable, ``results.csv``;
* :mod:`.reproduce` (with :mod:`.plots`): the paper's Section V figures from fresh sweeps;
* :mod:`.stress`: randomised seeded scenes and the safety checks applied to each run;
* :mod:`.bench`: speed and safety against the baselines (:mod:`ftcbf_mj.baselines`).

The command-line arguments of all of them are in :mod:`ftcbf_mj.cli`.  Nothing is imported
here, so a sweep worker that imports :mod:`.sweep` does not load the others.
"""
