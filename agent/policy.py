"""Acting: greedy and epsilon-greedy actions from observations, with the memory's quantisation."""

from __future__ import annotations

import numpy as np
import torch

from agent.networks import QNetwork
from agent.replay import quantize


def obs_to_tensors(obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Batched env observation -> network inputs (the image goes through uint8, as in the replay)."""
    image = torch.from_numpy(quantize(obs["image"])).float().div_(255.0)
    scalars = torch.from_numpy(obs["scalars"]) if "scalars" in obs else None
    return image, scalars


@torch.no_grad()
def q_values(net: QNetwork, obs: dict[str, np.ndarray]) -> np.ndarray:
    """Q(s, .) for a batch of observations: (N, A) float32."""
    image, scalars = obs_to_tensors(obs)
    return net(image, scalars).numpy()


def best_allowed(q: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """argmax_a of ``q`` (N, A): [N] int64; over the ``allowed`` actions (N, A) bool alone where given (the first
    of equal values, as torch's argmax)."""
    if allowed is not None:
        q = np.where(np.asarray(allowed, dtype=bool), q, -np.inf)
    return q.argmax(axis=1).astype(np.int64)


def greedy_actions(net: QNetwork, obs: dict[str, np.ndarray], allowed: np.ndarray | None = None) -> np.ndarray:
    """argmax_a Q(s, a) for a batch of observations: [N] int64; over the ``allowed`` actions (N, A) bool alone
    where given (``agent.shield``, ``agent.navigator``)."""
    return best_allowed(q_values(net, obs), allowed)


def epsilon_greedy(net: QNetwork, obs: dict[str, np.ndarray], epsilon: float, n_actions: int,
                   rng: np.random.Generator, allowed: np.ndarray | None = None) -> np.ndarray:
    """Greedy, or with probability ``epsilon`` an action drawn uniformly (among the ``allowed`` (N, A) alone
    where given: ``agent.shield``)."""
    actions = greedy_actions(net, obs, allowed)
    explore = rng.random(actions.shape[0]) < epsilon
    if allowed is None:
        actions[explore] = rng.integers(0, n_actions, int(explore.sum()))
        return actions
    for i in np.flatnonzero(explore):
        choices = np.flatnonzero(allowed[i])
        actions[i] = choices[rng.integers(0, choices.size)]
    return actions


def linear_epsilon(step: int, start: float, end: float, anneal_steps: int) -> float:
    """Linear from ``start`` to ``end`` over ``anneal_steps``, then ``end`` (the paper's schedule)."""
    if anneal_steps <= 0:
        return end
    return end + (start - end) * max(0.0, 1.0 - step / anneal_steps)
