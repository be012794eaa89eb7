"""Training and evaluation figures in the paper's style."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.draw import OTHER_OUTCOME_COLOR, OUTCOME_COLORS, save  # noqa: E402


def learning_curve(episodes: list[dict], cfg, out: str | Path, title: str = "", validation: list[dict] = ()) -> Path:
    """Each episode's return at its end step (light) and the mean of the last 100 (dark); the end of
    the epsilon annealing as a dotted line (the paper's Figures 6a and 7); with ``validation`` rows
    (``agent.train``'s ``validation.csv``), their success rate on a second axis."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if validation:
        right = ax.twinx()
        right.plot([float(r["step"]) for r in validation], [100 * float(r["success_rate"]) for r in validation],
                   "o-", color="#1a9e1a", ms=4, lw=1.2, label="validation success")
        right.set_ylabel("validation success (%)", color="#1a9e1a")
        right.set_ylim(0, 100)
        right.legend(loc="upper left", fontsize=8)
    if episodes:
        steps = np.array([float(e["end_step"]) for e in episodes])
        returns = np.array([float(e["return"]) for e in episodes])
        mean100 = np.array([returns[max(0, i - 99):i + 1].mean() for i in range(len(returns))])
        ax.plot(steps, returns, color="#9ecae1", lw=0.6, label="episode return")
        ax.plot(steps, mean100, color="#08519c", lw=1.8, label="mean of 100 episodes")
    ax.axvline(cfg.epsilon_anneal_steps, color="k", ls=":", lw=1.2, label="end of annealing")
    ax.set_xlabel("training step")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, out)


def episode_scatter(returns, outcomes, out: str | Path, title: str = "") -> Path:
    """One dot per test episode: green success, red failure, yellow timeout (paper Figures 6b, 6c, 8)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(1, len(returns) + 1)
    ax.scatter(x, returns, c=[OUTCOME_COLORS.get(o, OTHER_OUTCOME_COLOR) for o in outcomes], s=16)
    ax.set_xlabel("test episode")
    ax.set_ylabel("return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, out)
