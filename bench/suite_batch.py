"""A suite's episodes in one batch, set up as ``agent.evaluate --suite`` flies them, for the bench scripts that fly
them with their own loop to look inside (``drone_encounters.py``, ``failures.py``): the flags they share and the
batch they start from."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from agent import suite
from agent.checkpoint import load_model
from agent.navigator import Navigator, navigation_for
from sim.env import DeliveryVecEnv
from sim.mission import load_sensors, with_sensors
from sim.mission_loader import resolve_mission

REPO = Path(__file__).resolve().parent.parent


def add_suite_flags(p: argparse.ArgumentParser, sensors: str | None) -> None:
    """``--suite``, ``--addresses-per-world``, ``--seed``, ``--mission``, ``--sensors`` (default ``sensors``) and
    ``--model`` (default the shipped generalist)."""
    p.add_argument("--suite", required=True, help="FAMILY:A-B (validation worlds: this looks into failures)")
    p.add_argument("--addresses-per-world", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mission", default="missions/D1.yaml", help="the rules (default %(default)s)")
    p.add_argument("--sensors", default=sensors, help="a sensor overlay (default %(default)s)")
    p.add_argument("--model", default=str(REPO / "models/generalist/last.pt"))


@dataclass
class SuiteBatch:
    """The suite's network, tasks, environment (reset: ``obs``, ``info``) and each episode's navigator (None
    without navigation)."""

    net: object
    meta: object
    tasks: list
    env: DeliveryVecEnv
    obs: dict
    info: dict
    guides: list[Navigator] | None


def suite_batch(args: argparse.Namespace, navigate: bool = True) -> SuiteBatch:
    """The flags' suite in one batch, reset with ``--seed`` (episode j seeded seed + j), with the navigator for the
    sensors' camera where ``navigate``."""
    net, meta = load_model(args.model)
    base = with_sensors(resolve_mission(args.mission), load_sensors(args.sensors) if args.sensors else None)
    tasks = suite.suite_tasks(base, suite.parse_worlds(args.suite, "suite"), args.addresses_per_world, args.seed)
    env = DeliveryVecEnv(num_envs=len(tasks), mission=tasks, task=meta.task)
    obs, info = env.reset(seed=args.seed)
    navigation = navigation_for(meta.task, None, base.camera.model) if navigate else None
    guides = None if navigation is None else [
        Navigator(env.observer.fence_ned[i], env.judge.goal_ned[i], env.camera, navigation, env.missions[i].world)
        for i in range(len(tasks))]
    return SuiteBatch(net, meta, tasks, env, obs, info, guides)
