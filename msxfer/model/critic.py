"""A frozen critic that judges decoded motion: style and content classifiers on model features.

The paper's losses (eq. 4-9) only look at latents. DESIGN.md measured that they leave the output
no more stylised than an untrained flow does. The critic adds losses on the decoded output: does it
read as the target style, and is it still the content's kind of motion? The critic is trained once
on real training clips, before the flow, and then frozen. Input noise and dropout make it hard for
the flow to fool it with perturbations that no other classifier would see.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F


class Critic(nn.Module):
    """Temporal conv net: features ``x (B, C, T)`` -> style logits ``(B, S)``, content logits ``(B, K)``."""

    def __init__(self, channels: int, n_styles: int, n_contents: int, width: int = 96, dropout: float = 0.3):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv1d(channels, width, 5, padding=2), nn.LeakyReLU(0.2), nn.Dropout(dropout),
            nn.Conv1d(width, width, 5, padding=2, stride=2), nn.LeakyReLU(0.2), nn.Dropout(dropout),
            nn.Conv1d(width, width, 5, padding=2, stride=2), nn.LeakyReLU(0.2),
        )
        self.style_head = nn.Linear(2 * width, n_styles)
        self.content_head = nn.Linear(2 * width, max(n_contents, 1))

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        h = self.body(x)  # (B, W, T/4)
        g = torch.cat([h.mean(-1), h.std(-1)], dim=1)  # (B, 2W): both level and variation
        return self.style_head(g), self.content_head(g)


def train_critic(x: Tensor, style: Tensor, content: Tensor, n_styles: int, n_contents: int,
                 steps: int = 600, batch: int = 64, noise: float = 0.1, seed: int = 0) -> Critic:
    """Fit a Critic on real clips ``x (N, C, T)`` with labels (content -1 = unknown), then freeze it."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    critic = Critic(x.shape[1], n_styles, n_contents)
    opt = torch.optim.Adam(critic.parameters(), lr=1e-3, weight_decay=1e-4)
    critic.train()
    for _ in range(steps):
        idx = torch.randint(0, len(x), (batch,), generator=gen)
        xb = x[idx] + noise * torch.randn(x[idx].shape, generator=gen)
        s_logit, c_logit = critic(xb)
        loss = F.cross_entropy(s_logit, style[idx]) + _content_ce(c_logit, content[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    critic.eval()
    for p in critic.parameters():
        p.requires_grad_(False)
    return critic


def _content_ce(logits: Tensor, labels: Tensor) -> Tensor:
    if (labels >= 0).any():
        return F.cross_entropy(logits, labels, ignore_index=-1)
    return logits.sum() * 0.0


@torch.no_grad()
def critic_accuracy(critic: Critic, x: Tensor, style: Tensor, content: Tensor) -> tuple[float, float]:
    """Style and content accuracy of ``critic`` on clips ``x`` (for the training log)."""
    s_logit, c_logit = critic(x)
    s_acc = (s_logit.argmax(1) == style).float().mean().item()
    known = content >= 0
    c_acc = (c_logit.argmax(1)[known] == content[known]).float().mean().item() if known.any() else float("nan")
    return s_acc, c_acc


def critic_losses(critic: Critic, y: Tensor, target_style: Tensor, content: Tensor,
                  style_weight: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Cross-entropies of the decoded output ``y``: target style, and the content's own label.
    ``style_weight (B,)``: each output's share in the style term (its strength), None for equal."""
    s_logit, c_logit = critic(y)
    if style_weight is None:
        style = F.cross_entropy(s_logit, target_style)
    else:
        style = (F.cross_entropy(s_logit, target_style, reduction="none") * style_weight).sum() \
            / style_weight.sum().clamp_min(1e-6)
    return style, _content_ce(c_logit, content)
