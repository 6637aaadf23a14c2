"""Workflows, the floor under the CLI: each module is one user-facing job over the library.

- :mod:`.evaluation`: evaluate run folders on the benchmark, JSON records, success-vs-tilt plots, tables.
- :mod:`.compare`: several policies on the same demos and seeds, planned to a time budget, a paper-style table.
- :mod:`.quickstart`: the main job (collect, train, evaluate, print the table).
- :mod:`.diagnose`: oracle and replay checks and offline metrics of a run.
- :mod:`.speed`: latency, training-step time, memory, parameters and FLOPs of policies (``sdp bench``).
- :mod:`.selfcheck`: equivariance error of every spherical layer.
- :mod:`.viz`: a demonstration or policy rollouts in 3-D, a rerun recording and a PNG snapshot (``sdp viz``).

Workflows import the library (policies, training, envs, data); the library never imports them.
"""
