"""``hermite-vla experiment``: demonstrations -> train the four heads -> evaluate -> results.

- :mod:`.plan`: the experiment's design (:class:`~.plan.ExperimentSpec`) and its stages, each
  one ``hermite-vla`` command with the output that marks it done;
- :mod:`.runner`: runs the stages as subprocesses, skipping finished ones (resumable);
- :mod:`.stats`: per-variant tables over training seeds and Mann-Whitney U tests against
  ``flow``;
- :mod:`.results_md`: ``docs/results.md`` from the results data.
"""
