"""Pointwise-in-time invertible layers: ActNorm and the LU 1x1 convolution.

Contract shared by every invertible module in this package: ``forward(x)``
and ``inverse(y)`` on (B, C, T) tensors, ``inverse(forward(x)) == x`` up to
float error. No log-determinant is returned: the M-PFN is trained with
style-transfer losses, not by likelihood.

Reference: Kingma & Dhariwal 2018, "Glow: Generative flow with invertible
1x1 convolutions" (ActNorm, LU-parameterised invertible 1x1 convolution).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class ActNorm(nn.Module):
    """Per-channel affine map ``y = (x + bias) * exp(log_scale)``.

    Initialised from data on the first forward call in training mode so the
    output has zero mean and unit std per channel. The initial std is floored
    at ``min_std``: a channel that never moves would otherwise be amplified
    a millionfold (DESIGN.md). The ``initialised`` flag is a buffer, so it is
    saved in the state_dict and a reloaded model never re-initialises.
    """

    def __init__(self, channels: int, min_std: float = 0.1) -> None:
        super().__init__()
        self.min_std = min_std
        self.bias = nn.Parameter(torch.zeros(1, channels, 1))
        self.log_scale = nn.Parameter(torch.zeros(1, channels, 1))
        self.register_buffer("initialised", torch.tensor(False))

    @torch.no_grad()
    def initialise(self, x: Tensor) -> None:
        """Set bias and scale from x (B, C, T): mean/std over batch and time."""
        mean = x.mean(dim=(0, 2), keepdim=True)  # (1, C, 1)
        std = x.var(dim=(0, 2), keepdim=True, unbiased=False).sqrt()
        std = std.clamp_min(self.min_std)
        self.bias.copy_(-mean)
        self.log_scale.copy_(-std.log())
        self.initialised.fill_(True)

    def forward(self, x: Tensor) -> Tensor:
        """(B, C, T) -> (B, C, T)."""
        if self.training and not bool(self.initialised):
            self.initialise(x)
        return (x + self.bias) * self.log_scale.exp()

    def inverse(self, y: Tensor) -> Tensor:
        """(B, C, T) -> (B, C, T)."""
        return y * torch.exp(-self.log_scale) - self.bias


class InvConv1x1(nn.Module):
    """Invertible channel mixing ``y = W x`` with ``W = P L (U + diag(s))``.

    P is a fixed permutation (buffer), L unit lower-triangular, U strictly
    upper-triangular, s = sign * exp(log_s) with the sign fixed (buffer) so W
    stays invertible. Initialised from a random orthogonal matrix drawn from
    the global RNG (deterministic under ``torch.manual_seed``).
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        q, _ = torch.linalg.qr(torch.randn(channels, channels, dtype=torch.float64))
        perm, lower, upper = torch.linalg.lu(q)
        diag = torch.diagonal(upper)
        self.register_buffer("perm", perm.float())
        self.register_buffer("sign_s", torch.sign(diag).float())
        self.register_buffer("lower_mask", torch.tril(torch.ones(channels, channels), -1))
        self.lower = nn.Parameter(lower.float() * self.lower_mask)
        self.upper = nn.Parameter(torch.triu(upper, 1).float())
        self.log_s = nn.Parameter(diag.abs().log().float())

    def _factors(self) -> tuple[Tensor, Tensor, Tensor]:
        """P, L (unit lower-triangular), U (upper, diagonal s), all (C, C) float64.

        Built in float64 whatever the model's dtype: W and W^-1 are then each
        rounded once to float32, which keeps a float32 round trip near 1e-6;
        applying the float32 factors one by one measured 2.5e-5 per step.
        """
        f64 = torch.float64
        mask = self.lower_mask.to(f64)
        eye = torch.eye(mask.shape[0], dtype=f64, device=mask.device)
        lower = self.lower.to(f64) * mask + eye
        # mask.T is the strictly-upper mask; masking keeps U triangular under training.
        diag = self.sign_s.to(f64) * self.log_s.to(f64).exp()
        upper = self.upper.to(f64) * mask.T + torch.diag(diag)
        return self.perm.to(f64), lower, upper

    def weight(self) -> Tensor:
        """W = P L U, (C, C) float64."""
        perm, lower, upper = self._factors()
        return perm @ lower @ upper

    def inverse_weight(self) -> Tensor:
        """W^-1 = U^-1 L^-1 P^T by two triangular solves, (C, C) float64."""
        perm, lower, upper = self._factors()
        w = torch.linalg.solve_triangular(lower, perm.T, upper=False, unitriangular=True)
        return torch.linalg.solve_triangular(upper, w, upper=True)

    def forward(self, x: Tensor) -> Tensor:
        """(B, C, T) -> (B, C, T)."""
        return torch.matmul(self._cached("weight", x), x)

    def inverse(self, y: Tensor) -> Tensor:
        """(B, C, T) -> (B, C, T)."""
        return torch.matmul(self._cached("inverse_weight", y), y)

    def _cached(self, which: str, like: Tensor) -> Tensor:
        """``weight()`` or ``inverse_weight()`` in ``like``'s dtype. Without gradients it is kept until a
        factor changes (their version counters): rebuilding W and solving for W^-1 in float64 at every
        call was a fifth of a short clip's inference."""
        if torch.is_grad_enabled():
            return getattr(self, which)().to(like.dtype)
        key = (which, like.dtype, like.device) + tuple((p._version, p.data_ptr()) for p in
                                                       (self.lower, self.upper, self.log_s, self.perm, self.sign_s))
        cache = self.__dict__.setdefault("_weight_cache", {})
        hit = cache.get(which)
        if hit is None or hit[0] != key:
            hit = cache[which] = (key, getattr(self, which)().to(like.dtype))
        return hit[1]
