"""Closed-loop evaluation of checkpoints over held-out scene seeds (``hermite-vla eval``).

``sync_protocol`` (simulation paused while the policy runs, chunks executed open-loop from
step 0 for W steps, no seam blending, no limiter; no ROS) and ``stack_protocol`` (the real
ROS stack of ``hermite-vla stack``) both produce :class:`~.summary.EpisodeResult` rows whose
motion metrics come from ``hermite-vla analyze`` on the recorded bags; ``summary`` turns them
into per-checkpoint rates (Wilson intervals, cumulative stage rates) and ``report`` writes
``eval.json`` + ``eval.md``.
"""
