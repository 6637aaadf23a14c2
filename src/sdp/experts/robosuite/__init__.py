"""The scripted experts of the robosuite tasks (:mod:`sdp.envs.robosuite`), one module per task; importing one
imports its task's module (and robosuite when the task's scene is built)."""

SETTLE_BEFORE_CLOSE = 0.4  # seconds the experts hold the grasp pose before closing (the OSC arm catches up)
