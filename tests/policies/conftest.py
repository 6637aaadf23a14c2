"""Fixtures of the policy tests."""

import pytest


@pytest.fixture
def tiny_sdp_kwargs():
    return dict(n_points=64, horizon=8, n_action_steps=4, encoder_channels=(8, 16), encoder_out_channels=8,
                encoder_heads=2, encoder_k=8, unet_dims=(8, 16), time_channels=8, num_inference_steps=4)
