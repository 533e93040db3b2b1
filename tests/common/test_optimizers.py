"""HMP's optimizers default to torch's fused Adam, whose updates equal torch's one-parameter-at-a-time loop."""

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP
from sb3_hmp.common.optimizers import fused_adam_kwargs
from tests.hmp.test_compile import small_model


@pytest.mark.parametrize("optimizer_class", [th.optim.Adam, th.optim.AdamW])
def test_adam_and_adamw_get_the_fused_kernel(optimizer_class):
    assert fused_adam_kwargs(optimizer_class, None) == {"fused": True}
    assert fused_adam_kwargs(optimizer_class, {"eps": 1e-5}) == {"eps": 1e-5, "fused": True}


@pytest.mark.parametrize(
    "kwargs", [{"fused": False}, {"foreach": True}, {"foreach": False}, {"differentiable": True}], ids=str
)
def test_a_chosen_implementation_is_kept(kwargs):
    assert fused_adam_kwargs(th.optim.Adam, kwargs) == kwargs


def test_other_optimizers_and_the_callers_dict_are_left_alone():
    assert fused_adam_kwargs(th.optim.SGD, {"momentum": 0.9}) == {"momentum": 0.9}
    given = {"eps": 1e-5}
    fused_adam_kwargs(th.optim.Adam, given)
    assert given == {"eps": 1e-5}


def optimizers(model: HMP) -> list[th.optim.Optimizer]:
    return [model.actor.optimizer, model.critic.optimizer, model.dual_optimizer]


def test_every_optimizer_of_a_default_model_is_fused_and_survives_save_and_load(tmp_path):
    model = small_model("NKCD")  # a default model, trained 200 env steps
    assert all(group["fused"] for optimizer in optimizers(model) for group in optimizer.param_groups)
    model.save(tmp_path / "model")
    loaded = HMP.load(tmp_path / "model", env=make_vec_env("Pendulum-v1", n_envs=2, seed=1))
    assert all(group["fused"] for optimizer in optimizers(loaded) for group in optimizer.param_groups)
    loaded.learn(20)


def test_fused_updates_equal_those_of_torchs_loop_adam():
    fused = small_model("NKCD")
    # The same state stepped by torch's reference loop (foreach=False): the Adam moments, step counts and learning
    # rates come along with the optimizer's state dict.
    loop = copy.deepcopy(fused)
    for optimizer in optimizers(loop):
        for group in optimizer.param_groups:
            group["fused"], group["foreach"] = False, False
    assert not any(group["fused"] for optimizer in optimizers(loop) for group in optimizer.param_groups)
    before = [p.detach().clone() for p in fused.policy.parameters()]
    for model in (fused, loop):
        th.manual_seed(3)  # the action samples
        np.random.seed(3)  # the buffer's windows
        model.train(gradient_steps=3, batch_size=model.batch_size)
    moved = 0.0
    for start, after_fused, after_loop in zip(before, fused.policy.parameters(), loop.policy.parameters(), strict=True):
        update = (after_loop - start).abs().max()
        moved = max(moved, float(update))
        # Adam's step is at most about lr per entry, so float32 rounding of the two kernels is far below that.
        th.testing.assert_close(after_fused, after_loop, rtol=1e-5, atol=1e-6)
    assert moved > 1e-5  # the steps did move the networks
    for a, b in zip(fused.duals.parameters(), loop.duals.parameters(), strict=True):
        th.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
