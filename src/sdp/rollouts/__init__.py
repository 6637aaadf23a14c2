"""Rollouts of the benchmark's environments (:mod:`sdp.envs`, the world): everything that runs episodes in them.

- :mod:`.runner`: the evaluation runner (fixed seeds, envs stepped in lockstep, one batched policy call per step);
  :mod:`.pool`: its worker processes; :mod:`.records`: per-episode results records;
- :mod:`.collect`: demonstration collection with the scripted experts;
- :mod:`.controls`: the scripted controls of the chance levels;
- :mod:`.recording`: videos, picture strips and captions.

Old paths (``sdp.envs.runner`` and the others) still import, with a warning (:mod:`sdp._moved`).
"""
