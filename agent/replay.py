"""Replay memory for batched environments, frames stored once as uint8.

Rows are time, columns the N vehicles of the vector env: row t holds the observation at t and the
action taken from it, its reward and whether it ended the episode by termination. The next state
of row t is row t + 1 of the same column, so each image is stored once (not once as s and again as
s'). A row whose step was an autoreset step (NEXT_STEP mode: the step after an episode's end) is
marked invalid and never sampled; nor is the newest row, whose successor is not yet written.
Truncated rows are valid and bootstrap; terminated rows do not.

``sample(n_step=n)`` gives n-step transitions (Sutton 1988; Rainbow's multi-step returns, not in the
paper): the discounted sum of up to n rewards along the same column, cut at the first terminated
step (no bootstrap) or before the first row that is no transition (an episode's end by truncation,
or the newest row), with ``steps`` the number of rewards summed, so that the bootstrap discount is
gamma ** steps. ``n_step=1`` is the one-step transition, unchanged.
"""

from __future__ import annotations

import numpy as np


def quantize(image: np.ndarray) -> np.ndarray:
    """float image in [0, 1] -> uint8 (the agent sees exactly what the memory stores)."""
    return np.rint(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)


class ReplayMemory:
    def __init__(self, capacity: int, num_envs: int, image_shape: tuple[int, ...], n_scalars: int,
                 seed: int | np.random.SeedSequence = 0):
        self.rows = max(capacity // num_envs, 2)
        self.num_envs = num_envs
        self.image = np.zeros((self.rows, num_envs, *image_shape), dtype=np.uint8)
        self.scalars = np.zeros((self.rows, num_envs, n_scalars), dtype=np.float32)
        self.action = np.zeros((self.rows, num_envs), dtype=np.int64)
        self.reward = np.zeros((self.rows, num_envs), dtype=np.float32)
        self.terminated = np.zeros((self.rows, num_envs), dtype=bool)
        self.valid = np.zeros((self.rows, num_envs), dtype=bool)
        self.ptr = 0
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return int(self.valid.sum())

    def add_observation(self, image_u8: np.ndarray, scalars: np.ndarray | None) -> None:
        """Store the observation at the current row (the successor of the previous row)."""
        self.image[self.ptr] = image_u8
        if scalars is not None:
            self.scalars[self.ptr] = scalars
        self.valid[self.ptr] = False

    def add_step(self, action: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
                 is_transition: np.ndarray) -> None:
        """Record what happened from the current row's observation, then move to the next row."""
        self.action[self.ptr] = action
        self.reward[self.ptr] = reward
        self.terminated[self.ptr] = terminated
        self.valid[self.ptr] = is_transition
        self.ptr = (self.ptr + 1) % self.rows
        self.valid[self.ptr] = False  # its successor row is about to be overwritten

    def sample(self, batch_size: int, n_step: int = 1, gamma: float = 1.0):
        """A uniform batch of valid transitions: dict of arrays (image and next_image uint8).

        ``reward`` is the n-step return, ``next_*`` the observation it bootstraps from, ``steps`` the
        number of rewards in it (1 for ``n_step=1``), ``terminated`` whether it ended in a terminal step.
        """
        flat = np.flatnonzero(self.valid.reshape(-1))
        if flat.size == 0:
            raise ValueError("the replay memory holds no complete transition yet")
        pick = flat[self.rng.integers(0, flat.size, batch_size)]
        t, e = np.divmod(pick, self.num_envs)
        t1 = (t + 1) % self.rows
        reward, terminated = self.reward[t, e], self.terminated[t, e]
        steps = np.ones(batch_size, dtype=np.int64)
        if n_step > 1:
            reward = reward.copy()
            going = ~terminated & self.valid[t1, e]  # the next row is a transition of the same episode
            for k in range(1, n_step):
                if not going.any():
                    break
                row = t1[going]
                reward[going] += np.float32(gamma ** k) * self.reward[row, e[going]]
                steps[going] += 1
                terminated = terminated | (going & self.terminated[t1, e])
                t1 = np.where(going, (t1 + 1) % self.rows, t1)
                going &= ~terminated & self.valid[t1, e]
        return {
            "image": self.image[t, e], "scalars": self.scalars[t, e], "action": self.action[t, e],
            "reward": reward, "terminated": terminated, "steps": steps,
            "next_image": self.image[t1, e], "next_scalars": self.scalars[t1, e],
        }

    # ---- persistence (for resuming a killed run)
    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("image", "scalars", "action", "reward", "terminated", "valid")} | {
            "ptr": self.ptr, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        for k in ("image", "scalars", "action", "reward", "terminated", "valid"):
            if getattr(self, k).shape != state[k].shape:
                raise ValueError(f"replay {k} has shape {state[k].shape}, expected {getattr(self, k).shape}")
            getattr(self, k)[...] = state[k]
        self.ptr = int(state["ptr"])
        self.rng.bit_generator.state = state["rng"]
