"""Bad input to the environment makers: unknown task names and bad kwargs get errors naming the field and the choices."""

import gymnasium as gym
import pytest

import sb3_hmp.envs  # noqa: F401  (registers the ids)


def _dmc(**kwargs):
    pytest.importorskip("dm_control")
    from sb3_hmp.envs.dmc import DMCEnv

    return DMCEnv(**kwargs)


def _anymal(**kwargs):
    pytest.importorskip("mujoco")
    from sb3_hmp.envs.anymal import AnymalEnv

    return AnymalEnv(**kwargs)


def _metaworld(**kwargs):
    pytest.importorskip("metaworld")
    from sb3_hmp.envs.metaworld import make_metaworld_env

    return make_metaworld_env(**kwargs)


def _make(env_id, **kwargs):
    if "dmc" in env_id:
        pytest.importorskip("dm_control")
    return gym.make(env_id, **kwargs)


@pytest.mark.parametrize(
    "make, error, match",
    [
        (lambda: _make("sb3_hmp/dmc-nope-run-v0"), gym.error.NameNotFound, "dmc-nope-run.* doesn.t exist in namespace"),
        (lambda: _dmc(domain="nope", task="run"), ValueError, r"Unknown dm_control domain='nope'; choose one of \["),
        (lambda: _dmc(domain="cartpole", task="nope"), ValueError, r"Unknown task='nope' for .* 'cartpole'; choose one of"),
        (
            lambda: _dmc(domain="cartpole", task="swingup", task_kwargs={"bogus": 1}),
            ValueError,
            r"task_kwargs has unknown keys \['bogus'\] .*; accepted: \[",
        ),
        (lambda: _dmc(domain="cartpole", task="swingup", action_repeat=0), ValueError, "action_repeat must be a positive"),
        (lambda: _make("sb3_hmp/dmc-cartpole-swingup-v0", bogus=1), TypeError, "unexpected keyword argument 'bogus'"),
        (lambda: _anymal(task="fly"), ValueError, r"Unknown ANYmal task='fly'; choose one of \['run', 'walk'\]"),
        (lambda: _anymal(substeps=0), ValueError, "substeps must be a positive integer, got 0"),
        (lambda: _anymal(model_path="/no/such/model.xml"), FileNotFoundError, "model_path='/no/such/model.xml' is not an"),
        (lambda: _make("sb3_hmp/anymal-run-v0", bogus=1), TypeError, "unexpected keyword argument 'bogus'"),
        (lambda: _metaworld(task="nope"), ValueError, r"Unknown Metaworld task='nope'; choose one of \["),
        (lambda: _metaworld(task="reach-v3", goal="moving"), ValueError, r"goal must be one of \('random', 'fixed'\)"),
    ],
    ids=[
        "dmc-id",
        "dmc-domain",
        "dmc-task",
        "dmc-task-kwargs",
        "dmc-action-repeat",
        "dmc-kwarg",
        "anymal-task",
        "anymal-substeps",
        "anymal-model-path",
        "anymal-kwarg",
        "metaworld-task",
        "metaworld-goal",
    ],
)
def test_bad_env_arguments_name_the_field_and_the_choices(make, error, match):
    with pytest.raises(error, match=match):
        make()
