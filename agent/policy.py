"""Acting: greedy and epsilon-greedy actions from observations.

A network here is anything that answers ``q_values(obs) -> (N, A)`` for a batch of environment observations:
``agent.networks.QNetwork`` (torch) or ``agent.onnx_model.OnnxQNetwork`` (ONNX Runtime); both put the image
through the memory's uint8 quantisation first. Nothing here imports torch.
"""

from __future__ import annotations

import numpy as np


def q_values(net, obs: dict[str, np.ndarray]) -> np.ndarray:
    """Q(s, .) for a batch of observations: (N, A) float32."""
    return net.q_values(obs)


def best_allowed(q: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """argmax_a of ``q`` (N, A): [N] int64; over the ``allowed`` actions (N, A) bool alone where given (the first
    of equal values, as torch's argmax)."""
    if allowed is not None:
        q = np.where(np.asarray(allowed, dtype=bool), q, -np.inf)
    return q.argmax(axis=1).astype(np.int64)


def greedy_actions(net, obs: dict[str, np.ndarray], allowed: np.ndarray | None = None) -> np.ndarray:
    """argmax_a Q(s, a) for a batch of observations: [N] int64; over the ``allowed`` actions (N, A) bool alone
    where given (``agent.shield``, ``agent.navigator``)."""
    return best_allowed(q_values(net, obs), allowed)


def epsilon_greedy(net, obs: dict[str, np.ndarray], epsilon: float, n_actions: int,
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
