"""Bad input to the HMP constructor, the components spec and HMP.load: one case per row of docs/reliability.md."""

import zipfile

import numpy as np
import pytest
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from sb3_hmp import HMP
from sb3_hmp.common.checkpoints import save_checkpoint
from sb3_hmp.common.model_files import ModelFileError
from tests.hmp.image_envs import PixelReachEnv

TINY = dict(buffer_size=100, policy_kwargs=dict(components="N", selector_net_arch=[8], critic_net_arch=[16]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(policy="SacPolicy"),
            r"policy is unknown: 'SacPolicy'. Use one of \['CnnPolicy', 'MlpPolicy', 'MultiInputPolicy'\]",
        ),
        (
            dict(policy="CnnPolicy"),
            r"CnnPolicy \(SB3's NatureCNN\) needs image observations, .* got Box\(.*\)\. Use policy='MlpPolicy'",
        ),
        (
            dict(policy="CnnPolicy", env=PixelReachEnv(size=32)),
            r"CnnPolicy \(SB3's NatureCNN\) needs images of at least 36 x 36 pixels, got the shape \(3, 32, 32\)",
        ),
        (dict(env=None), "env is None, so there are no spaces to build the networks from. Pass an env"),
        (dict(optimize_memory_usage=True), "optimize_memory_usage cannot be True: .* Pass optimize_memory_usage=False"),
        (dict(optimize_memory_usage="no"), "optimize_memory_usage must be True or False"),
        (dict(policy=None), "policy must be a policy name or an HMPPolicy subclass"),
        (dict(learning_rate=-1.0), "learning_rate must be a positive number or a schedule"),
        (dict(buffer_size=0), "buffer_size must be a positive integer"),
        (dict(learning_starts=-5), "learning_starts must be an integer >= 0"),
        (dict(batch_size=2.5), "batch_size must be a positive integer"),
        (dict(gamma=1.5), r"gamma must be in \(0, 1\]"),
        (dict(train_freq=(4, "minute")), "train_freq must be a positive integer or"),
        (dict(gradient_steps=-2), "gradient_steps must be an integer >= -1"),
        (dict(n_action_samples=0), "n_action_samples must be a positive integer"),
        (dict(initial_temperature=float("nan")), "initial_temperature must be a positive number"),
        (dict(target_update_interval=0), "target_update_interval must be a positive integer"),
        (dict(target_policy_update_interval=2.5), "target_policy_update_interval must be a positive integer"),
        (dict(action_penalty="yes"), "action_penalty must be True or False"),
        (dict(device="tpu"), "device is not a torch device: 'tpu'"),
        (dict(replay_buffer_kwargs=dict(bogus=1)), r"replay_buffer_kwargs has unknown keys \['bogus'\]. Accepted keys"),
        (dict(policy_kwargs=dict(bogus=1)), r"policy_kwargs has unknown keys \['bogus'\]. Accepted keys"),
        (dict(policy_kwargs=dict(selector_net_arch=[0])), r"policy_kwargs\['selector_net_arch'\] must be a list of positive"),
        (dict(policy_kwargs=dict(critic_net_arch="big")), r"policy_kwargs\['critic_net_arch'\] must be a list of positive"),
        (dict(replay_buffer_class=ReplayBuffer), "replay_buffer_class must be RetraceReplayBuffer or a subclass"),
        (dict(replay_buffer_class=HerReplayBuffer), "replay_buffer_class cannot be HerReplayBuffer. HER relabels the goals"),
        (
            dict(replay_buffer_kwargs=dict(optimize_memory_usage=False)),
            r"replay_buffer_kwargs\['optimize_memory_usage'\] is set by the algorithm .* HMP\(optimize_memory_usage=",
        ),
        (dict(replay_buffer_kwargs=dict(gamma=0.9)), r"replay_buffer_kwargs\['gamma'\] is set by .*HMP\(gamma="),
        (
            dict(replay_buffer_kwargs=dict(squash_steps=1)),
            r"replay_buffer_kwargs\['squash_steps'\] is set by the algorithm. .*HMP\(squash_steps=",
        ),
        (dict(policy_kwargs=dict(net_arch=[64, 0])), r"policy_kwargs\['net_arch'\] must be a list of positive layer widths"),
        (dict(policy_kwargs=dict(net_arch=dict(pi=[64], vf=[64]))), r"policy_kwargs\['net_arch'\] has keys \['vf'\]"),
        (dict(policy_kwargs=dict(net_arch=dict(qf="wide"))), r"policy_kwargs\['net_arch'\]\['qf'\] must be a list"),
        (dict(policy_kwargs=dict(activation_fn=nn.SiLU)), r"policy_kwargs\['activation_fn'\] is SiLU, which .* nn.ELU"),
        (dict(policy_kwargs=dict(activation_fn=nn.ReLU())), r"policy_kwargs\['activation_fn'\] must be a class"),
        (dict(policy_kwargs=dict(n_critics=0)), r"policy_kwargs\['n_critics'\] must be a positive integer"),
        (dict(policy_kwargs=dict(share_features_extractor=True)), r"policy_kwargs\['share_features_extractor'\] must be"),
    ],
    ids=lambda value: None,
)
def test_bad_constructor_argument_names_the_field(kwargs, match):
    arguments = {"policy": "MlpPolicy", "env": "Pendulum-v1", "buffer_size": 100, **kwargs}
    with pytest.raises(ValueError, match=f"^HMP: {match}"):
        HMP(**arguments)


@pytest.mark.parametrize(
    "components, match",
    [
        ([{"type": "gaussian", "colour": 1}], r"\[0\] has keys \['colour'\] that a gaussian component does not take"),
        ([{"init_std": 1.0}], r"\[0\].type is missing"),
        (["gaussian"], r"\[0\] must be a dict such as \{'type': 'gaussian'\}"),
        (5, "must be a preset name or a list of dicts, got int"),
        ("random:x", "'random:K' needs a positive integer K"),
        ([{"type": "gaussian", "distractor": True}], "list holds only distractors"),
        ([{"type": "categorical", "n_bins": 2.5}], r"\[0\].n_bins must be an integer >= 2"),
        ([{"type": "discrete_gaussian", "n_bins": 1}], r"\[0\].n_bins must be an integer >= 2"),
        ([{"type": "gaussian", "init_std": -1.0}], r"\[0\].init_std must be a positive finite number"),
        ([{"type": "kumaraswamy", "init_concentration": 0.0}], r"\[0\].init_concentration must be a positive"),
        ([{"type": "gaussian", "learning_rate": -1}], r"\[0\].learning_rate must be a positive finite number"),
        ([{"type": "gaussian", "activation": "swish"}], r"\[0\].activation is unknown: 'swish'. Use one of"),
        ([{"type": "gaussian", "net_arch": [0]}], r"\[0\].net_arch must be a list of positive layer widths"),
        ([{"type": "gaussian", "net_arch": "wide"}], r"\[0\].net_arch must be a list of positive layer widths"),
        ([{"type": "gaussian", "kl_bounds": {"mean": 0}}], r"\[0\].kl_bounds.mean must be a positive finite number"),
        ([{"type": "gaussian", "kl_bounds": {"logits": 1e-3}}], r"\[0\].kl_bounds.logits is not a parameter of a gaussian"),
        ([{"type": "gaussian", "distractor": "no"}], r"\[0\].distractor must be True or False"),
    ],
    ids=lambda value: None,
)
def test_bad_components_spec_names_the_field(components, match):
    with pytest.raises(ValueError, match=f"^components: +{match}"):
        HMP("MlpPolicy", "Pendulum-v1", buffer_size=100, policy_kwargs=dict(components=components))


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "hmp.zip"
    HMP("MlpPolicy", "Pendulum-v1", **TINY).save(path)
    return path


def _truncated(path, tmp_path):
    target = tmp_path / "truncated.zip"
    target.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return target


def _corrupt(path, tmp_path):
    target = tmp_path / "corrupt.zip"
    content = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        member = archive.getinfo("policy.pth")
    # Flip bytes inside the stored data of one member: the archive still opens, its CRC check fails.
    start = member.header_offset + 30 + len(member.filename) + 100
    content[start : start + 16] = bytes(255 - byte for byte in content[start : start + 16])
    target.write_bytes(bytes(content))
    return target


def _foreign_zip(path, tmp_path):
    target = tmp_path / "photos.zip"
    with zipfile.ZipFile(target, "w") as archive:
        archive.writestr("holiday.txt", "not a model")
    return target


def _not_a_zip(path, tmp_path):
    target = tmp_path / "model.zip"
    target.write_text("hello")
    return target


def _sac_model(path, tmp_path):
    target = tmp_path / "sac.zip"
    SAC("MlpPolicy", "Pendulum-v1", buffer_size=100, policy_kwargs=dict(net_arch=[8])).save(target)
    return target


def _missing(path, tmp_path):
    return tmp_path / "nowhere" / "model"


def _checkpoint_folder(path, tmp_path):
    return save_checkpoint(HMP("MlpPolicy", "Pendulum-v1", **TINY), tmp_path / "checkpoints").parent


@pytest.mark.parametrize(
    "make_file, error, match",
    [
        (_missing, FileNotFoundError, r"No saved model at .*nowhere/model \(nor .*model.zip\). Check the path"),
        (_checkpoint_folder, FileNotFoundError, r"checkpoints is a folder, not a saved model. It holds checkpoints"),
        (_not_a_zip, ModelFileError, r"model.zip \(5 bytes\) is not a zip archive: it is truncated"),
        # Half a model may still end in the zip of one of its .pth members, so it can open as an archive.
        (_truncated, ModelFileError, r"truncated.zip (\(\d+ bytes\) is not a zip|is not a complete .*model).* truncated"),
        (_corrupt, ModelFileError, r"corrupt.zip is (corrupt: its member 'policy.pth' fails the CRC|a damaged zip)"),
        (_foreign_zip, ModelFileError, r"photos.zip is not a complete Stable-Baselines3 model: it has no 'data' member"),
        (
            _sac_model,
            ModelFileError,
            r"sac.zip is not a HMP model: its policy comes from 'stable_baselines3.sac.policies'"
            r".*load it with stable_baselines3.SAC.load\(\)",
        ),
    ],
    ids=["missing", "folder", "not-a-zip", "truncated", "corrupt", "foreign-zip", "other-algorithm"],
)
def test_bad_model_file_names_the_file_and_the_fix(saved_model, tmp_path, make_file, error, match):
    with pytest.raises(error, match=match):
        HMP.load(make_file(saved_model, tmp_path))


def test_the_intact_file_loads_with_or_without_zip_suffix(saved_model):
    with_suffix, without_suffix = HMP.load(saved_model), HMP.load(saved_model.with_suffix(""))
    observations = np.linspace(-1, 1, 12, dtype=np.float32).reshape(4, 3)
    np.testing.assert_array_equal(
        with_suffix.predict(observations, deterministic=True)[0], without_suffix.predict(observations, deterministic=True)[0]
    )
    assert with_suffix.duals.temperature().item() == pytest.approx(10.0, rel=1e-5)  # the untrained model's initial eta


@pytest.mark.parametrize(
    "n_envs, buffer_class, match",
    [
        (2, "hmp", r"holds the transitions of 1 envs, but the model runs 2. Load it into a model with the same number"),
        (1, "sac", r"holds a ReplayBuffer, not the RetraceReplayBuffer of an HMP model"),
    ],
    ids=["other-n-envs", "other-algorithm"],
)
def test_bad_replay_buffer_file_is_rejected_and_the_model_keeps_its_buffer(tmp_path, n_envs, buffer_class, match):
    source = (
        HMP("MlpPolicy", "Pendulum-v1", **TINY) if buffer_class == "hmp" else SAC("MlpPolicy", "Pendulum-v1", buffer_size=100)
    )
    source.save_replay_buffer(tmp_path / "buffer.pkl")
    model = HMP("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=n_envs), **TINY)
    own_buffer = model.replay_buffer
    with pytest.raises(ValueError, match=match):
        model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert model.replay_buffer is own_buffer
