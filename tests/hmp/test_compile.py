"""
HMP(compile=True): the compiled gradient step gives the eager step's losses, gradients and updates, the eager step
gives those of a plain reference (tests/hmp/reference_step.py), and a failed compilation falls back to eager.
"""

import copy
import logging
import math

import pytest
import torch as th
import torch._inductor.config as inductor_config
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP
from sb3_hmp.hmp.compiled_losses import AUTO_COMPILE_MIN_TIMESTEPS, StepLosses, compile_pays_off
from tests.hmp.reference_step import reference_losses
from tests.inductor import needs_cpp_compiler

LOSSES = ("total_loss", "critic_loss", "policy_loss", "temperature_loss", "multiplier_loss")
SAMPLE_SEED = 11


def small_model(components: str, compile: bool = False, n_critics: int = 1) -> HMP:
    """A model whose buffer holds a few hundred transitions, with one behaviour density missing in four."""
    model = HMP(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=2, seed=0),
        learning_starts=60,
        batch_size=6,
        sequence_length=5,
        n_action_samples=7,
        target_update_interval=7,  # so that the online and target networks differ at the compared step
        policy_kwargs=dict(
            components=components, net_arch=[24], critic_net_arch=[32, 32], selector_net_arch=[16], n_critics=n_critics
        ),
        compile=compile,
        seed=0,
    )
    model.learn(200)
    return model


def windows(model: HMP):
    generator_state = th.random.get_rng_state()
    th.manual_seed(5)
    sequences = model.replay_buffer.sample_sequences(model.batch_size, model.sequence_length)
    th.random.set_rng_state(generator_state)
    # Traces cut at every position: an unrecorded behaviour density (NaN) in about one step in four.
    missing = th.rand(sequences.behaviour_log_probs.shape, generator=th.Generator().manual_seed(3)) < 0.25
    sequences.behaviour_log_probs[missing] = math.nan
    return sequences


def parameters(model: HMP) -> list[th.Tensor]:
    return [p for module in (model.actor, model.critic, model.duals) for p in module.parameters() if p.requires_grad]


def network_scales(model: HMP, gradients: list[th.Tensor]) -> list[float]:
    """
    :return: For each parameter, the norm of its network's gradient (actor, critic or duals): an entry is a sum over
        the batch of terms larger than itself (a discrete Gaussian's logits scale with 1 / sigma^2), so its float32
        rounding follows its network's scale rather than its own.
    """
    sizes = [sum(1 for p in module.parameters() if p.requires_grad) for module in (model.actor, model.critic, model.duals)]
    scales, start = [], 0
    for size in sizes:
        norm = float(th.linalg.vector_norm(th.cat([g.flatten() for g in gradients[start : start + size]])))
        scales += [norm] * size
        start += size
    return scales


def losses_and_gradients(model: HMP, losses_function, sequences) -> tuple[dict[str, th.Tensor], list[th.Tensor]]:
    th.manual_seed(SAMPLE_SEED)
    losses = losses_function(sequences)
    gradients = th.autograd.grad(losses["total_loss"], parameters(model), allow_unused=True)
    return losses, [th.zeros_like(p) if g is None else g for p, g in zip(parameters(model), gradients, strict=True)]


def assert_close(actual: th.Tensor, expected: th.Tensor, what: str, scale: float = 0.0, tolerance: float = 1e-5) -> None:
    # Relative to the tensor's scale (gradients of the critic run into the hundreds, those of a KL near 1e-9), or to
    # a given one where the value is a small difference of larger terms.
    scale = max(float(expected.detach().abs().max()), scale, 1e-3)
    error = float((actual - expected).detach().abs().max())
    assert error <= tolerance * scale, f"{what}: {error:.3g} against a scale of {scale:.3g}"


@pytest.mark.parametrize("components", ["NKCD", "MPO", "random:4"])
def test_the_eager_step_gives_the_losses_and_gradients_of_the_plain_reference(components):
    model = small_model(components, n_critics=2 if components == "MPO" else 1)
    sequences = windows(model)
    fused, fused_gradients = losses_and_gradients(model, model._step_losses, sequences)
    plain, plain_gradients = losses_and_gradients(model, lambda s: reference_losses(model, s, SAMPLE_SEED), sequences)
    for key in LOSSES:
        assert_close(fused[key], plain[key], key)
    assert any(float(g.abs().max()) > 0 for g in plain_gradients)
    scales = network_scales(model, plain_gradients)
    for index, (actual, expected) in enumerate(zip(fused_gradients, plain_gradients, strict=True)):
        assert_close(actual, expected, f"gradient of parameter {index}", scale=scales[index])


def rounding_floors(model: HMP, sequences, gradients: list[th.Tensor], n_draws: int = 3) -> list[float]:
    """
    How precisely float32 knows each gradient at this state: the largest move of the eager gradient when every
    parameter of the target actor moves by one float32 rounding (a relative 2^-24 of random sign).

    A KL near zero weighted by its multiplier (1e3 for a std) has the gradient lambda (q - p), for bin probabilities p
    and q of order 1: it is known only to lambda times their rounding, which no kernel order can improve.

    :return: One floor per entry of ``parameters(model)``.
    """
    saved = [p.detach().clone() for p in model.actor_target.parameters()]
    floors = [0.0] * len(gradients)
    for draw in range(n_draws):
        generator = th.Generator().manual_seed(draw)
        with th.no_grad():
            for p in model.actor_target.parameters():
                sign = th.randint(0, 2, p.shape, generator=generator).to(p.dtype) * 2.0 - 1.0
                p.mul_(1.0 + sign * 2.0**-24)
        _, moved = losses_and_gradients(model, model._step_losses, sequences)
        with th.no_grad():
            for p, value in zip(model.actor_target.parameters(), saved, strict=True):
                p.copy_(value)
        floors = [max(floor, float((a - b).abs().max())) for floor, a, b in zip(floors, moved, gradients, strict=True)]
    return floors


def snapshot(model: HMP) -> dict:
    return copy.deepcopy(
        {
            "policy": model.policy.state_dict(),
            "duals": model.duals.state_dict(),
            "optimizers": [o.state_dict() for o in (model.actor.optimizer, model.critic.optimizer, model.dual_optimizer)],
        }
    )


def restore(model: HMP, state: dict) -> None:
    model.policy.load_state_dict(state["policy"])
    model.duals.load_state_dict(state["duals"])
    for optimizer, saved in zip(
        (model.actor.optimizer, model.critic.optimizer, model.dual_optimizer), state["optimizers"], strict=True
    ):
        optimizer.load_state_dict(copy.deepcopy(saved))


@needs_cpp_compiler
def test_the_compiled_step_gives_the_losses_gradients_and_updates_of_the_eager_step():
    model = small_model("NKCD")
    sequences = windows(model)
    # Inductor draws its own random numbers unless told to call eager's, which the comparison needs; the flag is read
    # when the step is compiled, so the model compiles under it.
    with inductor_config.patch(fallback_random=True):
        model._losses_of_step = StepLosses(model._step_losses, compile=True)
        model.train(gradient_steps=1, batch_size=model.batch_size)
        assert model._losses_of_step.is_compiled and model._losses_of_step.compile_seconds > 0  # this machine has g++
        compiled_step = model._losses_of_step.compiled
        compiled, compiled_gradients = losses_and_gradients(model, compiled_step, sequences)
        eager, eager_gradients = losses_and_gradients(model, model._step_losses, sequences)
        # Each KL is a difference of terms of order 1 (0.5 (r - 1 - log r) for a Gaussian's std), so its float32
        # rounding is about 1e-7 whatever the KL; the multiplier loss weighs them by the multipliers.
        kl_scale = float(model.duals.multipliers().detach().sum())
        for key in LOSSES:
            assert_close(compiled[key], eager[key], key, scale=kl_scale if key == "multiplier_loss" else 0.0)
        scales = network_scales(model, eager_gradients)
        floors = rounding_floors(model, sequences, eager_gradients)
        for index, (actual, expected) in enumerate(zip(compiled_gradients, eager_gradients, strict=True)):
            # 1e-5 of the scale, or three times what one rounding of the inputs moves it by, whichever is larger.
            scale = max(scales[index], 3.0 * floors[index] / 1e-5)
            assert_close(actual, expected, f"gradient of parameter {index}", scale=scale)

        before, start = snapshot(model), [p.detach().clone() for p in parameters(model)]
        model._losses_of_step.compiled = compiled_step
        th.manual_seed(SAMPLE_SEED)
        model._gradient_step(sequences)
        after_compiled = [p.detach().clone() for p in parameters(model)]
        restore(model, before)
        model._losses_of_step.compiled = None
        th.manual_seed(SAMPLE_SEED)
        model._gradient_step(sequences)
    moved = False
    updates = [expected.detach() - initial for expected, initial in zip(parameters(model), start, strict=True)]
    update_scales = network_scales(model, updates)
    for index, (actual, update, initial) in enumerate(zip(after_compiled, updates, start, strict=True)):
        # The updates themselves (Adam's steps are about the learning rate, far below the parameters), each known
        # only to the rounding of its parameter after the step: one float32 ulp of the parameter's size.
        error = float((actual - initial - update).abs().max())
        ulp = th.finfo(th.float32).eps * float(initial.abs().max())
        assert error <= 1e-5 * max(update_scales[index], 1e-3) + 2 * ulp, f"update of parameter {index}: {error:.3g}"
        moved |= bool((update != 0).any())
    assert moved


def test_a_failed_compilation_falls_back_to_eager_with_one_warning(caplog):
    model = small_model("NC2")
    model._losses_of_step = StepLosses(model._step_losses, compile=True)
    sequences = windows(model)
    # A C++ compiler that does not exist: inductor's CPU kernels cannot be built, as on a machine without g++.
    with inductor_config.patch({"cpp.cxx": ("/nonexistent/c++",)}), caplog.at_level(logging.WARNING):
        th.manual_seed(SAMPLE_SEED)
        fallen_back = model._losses_of_step(sequences)
        th.manual_seed(SAMPLE_SEED)
        again = model._losses_of_step(sequences)
    warnings = [record for record in caplog.records if "could not compile" in record.getMessage()]
    assert len(warnings) == 1 and "compile=False" in warnings[0].getMessage()
    assert not model._losses_of_step.is_compiled
    th.manual_seed(SAMPLE_SEED)
    eager = model._step_losses(sequences)
    for key in LOSSES:
        assert th.equal(fallen_back[key], eager[key]) and th.equal(again[key], eager[key]), key


def test_compile_must_be_true_false_or_auto():
    with pytest.raises(ValueError, match="compile must be True, False or 'auto'"):
        HMP("MlpPolicy", "Pendulum-v1", compile="yes")


def test_auto_compiles_only_a_run_long_enough_to_repay_it_and_true_or_false_decide_alone():
    def tries_compiling(timesteps: int, compile: bool | str = "auto") -> bool:
        model = HMP("MlpPolicy", "Pendulum-v1", seed=0, compile=compile)
        model._setup_learn(timesteps)  # where learn() decides, before its first step
        return model._losses_of_step.tried_compiling

    assert not tries_compiling(AUTO_COMPILE_MIN_TIMESTEPS - 1) and tries_compiling(AUTO_COMPILE_MIN_TIMESTEPS)
    assert not tries_compiling(10**6, compile=False) and tries_compiling(10, compile=True)
    assert not compile_pays_off(10**6, th.device("cuda"))  # measured on CPUs only
