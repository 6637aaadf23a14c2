"""Scripted experts: phase-based motions planned in the table frame (:mod:`.base`), shared motion primitives
(:mod:`.primitives`), and the experts behind the policy API for the runner (:mod:`.policy`). Each task builds its own
expert in ``Task.expert``; get one with ``env.make_expert()``."""
