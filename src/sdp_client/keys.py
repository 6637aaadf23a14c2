"""The observation keys of every policy, dataset window, rollout and request: one definition, imported by
``sdp.policies.base``, ``sdp.data.dataset``, ``sdp.rollouts.runner`` and ``sdp_client.protocol`` (torch-free, so
that the robot-side client can import it).

Shapes, per observation step (a history adds ``To`` after the batch axis; frames: the world frame of the scene)::

    point_cloud  (B, N, 6)     xyz (m) and rgb in [0, 1]
    ee_pos       (B, A, 3)     gripper positions (m), one per arm
    ee_rot       (B, A, 3, 3)  gripper orientations (rotation matrices, columns = gripper axes)
    gripper      (B, A, 1)     gripper opening
"""

__all__ = ["OBS_KEYS"]

OBS_KEYS = ("point_cloud", "ee_pos", "ee_rot", "gripper")
