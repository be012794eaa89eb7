"""A network that keeps every observation it is asked about (``agent.policy``'s interface): the observations an
evaluation showed it, for a parity check of another network on them (tests, benches)."""

from __future__ import annotations

import numpy as np


class RecordedNetwork:
    """``net`` answering ``q_values``, each batch of observations it is shown kept in ``seen``."""

    def __init__(self, net):
        self.net, self.seen = net, []

    def q_values(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.seen.append({k: v.copy() for k, v in obs.items()})
        return self.net.q_values(obs)

    def batch(self) -> dict[str, np.ndarray]:
        """Every observation seen, as one batch."""
        return {k: np.concatenate([o[k] for o in self.seen]) for k in self.seen[0]}
