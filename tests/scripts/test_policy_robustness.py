"""``scripts/policy_robustness.py``: the mismatched plant really is the scaled arm, and the
script end to end on one policy."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.scripts.scripts_helper import ROOT, load_script


def _script():
    return load_script("policy_robustness")


@pytest.mark.requires("stable_baselines3", "torch")
def test_mismatched_plant_and_the_servo_wrapper():
    from ej_gym.task.scenario import load_scenario
    from ej_gym.wrappers import JointVelocityAction
    from planners.policy import load_policy, shipped_policy_path

    script = _script()
    sc = load_scenario("paper-5r")
    folder = shipped_policy_path("paper-5r").parent
    scratch = load_policy(folder / "paper-5r-ppo-scratch.zip", sc)
    env = script.make_env(sc, scratch, "plant", 1.1)
    assert isinstance(env, JointVelocityAction)  # trained in it: acts through it
    task = env.unwrapped._task  # the plant the env simulates, and the controller's model
    np.testing.assert_allclose(task.plant_arm.params.link_masses, 1.1 * sc.arm.link_masses)
    np.testing.assert_array_equal(task.arm.params.link_masses, sc.arm.link_masses)
    env.close()
    imitation = load_policy(folder / "paper-5r-ppo.zip", sc)
    env = script.make_env(sc, imitation, "exact", None)
    assert not isinstance(env, JointVelocityAction)
    counts = script.run_episodes(env, imitation, 2, 30000)
    env.close()
    assert counts["episodes"] == 2 and counts["success"] == 2  # the shipped policy's own model


@pytest.mark.requires("stable_baselines3", "torch")
def test_script_smoke(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "policy_robustness.py"), "--test", "--out",
         str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((tmp_path / "policy_robustness.json").read_text())
    assert len(rows) == 4 and {r[1] for r in rows} >= {"exact", "plant"}
    assert "| simulation |" in (tmp_path / "policy_robustness.md").read_text()
