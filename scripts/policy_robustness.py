"""How the shipped paper-5r policies fare off their training model, as a markdown table.

Each policy acts deterministically from the same Init starts (``reset(seed=seed + i)``) in four
simulations: exact mode (the linear model the certificates are about), plant mode (RK4
integration of the nonlinear arm under the linearizing torque, the env's default sub-steps),
and plant mode with the simulated plant's link masses scaled by 1.1 and 0.9 while the
controller keeps the nominal model. Success: the episode's first end is the Goal without a
collision; collisions and numerical failures (a state that blows up, which truncates the
episode) are counted apart. A policy trained in ``JointVelocityAction`` acts through that
wrapper, as it was trained.

Usage::

    NUMBA_NUM_THREADS=1 python scripts/policy_robustness.py --out docs/agents   # ~2 minutes
    python scripts/policy_robustness.py --test                                 # seconds
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

POLICIES = (
    ("imitation", "paper-5r-ppo.zip"),
    ("from scratch", "paper-5r-ppo-scratch.zip"),
    ("from scratch + goal dwell", "paper-5r-ppo-dwell.zip"),
    ("TD3 from scratch", "paper-5r-td3-scratch.zip"),
)
SIMULATIONS = (
    ("exact", "exact", None),
    ("plant", "plant", None),
    ("plant, link masses +10 %", "plant", 1.1),
    ("plant, link masses -10 %", "plant", 0.9),
)


def make_env(scenario: Any, model: Any, simulation: str, mass_scale: float | None) -> Any:
    """The env a policy acts in: ``simulation`` mode, the plant's link masses scaled by
    ``mass_scale`` (None: the nominal arm), in ``JointVelocityAction`` when the policy was
    trained in it."""
    import gymnasium as gym

    import ej_gym  # noqa: F401  (registers the env)
    from ej_gym.wrappers import JointVelocityAction
    from planners.policy import action_wrapper_of

    kwargs: dict[str, Any] = {"scenario": scenario, "simulation": simulation}
    if mass_scale is not None:
        arm = scenario.arm
        kwargs["plant_params"] = arm.replace(link_masses=arm.link_masses * mass_scale)
    env = gym.make("ej_gym/ElasticArm-v0", **kwargs)
    record = action_wrapper_of(model)
    if record is not None:
        env = JointVelocityAction(env, **{k: v for k, v in record.items() if k != "name"})
    return env


def run_episodes(env: Any, model: Any, episodes: int, seed: int) -> dict[str, int]:
    """Counts of successes, collisions and numerical failures over ``episodes`` episodes."""
    out = {"episodes": episodes, "success": 0, "collision": 0, "numerical_failure": 0}
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        out["collision"] += bool(info["collision"])
        out["numerical_failure"] += bool(info["numerical_failure"])
        out["success"] += bool(terminated and info["in_goal"] and not info["collision"])
    return out


def measure(episodes: int, seed: int, policies: tuple[tuple[str, str], ...] = POLICIES) -> list:
    """One row per (policy, simulation): ``[label, simulation, counts]``."""
    from ej_gym.task.scenario import load_scenario
    from planners.policy import load_policy, shipped_policy_path

    scenario = load_scenario("paper-5r")
    folder = shipped_policy_path("paper-5r").parent
    rows = []
    for label, name in policies:
        model = load_policy(folder / name, scenario)
        for sim_label, simulation, scale in SIMULATIONS:
            env = make_env(scenario, model, simulation, scale)
            try:
                counts = run_episodes(env, model, episodes, seed)
            finally:
                env.close()
            rows.append([f"{label} (`{name}`)", sim_label, counts])
            print(f"{label}, {sim_label}: {counts}", file=sys.stderr, flush=True)
    return rows


def table(rows: list, episodes: int, seed: int) -> str:
    """The markdown table of :func:`measure`'s rows."""
    lines = [
        "| policy | simulation | success | collisions | numerical failures |",
        "| --- | --- | --- | --- | --- |",
    ]
    for label, sim, c in rows:
        n = c["episodes"]
        lines.append(
            f"| {label} | {sim} | {c['success'] / n:.2f} | {c['collision'] / n:.2f} | "
            f"{c['numerical_failure'] / n:.2f} |"
        )
    lines.append("")
    lines.append(
        f"paper-5r, {episodes} episodes per row from Init (seeds {seed}-{seed + episodes - 1}), "
        "deterministic policies. Made by `python scripts/policy_robustness.py"
        f" --episodes {episodes} --seed {seed}`."
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per row")
    ap.add_argument("--seed", type=int, default=30000, help="seed of the first episode's start")
    ap.add_argument("--out", type=Path, default=None, help="folder for policy_robustness.md/.json")
    ap.add_argument("--test", action="store_true", help="smoke run: 2 episodes, one policy")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes: must be >= 1")
    episodes = 2 if args.test else args.episodes
    rows = measure(episodes, args.seed, POLICIES[:1] if args.test else POLICIES)
    text = table(rows, episodes, args.seed)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "policy_robustness.md").write_text(text)
        (args.out / "policy_robustness.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
