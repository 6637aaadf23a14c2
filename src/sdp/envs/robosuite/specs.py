"""What the registry and the CLI know of each robosuite task without importing robosuite: :data:`ROBOSUITE_TASKS`."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RobosuiteTaskSpec", "ROBOSUITE_TASKS"]


@dataclass(frozen=True)
class RobosuiteTaskSpec:
    """What the registry knows of a robosuite task without importing robosuite (the same fields as the embedded
    :class:`~sdp.envs.tasks.base.Task` classes)."""

    name: str
    n_arms: int
    max_episode_steps: int
    summary: str
    success_text: str
    robosuite_env: str
    task_class: str  # "module:Class" under sdp.envs.robosuite, imported when an environment is made


ROBOSUITE_TASKS: dict[str, RobosuiteTaskSpec] = {
    spec.name: spec for spec in (
        RobosuiteTaskSpec(
            name="rs-lift", n_arms=1, max_episode_steps=200, robosuite_env="Lift", task_class="tasks:RsLiftTask",
            summary="robosuite Lift: a Panda picks the 4-4.4 cm cube up off the tilted table",
            success_text="cube centre > 4 cm above the table plane, along its normal (robosuite: world height)"),
        RobosuiteTaskSpec(
            name="rs-stack", n_arms=1, max_episode_steps=300, robosuite_env="Stack", task_class="stack:RsStackTask",
            summary="robosuite Stack: a Panda puts the red 4 cm cube on the green 5 cm cube on the tilted table",
            success_text=("red centre 4.5 +- 1 cm above the green centre along the table normal, inside the green "
                          "top face, cubes touching, red not grasped (robosuite: world height, contact)")),
        RobosuiteTaskSpec(
            name="rs-square", n_arms=1, max_episode_steps=400, robosuite_env="NutAssemblySquare",
            task_class="square:RsSquareTask",
            summary="robosuite Square: a Panda picks the square nut up by its handle and drops it over the square peg",
            success_text="nut around the peg (hole on its axis, centre < 3 cm off it), < 5 cm above the table plane, "
                         "let go (robosuite: world x, y, height)"),
        RobosuiteTaskSpec(
            name="rs-two-arm-lift", n_arms=2, max_episode_steps=300, robosuite_env="TwoArmLift",
            task_class="two_arm_lift:RsTwoArmLiftTask",
            summary="robosuite TwoArmLift: two Pandas side by side lift the pot by its two handles",
            success_text="pot bottom > 10 cm above the table plane and its axis within 30 deg of the table normal "
                         "(robosuite: world height)"),
    )
}
