"""A floating parallel-jaw gripper: a free body welded to a mocap body, two fingers on position actuators.

Gripper frame (the columns of ``ee_rot``): ``x`` is the closing direction (finger ``a`` sits at ``+x``, finger ``b`` at
``-x``), ``z`` the approach direction (from the palm towards the fingertips), ``y = z x x``. The TCP (the frame origin,
``ee_pos``) is the point between the finger pads 1 cm behind the fingertips. *Upright* means fingers pointing down:
``R = diag(1, -1, -1)``.

Dimensions are those of a small industrial gripper (Franka-hand-like): 8 cm maximum opening, 5.5 cm fingers, 2.2 cm
wide pads; 0.75 kg hand with gravity compensation (the arm holds it); pads with friction 1.5 and torsional friction.
Each finger slides on its own joint (``a`` in [0, 0.04] m, ``b`` in [-0.04, 0] m; opening = ``q_a - q_b``) driven by a
position actuator with a 20 N force limit, so a closed gripper squeezes with about 15-20 N.

The weld's reference pose is identity: the mocap body *is* the commanded TCP pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GripperXML", "gripper_xml", "UPRIGHT", "MAX_OPENING", "FINGER_LENGTH", "PAD_HALF_WIDTH",
           "FINGER_HALF_THICKNESS", "command_to_opening"]

UPRIGHT = np.diag([1.0, -1.0, -1.0])  # gripper rotation (columns = gripper axes in the world) pointing down
MAX_OPENING = 0.08  # metres between the finger pads
FINGER_LENGTH = 0.055  # metres
FINGER_HALF_THICKNESS = 0.006  # metres, half of the finger size along the closing axis
PAD_HALF_WIDTH = 0.011  # metres, half of the finger size along y
TIP_OFFSET = 0.01  # metres from the TCP to the fingertips along +z
FINGER_FORCE = 20.0  # newtons, actuator force limit per finger
FINGER_KP = 800.0  # newtons per metre


@dataclass(frozen=True)
class GripperXML:
    """MJCF fragments of one gripper: bodies (world children), actuators, the weld equality, contact exclusions."""

    bodies: str
    actuators: str
    equality: str
    contact: str


def command_to_opening(g) -> np.ndarray:
    """Gripper command ``g`` in [-1 open, +1 closed] -> target opening in metres (linear, clipped)."""
    g = np.clip(np.asarray(g, dtype=np.float64), -1.0, 1.0)
    return (1.0 - g) / 2.0 * MAX_OPENING


def gripper_xml(i: int, home) -> GripperXML:
    """MJCF of gripper ``i`` starting upright with its TCP at ``home`` (3,) in the world frame."""
    pos = " ".join(f"{v:.4f}" for v in home)
    quat = "0 1 0 0"  # rotation by pi about x: diag(1, -1, -1)
    L, th, wd = FINGER_LENGTH / 2, FINGER_HALF_THICKNESS, PAD_HALF_WIDTH
    zc = TIP_OFFSET - L  # finger geom centre along the approach axis
    palm_z = TIP_OFFSET - FINGER_LENGTH - 0.015
    mat = f"gripper{i % 2}"
    bodies = f"""
    <body name="mocap{i}" mocap="true" pos="{pos}" quat="{quat}"/>
    <body name="gripper{i}" pos="{pos}" quat="{quat}" gravcomp="1">
      <freejoint name="gripper{i}_free"/>
      <site name="tcp{i}" size="0.004" rgba="1 0 0 0" group="4"/>
      <geom name="g{i}_palm" type="box" pos="0 0 {palm_z:.4f}" size="0.056 0.022 0.015" mass="0.45" material="{mat}"/>
      <geom name="g{i}_wrist" type="cylinder" pos="0 0 {palm_z - 0.045:.4f}" size="0.032 0.03" mass="0.3"
            material="{mat}"/>
      <body name="g{i}_finger_a" gravcomp="1">
        <joint name="g{i}_a" type="slide" axis="1 0 0" range="0 {MAX_OPENING / 2}" damping="6" armature="0.002"/>
        <geom name="g{i}_pad_a" type="box" pos="{th} 0 {zc:.4f}" size="{th} {wd} {L}" mass="0.03" material="pad"
              friction="1.5 0.02 0.0001" condim="4"/>
      </body>
      <body name="g{i}_finger_b" gravcomp="1">
        <joint name="g{i}_b" type="slide" axis="1 0 0" range="{-MAX_OPENING / 2} 0" damping="6" armature="0.002"/>
        <geom name="g{i}_pad_b" type="box" pos="{-th} 0 {zc:.4f}" size="{th} {wd} {L}" mass="0.03" material="pad"
              friction="1.5 0.02 0.0001" condim="4"/>
      </body>
    </body>"""
    f = FINGER_FORCE
    actuators = f"""
    <position name="g{i}_a" joint="g{i}_a" kp="{FINGER_KP}" ctrlrange="0 {MAX_OPENING / 2}" forcerange="-{f} {f}"/>
    <position name="g{i}_b" joint="g{i}_b" kp="{FINGER_KP}" ctrlrange="{-MAX_OPENING / 2} 0" forcerange="-{f} {f}"/>"""
    equality = f"""
    <weld name="weld{i}" body1="mocap{i}" body2="gripper{i}" relpose="0 0 0 1 0 0 0" solref="0.01 1"
          solimp="0.95 0.99 0.001"/>"""
    contact = f"""
    <exclude body1="g{i}_finger_a" body2="g{i}_finger_b"/>"""
    return GripperXML(bodies, actuators, equality, contact)
