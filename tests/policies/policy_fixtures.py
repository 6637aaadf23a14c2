"""Small observation and training batches shared by the policy tests (imported as a module)."""

import torch

from sdp.so3 import rand_rotation


def make_obs(b=2, to=2, n=64, arms=1, dtype=torch.float64, seed=0):
    """A random but plausible observation batch: points in a 0.3 m box, grippers inside it."""
    g = torch.Generator().manual_seed(seed)
    xyz = (torch.rand(b, to, n, 3, generator=g, dtype=dtype) - 0.5) * 0.3 + torch.tensor([0.5, 0.0, 0.1], dtype=dtype)
    rgb = torch.rand(b, to, n, 3, generator=g, dtype=dtype)
    ee_pos = xyz[:, :, :arms].clone() + 0.05 * torch.randn(b, to, arms, 3, generator=g, dtype=dtype)
    ee_rot = rand_rotation(b, 1, arms, dtype=dtype, generator=g).expand(b, to, arms, 3, 3).clone()
    gripper = 0.08 * torch.rand(b, to, arms, 1, generator=g, dtype=dtype)
    return {"point_cloud": torch.cat([xyz, rgb], -1), "ee_pos": ee_pos, "ee_rot": ee_rot, "gripper": gripper}


def make_batch(b=4, horizon=8, arms=1, n=64, dtype=torch.float64, seed=0):
    """A training batch: actions drift away from the current gripper pose."""
    obs = make_obs(b=b, n=n, arms=arms, dtype=dtype, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    steps = torch.linspace(0, 1, horizon, dtype=dtype)[None, :, None, None]
    direction = torch.randn(b, 1, arms, 3, generator=g, dtype=dtype) * 0.05
    pos = obs["ee_pos"][:, -1:, :, :] + steps * direction
    rot = obs["ee_rot"][:, -1:].expand(b, horizon, arms, 3, 3)
    grip = torch.where(steps > 0.5, 1.0, -1.0).expand(b, horizon, arms, 1).to(dtype)
    action = torch.cat([pos, rot.transpose(-1, -2).flatten(-2), grip], -1)
    return {**obs, "action": action}


# a small SDP (two encoder levels, 4 DDIM steps) for tests that run it end to end
SMALL_SDP = dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8,
                 encoder_heads=2, encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=4)

# tiny configurations of the baselines (4 DDIM steps), shared by the baseline, ablation and robustness tests
TINY_BASELINES = {
    "diffpo": dict(encoder_channels=(16, 32), encoder_out_channels=16, unet_dims=(16, 32), time_channels=16,
                   sampler="ddim", num_inference_steps=4),
    "dp3": dict(encoder_channels=(16, 32), encoder_out_channels=16, state_mlp=(16, 16), unet_dims=(16, 32),
                time_channels=16, num_inference_steps=4),
    "equibot": dict(encoder_channels=(8, 16), encoder_out_channels=8, encoder_k=8, unet_dims=(16, 32), time_channels=16,
                    cond_invariants=8, sampler="ddim", num_inference_steps=4),
}


def set_value(key, index, value):
    """An observation edit for bad-input tables: ``obs[key][index] = value`` on a copy."""
    def f(o):
        x = o[key].clone()
        x[index] = value
        return {**o, key: x}

    return f
