"""Double DQN (van Hasselt et al. 2016) as the paper uses it: the online network picks
argmax_a' Q(s', a'), the target network values it; Huber loss; Adam; soft target updates."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def double_dqn_target(reward: torch.Tensor, terminated: torch.Tensor, next_q_online: torch.Tensor,
                      next_q_target: torch.Tensor, gamma: float | torch.Tensor,
                      next_allowed: torch.Tensor | None = None) -> torch.Tensor:
    """y = r + gamma * (1 - terminated) * Q_target(s', argmax_a' Q_online(s', a')).   All [B] but Q [B, A].

    ``gamma`` is the bootstrap's discount: a float, or [B] (gamma ** n for n-step returns). ``next_allowed``
    [B, A] bool: a' ranges over the actions allowed in s' alone (``agent.shield``; the policy cannot take the
    others there).
    """
    if next_allowed is not None:
        next_q_online = next_q_online.masked_fill(~next_allowed, -torch.inf)
    best = next_q_online.argmax(dim=1, keepdim=True)  # [B, 1]
    value = next_q_target.gather(1, best).squeeze(1)  # [B]
    return reward + gamma * (1.0 - terminated.float()) * value


@torch.no_grad()
def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau online, in place (no allocation per call)."""
    t_params = list(target.parameters())
    torch._foreach_lerp_(t_params, list(online.parameters()), tau)


def make_optimizer(net: nn.Module, lr: float) -> torch.optim.Optimizer:
    try:
        return torch.optim.Adam(net.parameters(), lr=lr, fused=True)
    except (RuntimeError, TypeError):  # fused not available for this device / build
        return torch.optim.Adam(net.parameters(), lr=lr)


def to_tensors(batch: dict) -> dict[str, torch.Tensor]:
    """Replay batch (uint8 images) -> float tensors."""
    out = {
        "image": torch.from_numpy(batch["image"]).float().div_(255.0),
        "next_image": torch.from_numpy(batch["next_image"]).float().div_(255.0),
        "action": torch.from_numpy(batch["action"]),
        "reward": torch.from_numpy(batch["reward"]),
        "terminated": torch.from_numpy(batch["terminated"]),
        "steps": torch.from_numpy(batch["steps"]),
        "scalars": torch.from_numpy(batch["scalars"]),
        "next_scalars": torch.from_numpy(batch["next_scalars"]),
    }
    return out


def ddqn_update(online: nn.Module, target: nn.Module, optimizer: torch.optim.Optimizer, batch: dict[str, torch.Tensor],
                gamma: float, tau: float) -> float:
    """One learning step on a batch (n-step when ``batch["steps"]`` > 1; with ``batch["next_allowed"]``, the
    shield's actions in s' alone); returns the loss."""
    with torch.no_grad():
        next_online = online(batch["next_image"], batch["next_scalars"])  # [B, A]
        next_target = target(batch["next_image"], batch["next_scalars"])  # [B, A]
        discount = torch.pow(gamma, batch["steps"].float())  # [B] gamma ** n (one-step: exactly gamma)
        y = double_dqn_target(batch["reward"], batch["terminated"], next_online, next_target, discount,
                              batch.get("next_allowed"))  # [B]
    q = online(batch["image"], batch["scalars"]).gather(1, batch["action"].unsqueeze(1)).squeeze(1)  # [B]
    loss = F.smooth_l1_loss(q, y)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    soft_update(target, online, tau)
    return loss.item()
