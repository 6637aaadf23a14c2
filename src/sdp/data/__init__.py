"""Data: robomimic-style hdf5 demonstrations, their validation and cache, sequence windows (point-cloud operations
and rotation conversions are in :mod:`sdp.geometry`).

Stands apart from the models: nothing here imports ``sdp.encoders``, ``sdp.denoisers`` or ``sdp.policies``.
"""
