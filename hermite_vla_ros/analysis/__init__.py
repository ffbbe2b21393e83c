"""Seam analysis from bags: metrics, reading, plots, Rerun, counterfactual replay (no rclpy).

Public API:

- reading is :mod:`vla_contracts.bags` (shared with training):
  :func:`vla_contracts.bags.reader.read_bag` (path, arm=None, chunks=False, measured=True) ->
  ``BagData``; :func:`vla_contracts.bags.source.iter_raw`, ``list_topics``; errors
  ``BagError``, ``MissingTopicError``, ``UnknownTypeError`` (all ``ValueError``).
- :func:`analyze.analyze_bag` (path, arm=None) / :func:`analyze.analyze` (BagData) ->
  ``Analysis`` (``.metrics``: JSON-ready dict).
- :mod:`metrics`: ``jerk_per_step``, ``accel_per_step``, ``speed``, ``sparc``, ``seam_steps``,
  ``rho``, ``summary``, ``welch_psd``, ``mann_whitney``.
- :func:`compare.compare_bags` (paths, arm=None); :func:`plots.write_report` (Analysis, dir).
- :func:`replay.replay` (path, blend, arm=None, config=None, overrides=None, W=None) ->
  ``ReplayResult``; :func:`replay.write_replay_bag`.
- :func:`rerun_view.write_rrd` (bag, out=None, arm=None, spawn=False).
- :mod:`bag_synth` (synthetic bags with real message types) and :mod:`sim_record` (a run of
  the real executor core fed by a scripted chunk source, written as a bag).
"""
