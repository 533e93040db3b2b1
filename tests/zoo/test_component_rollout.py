import numpy as np

from sb3_hmp.zoo.component_rollout import roll_out_components
from tests.zoo_runs import TASK, run_folders, zoo_logs  # noqa: F401


def test_rollout_records_the_selected_component_of_each_step(zoo_logs):  # noqa: F811
    model = run_folders(zoo_logs, "hmp_tiny")[0] / f"{TASK}.zip"
    rollout = roll_out_components(model, TASK, max_steps=50, seed=0)
    assert rollout.observations.shape == (50, 3)
    assert rollout.actions.shape == (50, 1)
    assert np.all(np.abs(rollout.actions) <= 2.0)  # Pendulum's torque bound
    assert set(rollout.component_names) == {"0_gaussian", "1_categorical"}
    assert np.allclose(rollout.selector_probabilities.sum(axis=1), 1.0, atol=1e-5)
    assert np.array_equal(rollout.selected, rollout.selector_probabilities.argmax(axis=1))
    # A full episode stops at Pendulum's 200-step limit.
    assert len(roll_out_components(model, TASK, max_steps=500, seed=0).rewards) == 200
