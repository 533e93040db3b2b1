import numpy as np
import torch as th

from sb3_hmp.hmp import HMP
from sb3_hmp.zoo.component_rollout import roll_out_components
from tests.zoo_runs import TASK, run_folders, zoo_logs  # noqa: F401

PENDULUM_MAX_TORQUE = 2.0


def test_rollout_records_the_component_whose_point_action_acts_at_each_step(zoo_logs):  # noqa: F811
    model_path = run_folders(zoo_logs, "hmp_tiny")[0] / f"{TASK}.zip"
    rollout = roll_out_components(model_path, TASK, max_steps=50, seed=0)
    assert rollout.observations.shape == (50, 3) and rollout.actions.shape == (50, 1)
    assert rollout.component_names == ["0_gaussian", "1_categorical"]
    # Each action sent is the recorded component's point action at that state, mapped from [-1, 1] onto the torque bound.
    model = HMP.load(model_path, device="cpu")
    with th.no_grad():
        mixture = model.actor(th.as_tensor(rollout.observations, dtype=th.float32))
        point_actions = model.actor.component_point_actions(mixture).numpy()  # [M, T, D]
    acted = point_actions[rollout.selected, np.arange(len(rollout.selected))]
    np.testing.assert_allclose(rollout.actions, acted * PENDULUM_MAX_TORQUE, atol=1e-5)
    np.testing.assert_allclose(rollout.selector_probabilities, mixture.selector_log_probs.exp().numpy(), atol=1e-6)
    # A full episode stops at Pendulum's 200-step limit.
    assert len(roll_out_components(model_path, TASK, max_steps=500, seed=0).rewards) == 200
