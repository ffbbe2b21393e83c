"""Action heads: each module holds one head, a deployed network that owns its training loss
(``compute_loss``) and its sampler (``sample_actions``); :mod:`.registry` names them.

This package's ``__init__`` imports nothing, so the torch-free registry can be read alone.
"""
