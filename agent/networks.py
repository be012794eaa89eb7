"""Q-networks for the three states, built from the observation space (they size themselves).

One branch per observation key, joined into one head (SB3's CombinedExtractor):

- ``image`` (C, H, W): Conv 32@4x4 stride 4 -> Conv 64@3x3 stride 2 -> Conv 64@1x1 -> flatten (the
  paper's CNN, its input and output adapted; the flattened size comes from a dummy forward pass).
- ``scalars`` (S,): a narrow Linear(S, 64) + ReLU ("the scalars enter a narrow layer and join the
  image features").
- head: concat -> Dense 512 -> Dense n_actions; or, with ``dueling`` (Wang et al. 2016, not in the
  paper), Dense 512 -> a value V(s) and advantages A(s, a), Q = V + A - mean_a A (one shared hidden
  layer, so it costs 513 weights, not a second 512-wide stream).

Weight counts (``count_parameters``; ``docs/networks.md`` compares them with the paper's):
CNN 1,204,899 (the paper's 1,495,779 came from Keras running the 3x3 and 1x1 convolutions
channels-last on a channels-first tensor, which flattened 2,880 features instead of 2,304).
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from agent.replay import quantize

SCALAR_WIDTH = 64
HEAD_WIDTH = 512


class QNetwork(nn.Module):
    """Q(s, .) for a Dict observation space with ``image`` and optionally ``scalars``."""

    def __init__(self, observation_space: spaces.Dict, n_actions: int, dueling: bool = False):
        super().__init__()
        c, h, w = observation_space["image"].shape
        self.image = nn.Sequential(
            nn.Conv2d(c, 32, 4, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 1, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        # channels-last weights: oneDNN's convolutions run faster (JNN-3D: 122 -> 130 updates/s, measured interleaved)
        self.image.to(memory_format=torch.channels_last)
        with torch.no_grad():
            n_image = self.image(torch.zeros(1, c, h, w)).shape[1]
        self.has_scalars = "scalars" in observation_space.spaces
        n_scalar_in = observation_space["scalars"].shape[0] if self.has_scalars else 0
        self.scalars = nn.Sequential(nn.Linear(n_scalar_in, SCALAR_WIDTH), nn.ReLU()) if self.has_scalars else None
        joined = n_image + (SCALAR_WIDTH if self.has_scalars else 0)
        self.dueling = dueling
        if dueling:
            self.head = nn.Sequential(nn.Linear(joined, HEAD_WIDTH), nn.ReLU())
            self.value = nn.Linear(HEAD_WIDTH, 1)
            self.advantage = nn.Linear(HEAD_WIDTH, n_actions)
        else:
            self.head = nn.Sequential(nn.Linear(joined, HEAD_WIDTH), nn.ReLU(), nn.Linear(HEAD_WIDTH, n_actions))

    def forward(self, image: torch.Tensor, scalars: torch.Tensor | None = None) -> torch.Tensor:
        """image [B, C, H, W] float in [0, 1], scalars [B, S] -> Q-values [B, A]."""
        x = self.image(image)
        if self.has_scalars:
            x = torch.cat([x, self.scalars(scalars)], dim=1)
        if not self.dueling:
            return self.head(x)
        hidden = self.head(x)
        advantage = self.advantage(hidden)
        return self.value(hidden) + advantage - advantage.mean(dim=1, keepdim=True)

    @torch.no_grad()
    def q_values(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Q(s, .) for a batch of environment observations: (N, A) float32 (``agent.policy``'s interface)."""
        return self(*obs_to_tensors(obs)).numpy()


def obs_to_tensors(obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Batched env observation -> network inputs (the image goes through uint8, as in the replay)."""
    image = torch.from_numpy(quantize(obs["image"])).float().div_(255.0)
    scalars = torch.from_numpy(obs["scalars"]) if "scalars" in obs else None
    return image, scalars


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
