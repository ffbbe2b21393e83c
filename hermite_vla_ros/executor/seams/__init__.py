"""Seam strategies of the chunk executor: one module per strategy, chosen by name from
:mod:`hermite_vla_ros.executor.seams.registry` (``executor.blend``); the interface is
:class:`hermite_vla_ros.executor.seams.base.SeamStrategy`.
"""
