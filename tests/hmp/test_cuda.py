"""The training step on a CUDA device: no CPU-only assumption in sampling, scoring, the critic or the duals."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_hmp import HMP
from tests.float32 import assert_float32_close

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device on this machine"),
]


def small_cuda_model(components: str, n_critics: int = 1, compile: bool = False) -> HMP:
    return HMP(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=2, seed=0),
        learning_starts=40,
        batch_size=8,
        sequence_length=4,
        n_action_samples=6,
        gradient_steps=2,
        policy_kwargs=dict(components=components, net_arch=[32], critic_net_arch=[32, 32], n_critics=n_critics),
        device="cuda",
        compile=compile,
        seed=0,
    )


@pytest.mark.parametrize("components", ["NKCD", "random:4"])
def test_training_on_cuda_updates_every_network_and_matches_the_cpu_policy_after_a_copy(components, tmp_path):
    model = small_cuda_model(components, n_critics=2)
    before = {name: [p.detach().clone() for p in getattr(model, name).parameters()] for name in ("actor", "critic", "duals")}
    model.learn(200)
    assert model._n_updates > 0
    for name, parameters in before.items():
        after = list(getattr(model, name).parameters())
        assert all(p.device.type == "cuda" for p in after), name
        assert any(not th.equal(a, b) for a, b in zip(parameters, after, strict=True)), f"{name} did not change"
    assert np.isfinite(model.replay_buffer.behaviour_log_probs[: model.replay_buffer.pos]).all()
    model.save(tmp_path / "model")
    on_cpu = HMP.load(tmp_path / "model", device="cpu")
    observations = np.random.default_rng(0).uniform(-1, 1, (5, 3)).astype(np.float32)
    # Deterministic actions agree across devices except where the choice is a near-tie of Q: compare the candidates.
    with th.no_grad():
        on_cuda = model.actor(th.as_tensor(observations, device="cuda"))
        cuda_candidates = model.actor.component_point_actions(on_cuda).cpu().numpy()
        cpu_candidates = on_cpu.actor.component_point_actions(on_cpu.actor(th.as_tensor(observations))).numpy()
    assert_float32_close(cuda_candidates, cpu_candidates)


def test_the_compiled_step_on_cuda_trains_and_gives_the_eager_losses():
    # compile=True on a GPU: inductor's CUDA kernels (Triton) in place of C++; no tensor of the compiled path may stay
    # on the CPU. The comparison draws eager's random numbers (fallback_random), as the CPU test does.
    import torch._inductor.config as inductor_config

    with inductor_config.patch(fallback_random=True):
        model = small_cuda_model("NKCD", compile=True)
        model.learn(120)
        assert model._losses_of_step.is_compiled, model._losses_of_step.fallback_reason
        sequences = model.replay_buffer.sample_sequences(model.batch_size, model.sequence_length)
        th.manual_seed(3)
        compiled = model._losses_of_step(sequences)
        th.manual_seed(3)
        eager = model._step_losses(sequences)
    for key in ("critic_loss", "policy_loss", "temperature_loss", "multiplier_loss"):
        assert th.isfinite(compiled[key]).all() and compiled[key].device.type == "cuda", key
        scale = max(float(eager[key].abs()), 1.0)
        assert abs(float(compiled[key]) - float(eager[key])) <= 1e-4 * scale, key
