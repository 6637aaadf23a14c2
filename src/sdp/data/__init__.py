"""Data: robomimic-style hdf5 demonstrations, sequence windows, point-cloud operations, rotation conversions.

Stands apart from the models: nothing here imports ``sdp.encoders``, ``sdp.denoisers`` or ``sdp.policies``.
"""
