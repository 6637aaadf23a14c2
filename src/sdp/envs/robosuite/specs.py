"""What the registry and the CLI know of each robosuite task without importing robosuite: :data:`ROBOSUITE_TASKS`."""

from __future__ import annotations

from ..specs import TaskSpec

__all__ = ["RobosuiteTaskSpec", "ROBOSUITE_TASKS", "TaskSpec", "ALT_CAMERAS", "ALT_IMAGE_SIZE", "ALT_WORKSPACE"]

ALT_CAMERAS = ("frontview", "birdview", "agentview")  # rs-lift-alt: robosuite's three front, top and agent views
ALT_IMAGE_SIZE = (128, 128)
ALT_WORKSPACE = ((-0.25, -0.25, -0.1), (0.25, 0.25, 0.3))  # metres from the flat top's centre (rs-lift: 0.35, 0.4)


RobosuiteTaskSpec = TaskSpec  # the name these specs had before every suite shared one shape


ROBOSUITE_TASKS: dict[str, TaskSpec] = {
    spec.name: spec for spec in (
        TaskSpec(
            name="rs-lift", n_arms=1, max_episode_steps=200, robosuite_env="Lift",
            task_class="robosuite.tasks:RsLiftTask",
            summary="robosuite Lift: a Panda picks the 4-4.4 cm cube up off the tilted table",
            success_text="cube centre > 4 cm above the table plane, along its normal (robosuite: world height)"),
        TaskSpec(
            name="rs-lift-alt", n_arms=1, max_episode_steps=200, robosuite_env="Lift",
            task_class="robosuite.tasks:RsLiftAltTask", variant_of="rs-lift",
            summary="rs-lift seen and shown differently: three 128 x 128 cameras (front, top, agent), a tighter crop, "
                    "colours of the collision geometry, an expert 1.5x slower",
            success_text="as rs-lift: cube centre > 4 cm above the table plane, along its normal",
            observation=(("cameras", ALT_CAMERAS), ("image_size", ALT_IMAGE_SIZE), ("workspace", ALT_WORKSPACE),
                         ("colours", "collision")),
            expert_timing=1.5),
        TaskSpec(
            name="rs-stack", n_arms=1, max_episode_steps=300, robosuite_env="Stack",
            task_class="robosuite.stack:RsStackTask",
            summary="robosuite Stack: a Panda puts the red 4 cm cube on the green 5 cm cube on the tilted table",
            success_text=("red centre 4.5 +- 1 cm above the green centre along the table normal, inside the green "
                          "top face, cubes touching, red not grasped (robosuite: world height, contact)")),
        TaskSpec(
            name="rs-square", n_arms=1, max_episode_steps=400, robosuite_env="NutAssemblySquare",
            task_class="robosuite.square:RsSquareTask",
            summary="robosuite Square: a Panda picks the square nut up by its handle and drops it over the square peg",
            success_text="nut around the peg (hole on its axis, centre < 3 cm off it), < 5 cm above the table plane, "
                         "let go (robosuite: world x, y, height)"),
        TaskSpec(
            name="rs-two-arm-lift", n_arms=2, max_episode_steps=300, robosuite_env="TwoArmLift",
            task_class="robosuite.two_arm_lift:RsTwoArmLiftTask",
            summary="robosuite TwoArmLift: two Pandas side by side lift the pot by its two handles",
            success_text="pot bottom > 10 cm above the table plane and its axis within 30 deg of the table normal "
                         "(robosuite: world height)"),
        TaskSpec(
            name="rs-three-piece-assembly", n_arms=1, max_episode_steps=800, robosuite_env="SdpThreePieceAssembly",
            task_class="robosuite.assembly:RsThreePieceAssemblyTask",
            summary="Three-piece assembly (MimicGen D0, built here): a Panda puts piece 1 into the base's hole, then "
                    "piece 2 over piece 1's ridge",
            success_text="piece 1 in the hole and piece 2 on its slab over the ridge (centres within 1 cm, heights "
                         "within 6 mm, sides within 6 deg), both let go"),
        TaskSpec(
            name="rs-threading", n_arms=1, max_episode_steps=400, robosuite_env="SdpThreading",
            task_class="robosuite.threading:RsThreadingTask",
            summary="Threading (MimicGen D0, built here): a Panda picks the needle up by its handle and pushes it "
                    "through the ring on a tripod",
            success_text="shaft through the 1.6 cm ring (its centre line crosses the ring plane inside the hole), tip "
                         ">= 2 cm beyond it"),
        TaskSpec(
            name="rs-coffee", n_arms=1, max_episode_steps=600, robosuite_env="SdpCoffee",
            task_class="robosuite.coffee:RsCoffeeTask",
            summary="Coffee (MimicGen D0, built here): a Panda puts the pod into the machine's holder and closes the "
                    "hinged lid over it",
            success_text="pod in the holder (axis within 6.5 mm of the holder's, bottom < 2 cm above its floor, "
                         "upright within 20 deg) and the lid closed (hinge < 15 deg)"),
    )
}
