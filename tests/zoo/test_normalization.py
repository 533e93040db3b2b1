import numpy as np

from sb3_hmp.zoo.normalization import normalize_scores, reference_score


def test_reference_scores_map_tasks_onto_the_unit_interval():
    assert reference_score("sb3_hmp/dmc-walker-walk-v0") == (0.0, 1000.0)
    assert reference_score("sb3_hmp/anymal-run-v0") is None
    assert np.allclose(normalize_scores("sb3_hmp/dmc-cheetah-run-v0", np.array([0.0, 829.0]), np.array([])), [0.0, 0.829])
    assert np.allclose(normalize_scores("Pendulum-v1", np.array([-1600.0, -400.0]), np.array([])), [0.0, 0.75])


def test_tasks_without_references_are_min_max_normalized_over_the_runs_shown():
    every = np.array([10.0, 30.0, 20.0])
    assert np.allclose(normalize_scores("sb3_hmp/anymal-walk-v0", np.array([20.0, 30.0]), every), [0.5, 1.0])
    assert np.allclose(normalize_scores("Hopper-v5", np.array([5.0]), np.array([5.0])), [0.0])
