"""``hermite-vla bench``: the one performance report, one module per section.

- :mod:`.inference`: inference per variant (CPU; CUDA when present).
- :mod:`.server`: policy-server round-trip overhead (300 KB observation, loopback).
- :mod:`.stack`: the ROS stack's observation-to-chunk overhead (local, remote), observation
  age, ``policy_node`` start-up.
- :mod:`.executor`: tick lateness at 30 / 250 / 1000 Hz with inference running, seam cost.
- :mod:`.recorder`: recorder throughput and drops (two 224x224 cameras + every topic).
- :mod:`.analysis`: analysis speed (x real time).
- :mod:`.report`: terminal table, JSON, Markdown with plots.

Measurements shared with the single benchmarks (``bench policy``, ``bench server``,
``bench analysis``): :mod:`.policy_timing`, :mod:`.server_timing`, :mod:`.analysis_timing`.
"""
