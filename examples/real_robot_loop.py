"""Run a trained policy on a robot: cameras -> coloured point cloud -> ``select_action`` -> robot, at a fixed rate.

    python examples/real_robot_loop.py --policy runs/lift/policy --steps 100 --rate 10        # policy in this process
    sdp serve --run runs/lift &                                                               # or on a GPU machine:
    python examples/real_robot_loop.py --server 127.0.0.1:5555 --asynchronous --rate 10       # the robot-side client

The camera and the robot below are STUBS (synthetic images, a robot that moves where it is told) so the script runs
anywhere; replace the two classes marked ``STUB`` with your drivers. Everything else is what a real loop needs:

- Observations in the world frame (the frame the policy was trained in: metres, the robot base frame for most setups):
  a point cloud ``(N, 6)`` (xyz + rgb in [0, 1]) and, per arm, the gripper position ``(3,)``, rotation matrix
  ``(3, 3)`` (columns = gripper axes) and finger opening ``(1,)`` in metres.
- ``reset()`` at the start of every episode, then one ``select_action(obs)`` per control step. It keeps the last
  ``n_obs_steps`` observations and returns the next action of the current chunk. Synchronously, every
  ``n_action_steps`` calls predict a new chunk, so those calls take longer (the latency printed by
  ``sdp serve --bench``); with ``--server ... --asynchronous`` the next chunk is computed on the server while the
  robot executes the current one (``sdp.client.PolicyClient``, docs/deployment.md).
- Each action is ``(A, 13)``: absolute gripper position, the three columns of the target rotation, and a gripper
  command in [-1 (open), +1 (closed)].
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from sdp.geometry.pointcloud import crop_box, depth_to_points, sample_points


class StubCamera:
    """STUB: a fixed depth camera 0.8 m above a table with one 5 cm block. Replace with your camera driver.

    A driver must give ``read() -> (rgb (H, W, 3) uint8, depth (H, W) float32 metres along the optical axis)``, its
    intrinsics ``K (3, 3)`` and its extrinsics ``cam_to_world (4, 4)`` (OpenCV camera frame -> world, from calibration).
    """

    def __init__(self, width: int = 64, height: int = 48):
        self.width, self.height = width, height
        f = 0.5 * height / np.tan(np.deg2rad(45.0) / 2)
        self.K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
        self.cam_to_world = np.eye(4)
        self.cam_to_world[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
        self.cam_to_world[:3, 3] = [0.5, 0.0, 0.8]

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        depth = np.full((self.height, self.width), 0.8, dtype=np.float32)  # the table top at z = 0
        h, w = self.height, self.width
        depth[h // 2 - 4: h // 2 + 4, w // 2 - 4: w // 2 + 4] = 0.75  # the block
        rgb = np.full((h, w, 3), 128, dtype=np.uint8)
        rgb[h // 2 - 4: h // 2 + 4, w // 2 - 4: w // 2 + 4] = (200, 30, 30)
        return rgb, depth


class StubRobot:
    """STUB: one arm that reaches every commanded pose at once. Replace with your robot's interface.

    A driver must report ``state()`` in the world frame and execute ``command(action)`` with ``action (A, 13)``.
    """

    def __init__(self, n_arms: int = 1):
        self.pos = np.tile([0.5, 0.0, 0.2], (n_arms, 1))
        self.rot = np.tile(np.diag([1.0, -1.0, -1.0]), (n_arms, 1, 1))  # gripper pointing down
        self.opening = np.full((n_arms, 1), 0.08)
        self.commands: list[np.ndarray] = []

    def state(self) -> dict[str, np.ndarray]:
        return {"ee_pos": self.pos.copy(), "ee_rot": self.rot.copy(), "gripper": self.opening.copy()}

    def command(self, action: np.ndarray) -> None:
        self.commands.append(action)
        self.pos = action[:, :3]
        self.rot = action[:, 3:12].reshape(-1, 3, 3).transpose(0, 2, 1)  # columns back into matrices
        self.opening = np.where(action[:, 12:13] > 0, 0.0, 0.08)


def point_cloud(cameras, n_points: int, workspace: tuple[tuple[float, ...], tuple[float, ...]],
                table_height: float | None = 0.005) -> np.ndarray:
    """Fuse the cameras into one ``(n_points, 6)`` cloud: back-project, crop to the workspace box (world frame,
    metres), drop points within ``table_height`` of the table plane z = 0 (your table may need a fitted plane), and
    farthest-point-sample ``n_points`` with a deterministic start (as in training)."""
    parts = []
    for cam in cameras:
        rgb, depth = cam.read()
        xyz, index = depth_to_points(depth, cam.K, cam.cam_to_world)
        colours = rgb.reshape(-1, 3)[index].astype(np.float32) / 255.0
        parts.append(np.concatenate([xyz, colours], axis=1))
    pts = np.concatenate(parts, axis=0)
    pts = pts[crop_box(pts, *workspace)]
    if table_height is not None:
        pts = pts[pts[:, 2] > table_height]
    return sample_points(pts, n_points).astype(np.float32)


def observation(cameras, robot, n_points: int, workspace) -> dict[str, np.ndarray]:
    """One step's observation with a batch axis of 1, the layout ``select_action`` expects (float32 NumPy)."""
    obs = {"point_cloud": point_cloud(cameras, n_points, workspace), **robot.state()}
    return {k: np.asarray(v, dtype=np.float32)[None] for k, v in obs.items()}


class LocalPolicy:
    """A policy loaded in this process, behind the client's NumPy interface (``reset``, ``select_action``)."""

    def __init__(self, policy, device: str = "cpu"):
        self.policy, self.device = policy.eval(), device
        self.n_points = policy.config.n_points

    def reset(self) -> None:
        self.policy.reset()

    def select_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        with torch.no_grad():
            action = self.policy.select_action({k: torch.as_tensor(v, device=self.device) for k, v in obs.items()})
        return action.cpu().numpy()


def control_loop(actor, cameras, robot, steps: int, rate_hz: float, workspace, n_points: int) -> dict:
    """Run ``steps`` control steps at ``rate_hz`` with ``actor`` (a :class:`LocalPolicy` or an
    ``sdp.client.PolicyClient``); returns timing statistics (seconds)."""
    actor.reset()  # new episode: empty observation and action queues
    period = 1.0 / rate_hz
    latencies, overruns = [], 0
    next_tick = time.monotonic()
    for _ in range(steps):
        t0 = time.monotonic()
        obs = observation(cameras, robot, n_points, workspace)
        action = actor.select_action(obs)[0]  # (A, 13), world frame
        robot.command(np.asarray(action, dtype=np.float64))
        latencies.append(time.monotonic() - t0)
        next_tick += period
        delay = next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:  # the step took longer than the period (typically a new chunk): do not try to catch up
            overruns += 1
            next_tick = time.monotonic()
    return {"steps": steps, "mean_latency_s": float(np.mean(latencies)), "max_latency_s": float(np.max(latencies)),
            "overruns": overruns}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--policy", help="a saved policy folder (RUN_DIR/policy), run in this process")
    where.add_argument("--server", metavar="HOST:PORT", help="an `sdp serve` server")
    parser.add_argument("--asynchronous", action="store_true", help="with --server: compute the next chunk while the "
                        "robot executes the current one")
    parser.add_argument("--token", help="with --server: the server's token")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--rate", type=float, default=10.0, help="control rate in Hz")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    if args.server:
        from sdp.client import PolicyClient

        host, port = args.server.rsplit(":", 1)
        actor = PolicyClient(host, int(port), token=args.token, asynchronous=args.asynchronous)
        n_points, n_arms = int(actor.config["n_points"]), int(actor.config["n_arms"])
    else:
        from sdp.policies import load_policy

        policy = load_policy(args.policy, map_location=args.device)
        actor, n_points, n_arms = LocalPolicy(policy, args.device), policy.config.n_points, policy.config.n_arms
    workspace = ((0.2, -0.4, -0.05), (0.9, 0.4, 0.6))  # world-frame box around the table, metres
    print(control_loop(actor, [StubCamera()], StubRobot(n_arms), args.steps, args.rate, workspace, n_points))


if __name__ == "__main__":
    main()
