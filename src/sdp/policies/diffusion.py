"""DDPM training and DDIM / DDPM sampling through ``diffusers`` schedulers, shared by every diffusion policy; and
rectified flow (``prediction_type="flow"``, sampled by ``euler`` steps) beside them.

The schedulers' own per-coordinate ``clip_sample`` is always off (docs/design.md rule 2: it breaks rotation
equivariance), and so is thresholding. Sampling is a plain loop ``x <- step(denoise(x, t), t, x)`` over the scheduler's
timesteps; clipping of the clean-sample estimate is done here instead, by a function the policy chooses
(:meth:`NoiseScheduler.clip_prediction`): per coordinate for the non-equivariant baselines, by vector norm
(:func:`clip_pose13`) for the equivariant policies.

Rectified flow (Liu et al. 2023; the few-step route of E3Flow and EfficientFlow): ``x_t = (1 - s) x0 + s noise`` with
``s = (t + 1) / T`` on the same integer timesteps ``t`` as the diffusion schedule (so every denoiser's timestep
embedding is unchanged), the network regresses the velocity ``noise - x0``, and sampling integrates
``dx/ds = v`` from ``s = 1`` to ``0`` by Euler steps at the trailing timesteps. Every operation is linear in ``x``,
the noise and the prediction with scalar coefficients, so an equivariant denoiser and an isotropic Gaussian prior
keep the sampled distribution equivariant, exactly as with DDIM.

Why clip at all: squaredcos_cap_v2 caps the last beta at 0.999, so ``abar`` of the noisiest step is about 2.4e-7 and an
epsilon error there is amplified about 2000-fold in the clean-sample estimate of the first step. Without clipping a
trained policy's first DDIM step lands metres away.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch

__all__ = ["NoiseScheduler", "SAMPLERS", "FLOW_SAMPLERS", "PREDICTION_TYPES", "LOSS_WEIGHTINGS", "clip_pose13"]

SAMPLERS = ("ddim", "ddpm", "euler")
PREDICTION_TYPES = ("epsilon", "sample", "v_prediction", "flow")
FLOW_SAMPLERS = ("euler",)
"""The samplers of ``prediction_type="flow"``; every other prediction type takes the diffusion samplers."""
LOSS_WEIGHTINGS = ("none", "min_snr")


def clip_pose13(x: torch.Tensor, max_norm: float = 1.0, position_max_norm: float | None = None) -> torch.Tensor:
    """Equivariant clip of the ``(..., 13)`` layout ``[p, r0, r1, r2, g]``: every 3-vector scaled to norm
    ``<= max_norm`` (the position to ``position_max_norm`` if given: the largest normalised position norm of the data
    when positions are not scaled into the unit ball), the gripper clamped to ``[-max_norm, max_norm]``. Commutes with
    rotations (norms are invariant)."""
    v = x[..., :12].unflatten(-1, (4, 3))
    limit = torch.full((4, 1), float(max_norm), dtype=x.dtype, device=x.device)
    if position_max_norm is not None:
        limit[0] = float(position_max_norm)
    scale = (limit / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)).clamp(max=1.0)
    return torch.cat([(v * scale).flatten(-2), x[..., 12:].clamp(-max_norm, max_norm)], dim=-1)


class NoiseScheduler:
    """Forward noising for training and reverse sampling for inference.

    Args:
        num_train_timesteps: diffusion steps of training (100 in the paper).
        beta_schedule: ``diffusers`` schedule name (``squaredcos_cap_v2`` in the paper).
        prediction_type: ``epsilon`` (the network predicts the noise), ``sample`` (the clean sample),
            ``v_prediction`` (``v = sqrt(abar) eps - sqrt(1 - abar) x0``) or ``flow`` (rectified flow: the velocity
            ``eps - x0`` of ``x_s = (1 - s) x0 + s eps``, ``s = (t + 1) / T``; module docstring).
    """

    def __init__(self, num_train_timesteps: int = 100, beta_schedule: str = "squaredcos_cap_v2",
                 prediction_type: str = "epsilon"):
        from diffusers import DDIMScheduler, DDPMScheduler

        if prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"prediction_type must be one of {PREDICTION_TYPES}, got {prediction_type!r}")
        self.flow = prediction_type == "flow"
        common = dict(num_train_timesteps=num_train_timesteps, beta_schedule=beta_schedule, clip_sample=False,
                      prediction_type="epsilon" if self.flow else prediction_type)
        self.num_train_timesteps = num_train_timesteps
        self.prediction_type = prediction_type
        self.ddpm = DDPMScheduler(**common, variance_type="fixed_small", thresholding=False)
        self.ddim = DDIMScheduler(**common, set_alpha_to_one=True, steps_offset=0, thresholding=False,
                                  timestep_spacing="trailing")  # first step at the noisiest t
        self._timesteps: dict[tuple[int, str], tuple[int, ...]] = {}

    def timesteps(self, num_inference_steps: int, sampler: str = "ddim") -> tuple[int, ...]:
        """The timesteps, noisiest first, that :meth:`sample` with ``sampler`` and ``num_inference_steps`` steps visits
        (one per step: the ``t`` its ``denoise`` calls receive).

        Pure: the spacing is computed by a copy of the sampler's ``diffusers`` scheduler (and remembered per argument
        pair), so the sampling state of this one is left as it is."""
        self._check_sampler(sampler)
        key = (int(num_inference_steps), sampler)
        if key not in self._timesteps and sampler == "euler":  # trailing: the first step at s = 1
            n, k = self.num_train_timesteps, key[0]
            self._timesteps[key] = tuple(int(round(n - 1 - i * n / k)) for i in range(k))
        if key not in self._timesteps:
            sched = copy.deepcopy(self.ddim if sampler == "ddim" else self.ddpm)
            sched.set_timesteps(key[0])
            self._timesteps[key] = tuple(int(t) for t in sched.timesteps)
        return self._timesteps[key]

    def _check_sampler(self, sampler: str) -> None:
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; choose one of {SAMPLERS}")
        if self.flow != (sampler in FLOW_SAMPLERS):
            kind = "flow" if self.flow else self.prediction_type
            allowed = FLOW_SAMPLERS if self.flow else tuple(x for x in SAMPLERS if x not in FLOW_SAMPLERS)
            raise ValueError(f"prediction_type {kind!r} is sampled by {allowed}, got sampler {sampler!r}")

    def flow_level(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """Rectified flow's noise level ``s = (t + 1) / T`` shaped to broadcast against ``like (B, ...)``."""
        s = (t.to(device=like.device, dtype=like.dtype) + 1) / self.num_train_timesteps
        return s.reshape(-1, *([1] * (like.dim() - 1)))

    def sample_timesteps(self, batch: int, device: torch.device,
                         generator: torch.Generator | None = None) -> torch.Tensor:
        """Uniform training timesteps ``(B,)`` in ``[0, num_train_timesteps)``."""
        return torch.randint(0, self.num_train_timesteps, (batch,), device=device, generator=generator)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``sqrt(abar_t) x0 + sqrt(1 - abar_t) noise`` (flow: ``(1 - s) x0 + s noise``); ``x0, noise (B, ...)``,
        ``t (B,)``."""
        if self.flow:
            s = self.flow_level(t, x0)
            return (1 - s) * x0 + s * noise
        abar = self.ddpm.alphas_cumprod.to(device=x0.device, dtype=x0.dtype)[t]
        abar = abar.reshape(-1, *([1] * (x0.dim() - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def clip_prediction(self, pred: torch.Tensor, x: torch.Tensor, t: torch.Tensor,
                        clip: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """The prediction whose clean-sample estimate is ``clip(x0)``, ``x0 = (x - sqrt(1 - abar) eps) / sqrt(abar)``.

        ``x (B, ...)`` is the noisy sample at steps ``t (B,)``, ``pred`` the network output (noise or clean sample as
        ``prediction_type``). For ``epsilon`` returns ``(x - sqrt(abar) clip(x0)) / sqrt(1 - abar)``, which is what
        diffusers does internally with ``clip_sample=True``; ``clip`` decides what is preserved.
        """
        return self.prediction_from_clean(clip(self.clean_estimate(pred, x, t)), x, t)

    def clean_estimate(self, pred: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The clean-sample estimate ``x0`` of the network output ``pred`` at the noisy sample ``x (B, ...)``, steps
        ``t (B,)``."""
        if self.prediction_type == "sample":
            return pred
        if self.flow:  # x = x0 + s v
            return x - self.flow_level(t, x) * pred
        abar = self.signal_level(t, x)
        if self.prediction_type == "v_prediction":  # x0 = sqrt(abar) x - sqrt(1 - abar) v
            return abar.sqrt() * x - (1 - abar).sqrt() * pred
        return (x - (1 - abar).sqrt() * pred) / abar.sqrt()

    def prediction_from_clean(self, x0: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The network output (``prediction_type``) whose clean-sample estimate at ``x``, ``t`` is ``x0``: the
        inverse of :meth:`clean_estimate`."""
        if self.prediction_type == "sample":
            return x0
        if self.flow:
            return (x - x0) / self.flow_level(t, x)
        abar = self.signal_level(t, x)
        if self.prediction_type == "v_prediction":
            return (abar.sqrt() * x - x0) / (1 - abar).sqrt()
        return (x - abar.sqrt() * x0) / (1 - abar).sqrt()

    def signal_level(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """``abar_t`` (flow: ``(1 - s)^2``, the squared signal coefficient) shaped to broadcast against
        ``like (B, ...)``."""
        if self.flow:
            return (1 - self.flow_level(t, like)).square()
        abar = self.ddpm.alphas_cumprod.to(device=like.device, dtype=like.dtype)[t]
        return abar.reshape(-1, *([1] * (like.dim() - 1)))

    def target(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor | None = None) -> torch.Tensor:
        """What the network regresses: the noise (``epsilon``), the clean sample (``sample``), ``v`` (needs ``t``) or
        the flow's velocity ``noise - x0``."""
        if self.prediction_type == "epsilon":
            return noise
        if self.flow:
            return noise - x0
        if self.prediction_type == "sample":
            return x0
        if t is None:
            raise ValueError("the v_prediction target needs the timesteps t")
        abar = self.signal_level(t, x0)
        return abar.sqrt() * noise - (1 - abar).sqrt() * x0

    def loss(self, pred: torch.Tensor, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor,
             weighting: str = "none", gamma: float = 5.0) -> torch.Tensor:
        """Mean squared error of ``pred`` against :meth:`target`, per sample weighted by ``weighting``.

        ``min_snr`` (Hang et al. 2023): the weight that makes every sample count as ``min(SNR_t, gamma)`` times its
        clean-sample error, ``SNR_t = abar / (1 - abar)``; it keeps the irreducible error of the noisiest steps from
        dominating. ``none``: the plain mean."""
        err = (pred - self.target(x0, noise, t)).square()
        if weighting == "none":
            return err.mean()
        if weighting != "min_snr":
            raise ValueError(f"unknown loss weighting {weighting!r}; choose one of {LOSS_WEIGHTINGS}")
        if self.flow:
            raise ValueError("loss weighting 'min_snr' is defined for the diffusion targets, not for 'flow'")
        abar = self.ddpm.alphas_cumprod.to(device=x0.device, dtype=x0.dtype)[t]
        snr = abar / (1 - abar)
        # error of the target per unit of clean-sample error: 1 (sample), SNR (epsilon), 1 + SNR (v)
        per_x0 = {"sample": torch.ones_like(snr), "epsilon": snr, "v_prediction": 1 + snr}[self.prediction_type]
        w = snr.clamp(max=gamma) / per_x0
        return (err.flatten(1).mean(1) * w).mean()

    @torch.no_grad()
    def sample(self, denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], initial_noise: torch.Tensor,
               num_inference_steps: int = 8, sampler: str = "ddim", eta: float = 0.0,
               generator: torch.Generator | None = None,
               clip: Callable[[torch.Tensor], torch.Tensor] | None = None) -> torch.Tensor:
        """Run the reverse process from ``initial_noise (B, ...)``; ``denoise(x, t (B,)) -> prediction`` like ``x``.

        ``clip``: applied to the clean-sample estimate of every step (:meth:`clip_prediction`); ``None`` disables it.

        ``ddim`` with ``eta = 0`` is deterministic given the initial noise (the equivariance tests rely on it); ``ddpm``
        draws fresh noise at every step from ``generator`` and always runs ``num_train_timesteps`` steps when
        ``num_inference_steps`` equals it. ``euler`` (flow): ``x <- x + (s_next - s) v`` at the :meth:`timesteps`,
        the last step to ``s = 0``; deterministic.
        """
        self._check_sampler(sampler)
        if sampler == "euler":
            return self._euler(denoise, initial_noise, num_inference_steps, clip)
        sched = self.ddim if sampler == "ddim" else self.ddpm
        sched.set_timesteps(num_inference_steps)
        x = initial_noise
        b = x.shape[0]
        for t in sched.timesteps:
            tb = torch.full((b,), int(t), device=x.device, dtype=torch.long)
            pred = denoise(x, tb)
            if clip is not None:
                pred = self.clip_prediction(pred, x, tb, clip)
            if sampler == "ddim":
                x = sched.step(pred, int(t), x, eta=eta, generator=generator).prev_sample
            else:
                x = sched.step(pred, int(t), x, generator=generator).prev_sample
        return x

    def _euler(self, denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], x: torch.Tensor, steps: int,
               clip: Callable[[torch.Tensor], torch.Tensor] | None) -> torch.Tensor:
        """Euler integration of the flow from ``s = 1`` (``x``, the initial noise) to ``s = 0``."""
        ts = self.timesteps(steps, "euler")
        b = x.shape[0]
        for i, t in enumerate(ts):
            tb = torch.full((b,), t, device=x.device, dtype=torch.long)
            pred = denoise(x, tb)
            if clip is not None:
                pred = self.clip_prediction(pred, x, tb, clip)
            s = (t + 1) / self.num_train_timesteps
            s_next = (ts[i + 1] + 1) / self.num_train_timesteps if i + 1 < len(ts) else 0.0
            x = x + (s_next - s) * pred
        return x
