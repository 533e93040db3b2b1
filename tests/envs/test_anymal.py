import pickle
import shutil
import sys
import warnings
import xml.etree.ElementTree as ElementTree

import gymnasium as gym
import imageio.v3 as iio
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import sb3_hmp.envs  # noqa: F401  (registers the ids)
from sb3_hmp.envs.anymal import DEFAULT_JOINT_ANGLES, JOINT_NAMES, AnymalEnv, PDController, primitive_model_path

torch.set_num_threads(1)
JOINTS = slice(7, 19)  # qpos of the 12 leg joints in the shipped model; qvel uses slice(6, 18)


def quaternion_about(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def test_total_mass_is_anymal_c():
    model = mujoco.MjModel.from_xml_path(str(primitive_model_path()))
    assert model.body_mass.sum() == pytest.approx(44.97, rel=0.01)
    leg_masses = [
        sum(model.body(f"{leg}_{link}").mass[0] for link in ("HIP", "THIGH", "SHANK")) for leg in "LF RF LH RH".split()
    ]
    np.testing.assert_allclose(leg_masses, 2.781 + 3.071 + 0.58842, rtol=1e-9)
    assert [model.joint(name).id for name in JOINT_NAMES] == list(range(1, 13))


def test_registered_ids_make_walk_and_run():
    walk, run = gym.make("sb3_hmp/anymal-walk-v0"), gym.make("sb3_hmp/anymal-run-v0")
    assert walk.spec.max_episode_steps == run.spec.max_episode_steps == 1000
    assert walk.unwrapped.max_forward_velocity == 1.0 and run.unwrapped.max_forward_velocity == 4.0
    assert walk.unwrapped.dt == pytest.approx(0.02)
    assert walk.observation_space.shape == (45,) and walk.action_space.shape == (12,)


def test_zero_actions_stand_upright_at_half_a_metre_for_five_seconds():
    env = AnymalEnv(reset_noise_scale=0.0)
    env.reset(seed=0)
    heights, gravity_z = [], []
    for _ in range(250):  # 5 s at 50 Hz
        observation, _, terminated, truncated, info = env.step(np.zeros(12, dtype=np.float32))
        assert not terminated and not truncated
        heights.append(info["base_height"])
        gravity_z.append(observation[8])
    settled = np.array(heights[25:])  # after 0.5 s of settling from the 0.56 m start
    assert settled.min() > 0.47 and settled.max() < 0.55
    assert abs(heights[-1] - heights[-50]) < 0.005, "the stance must be steady, not slowly sinking"
    assert max(gravity_z) < -0.99, "the base stays level"


def test_step_in_joint_targets_is_tracked_within_005_rad_after_03_s():
    # Three metres up the robot is in free fall for the whole test, so the legs are unloaded and gravity cancels.
    env = AnymalEnv(init_height=3.0, reset_noise_scale=0.0)
    env.reset(seed=0)
    action = np.full(12, 0.4, dtype=np.float32)
    targets = DEFAULT_JOINT_ANGLES + 0.5 * action  # a 0.2 rad step on every joint
    errors = []
    for _ in range(25):
        env.step(action)
        assert env.data.ncon == 0
        errors.append(np.abs(env.data.qpos[JOINTS] - targets).max())
    assert errors[0] > 0.1, "the step starts far from its target"
    assert errors[14] < 0.05  # after 15 control steps = 0.3 s
    assert errors[24] < 0.025


def test_torques_follow_the_pd_law_and_never_exceed_the_limit():
    controller = PDController(torque_limit=30.0)
    env = AnymalEnv(torque_limit=30.0, reset_noise_scale=0.0)
    env.reset(seed=0)
    largest = 0.0
    for step in range(100):
        action = np.where(np.arange(12) % 2 == step % 2, 1.5, -1.5).astype(np.float32)  # bang-bang, clipped to 1
        _, _, terminated, _, _ = env.step(action)
        torques = env.data.actuator_force
        largest = max(largest, np.abs(torques).max())
        assert np.all(np.abs(torques) <= 30.0 + 1e-9)
        mujoco.mj_forward(env.model, env.data)  # actuator forces of the current state
        targets = controller.targets(action, DEFAULT_JOINT_ANGLES)
        expected = controller.torques(targets, env.data.qpos[JOINTS], env.data.qvel[6:18])
        np.testing.assert_allclose(env.data.actuator_force, expected, rtol=1e-9, atol=1e-9)
        if terminated:
            env.reset()
    assert largest == pytest.approx(30.0), "bang-bang targets must saturate the drives"


def test_actions_outside_the_bounds_act_and_observe_as_clipped():
    rng = np.random.default_rng(3)
    wide, clipped = AnymalEnv(), AnymalEnv()
    observations = [wide.reset(seed=5)[0], clipped.reset(seed=5)[0]]
    np.testing.assert_array_equal(*observations)
    for _ in range(20):
        action = rng.uniform(-3.0, 3.0, size=12)
        wide_step, clipped_step = wide.step(action), clipped.step(np.clip(action, -1.0, 1.0))
        np.testing.assert_allclose(wide_step[0], clipped_step[0], rtol=1e-6, atol=1e-6)
        assert wide_step[1] == pytest.approx(clipped_step[1], rel=1e-9)
        np.testing.assert_allclose(wide_step[0][-12:], np.clip(action, -1.0, 1.0), rtol=1e-6)


def test_numba_kernels_and_numpy_give_the_same_steps_through_a_fall():
    pytest.importorskip("numba")
    # Weak gains: the robot sags and falls, so touches and the termination reward are exercised too.
    compiled, plain = AnymalEnv(kp=10.0, use_numba=True), AnymalEnv(kp=10.0, use_numba=False)
    assert compiled._compiled_step is not None and plain._compiled_step is None
    np.testing.assert_array_equal(compiled.reset(seed=2)[0], plain.reset(seed=2)[0])
    actions = np.random.default_rng(4).uniform(-2.0, 2.0, size=(200, 12))  # float64, half of them out of bounds
    steps = 0
    for action in actions:
        steps += 1
        (observation, reward, terminated, _, info), expected = compiled.step(action), plain.step(action.tolist())
        np.testing.assert_array_equal(observation, expected[0])
        assert observation.dtype == np.float32
        assert terminated == expected[2]
        assert reward == pytest.approx(expected[1], rel=1e-12, abs=1e-15)
        assert info == pytest.approx(expected[4], rel=1e-12, abs=1e-15)
        if terminated:
            break
    assert terminated and steps > 1, "the weak robot must stand a moment, then fall within the rollout"


@pytest.mark.parametrize("use_numba", [True, False])
def test_action_of_the_wrong_length_is_refused(use_numba):
    if use_numba:
        pytest.importorskip("numba")
    env = AnymalEnv(use_numba=use_numba)
    env.reset(seed=0)
    env.step(np.zeros((1, 12), dtype=np.float32))  # a batch of one, as some callers pass it
    for length in (11, 13):
        with pytest.raises(ValueError):
            env.step(np.zeros(length, dtype=np.float32))


def test_use_numba_without_numba_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # makes `import numba` fail
    with pytest.raises(ImportError, match=r"sb3_hmp\[numba\]"):
        AnymalEnv(use_numba=True)


def test_pd_controller_closed_form():
    controller = PDController(kp=80.0, kd=2.0, torque_limit=80.0, action_scale=0.5)
    np.testing.assert_allclose(controller.targets(np.array([2.0, -0.5]), np.array([0.1, 0.2])), [0.6, -0.05])
    torques = controller.torques(np.array([0.3, 0.0, 2.0]), np.array([0.1, 0.0, 0.0]), np.array([1.0, -5.0, 0.0]))
    np.testing.assert_allclose(torques, [80 * 0.2 - 2.0, 10.0, 80.0])


def test_collapsing_robot_terminates_with_the_termination_reward():
    env = AnymalEnv(kp=2.0, kd=0.1, reset_noise_scale=0.0)  # too weak to carry its 45 kg
    env.reset(seed=0)
    steps, terminated = 0, False
    while not terminated and steps < 100:
        _, reward, terminated, _, info = env.step(np.zeros(12, dtype=np.float32))
        steps += 1
    assert terminated, "the collapsed robot must end the episode"
    touching = {env.model.body(env.model.geom_bodyid[geom]).name for pair in env.data.contact.geom for geom in pair}
    assert touching & {"base", "LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH"}
    assert info["base_height"] < 0.25
    assert reward == pytest.approx(0.3 * info["forward_velocity"] - info["torque_cost"] - 10.0)
    assert steps > 5, "it stands for a moment before collapsing"


def test_flipping_over_terminates_before_any_body_contact():
    env = AnymalEnv(reset_noise_scale=0.0)
    env.reset(seed=0)
    qpos = env.data.qpos.copy()
    qpos[2] = 2.0
    qpos[3:7] = quaternion_about([1, 0, 0], np.deg2rad(70))  # up axis at 20 degrees above the horizon: z = 0.34
    env.set_state(qpos, np.zeros(env.model.nv))
    _, _, terminated, _, _ = env.step(np.zeros(12, dtype=np.float32))
    assert terminated and env.data.ncon == 0


def test_observation_terms_match_the_state():
    env = AnymalEnv(reset_noise_scale=0.0)
    env.reset(seed=0)
    qpos, qvel = env.data.qpos.copy(), np.zeros(env.model.nv)
    qpos[2] = 2.0
    qpos[3:7] = quaternion_about([0, 0, 1], np.pi / 2)  # yawed left by 90 degrees
    qpos[JOINTS] = DEFAULT_JOINT_ANGLES + np.linspace(-0.1, 0.1, 12)
    qvel[0:3] = [1.0, 0.0, 0.5]  # world frame: forward in the world is to the robot's right
    qvel[3:6] = [0.0, 0.0, 0.8]  # body frame
    qvel[6:18] = np.linspace(1.0, 2.0, 12)
    env.set_state(qpos, qvel)
    observation = env._get_obs()
    np.testing.assert_allclose(observation[0:3], 2.0 * np.array([0.0, -1.0, 0.5]), atol=1e-6)
    np.testing.assert_allclose(observation[3:6], 0.25 * np.array([0.0, 0.0, 0.8]), atol=1e-6)
    np.testing.assert_allclose(observation[6:9], [0.0, 0.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(observation[9:21], np.linspace(-0.1, 0.1, 12), atol=1e-6)
    np.testing.assert_allclose(observation[21:33], 0.05 * np.linspace(1.0, 2.0, 12), atol=1e-6)
    np.testing.assert_array_equal(observation[33:45], np.zeros(12))


@pytest.mark.parametrize("task, cap", [("walk", 1.0), ("run", 4.0)])
def test_reward_is_capped_forward_speed_minus_torque_cost(task, cap):
    env = AnymalEnv(task=task, init_height=3.0, reset_noise_scale=0.0)
    env.reset(seed=0)
    qvel = np.zeros(env.model.nv)
    qvel[0] = 3.0
    env.set_state(env.data.qpos.copy(), qvel)
    # Zero actions hold the stance, so the legs do not push the base: it keeps its speed in free flight.
    _, reward, _, _, info = env.step(np.zeros(12, dtype=np.float32))
    torques = env.data.actuator_force
    assert info["forward_velocity"] == pytest.approx(3.0, abs=1e-3)
    assert info["torque_cost"] == pytest.approx(4e-5 * float(torques @ torques))
    assert reward == pytest.approx(0.3 * min(info["forward_velocity"], cap) - info["torque_cost"])


def rollout(env, seed, n_steps=40):
    observations, rewards = [env.reset(seed=seed)[0]], []
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, size=(n_steps, 12)).astype(np.float32)
    for action in actions:
        observation, reward, *_ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
    return np.array(observations), np.array(rewards)


def test_same_seed_and_actions_give_identical_rollouts():
    env = gym.make("sb3_hmp/anymal-run-v0")
    first, second, other = rollout(env, 3), rollout(env, 3), rollout(env, 4)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert not np.array_equal(first[0][0], other[0][0]), "the seed must change the initial joint noise"


def test_gymnasium_and_sb3_checkers_pass():
    env = gym.make("sb3_hmp/anymal-walk-v0").unwrapped
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)


def test_pickles_and_runs_in_subproc_vec_env():
    env = AnymalEnv(task="run", kp=60.0, substeps=5, physics_dt=0.004)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.controller == PDController(kp=60.0)
    assert clone.model.opt.timestep == pytest.approx(0.004) and clone.dt == pytest.approx(0.02)
    np.testing.assert_array_equal(rollout(clone, 1)[0], rollout(env, 1)[0])
    # Workers start from a fresh interpreter (forkserver), so the id names the module that registers it.
    vec_env = make_vec_env("sb3_hmp.envs:sb3_hmp/anymal-walk-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        observations = vec_env.reset()
        observations, rewards, _, _ = vec_env.step(np.zeros((2, 12), dtype=np.float32))
        assert observations.shape == (2, 45) and np.all(np.isfinite(rewards))
    finally:
        vec_env.close()


def test_rendered_png_shows_the_robot(tmp_path):
    env = gym.make("sb3_hmp/anymal-walk-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(12, dtype=np.float32))
    path = tmp_path / "anymal.png"
    iio.imwrite(path, env.render())
    frame = iio.imread(path).astype(int)
    assert frame.shape == (120, 160, 3)
    assert frame.std() > 10, "a blank frame has no variation"
    red, green, blue = frame[..., 0], frame[..., 1], frame[..., 2]
    shell = (red > 100) & (red > 2 * green) & (red > 2 * blue)  # the base's red shell; floor and sky are blue-grey
    assert shell.mean() > 0.01
    rows, columns = np.nonzero(shell)
    assert abs(rows.mean() - 60) < 30 and abs(columns.mean() - 80) < 40, "the tracking camera keeps the robot centred"


def test_tracking_camera_follows_the_robot():
    env = AnymalEnv(render_mode="rgb_array", width=64, height=48, init_height=3.0)
    env.reset(seed=0)
    qvel = np.zeros(env.model.nv)
    qvel[0] = 10.0
    env.set_state(env.data.qpos.copy(), qvel)
    for _ in range(10):
        env.step(np.zeros(12, dtype=np.float32))
    camera = env.model.camera("track").id
    offset = env.data.cam_xpos[camera] - env.data.subtree_com[env.model.body("base").id]
    np.testing.assert_allclose(offset[:2], [0.0, -2.2], atol=0.05)


def write_fake_menagerie(root, base_mass):
    """A stand-in for a Menagerie checkout: our model under Menagerie's file layout, with a different base mass."""
    tree = ElementTree.parse(primitive_model_path())
    tree.getroot().find(".//body[@name='base']/inertial").set("mass", str(base_mass))
    (root / "anybotics_anymal_c").mkdir(parents=True)
    tree.write(root / "anybotics_anymal_c" / "scene.xml")


def test_menagerie_model_loads_from_menagerie_root(tmp_path, monkeypatch):
    write_fake_menagerie(tmp_path, base_mass=25.0)
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    env = AnymalEnv(model_path="menagerie")
    assert env.model.body("base").mass[0] == pytest.approx(25.0)
    explicit = AnymalEnv(model_path=tmp_path / "anybotics_anymal_c" / "scene.xml")
    assert explicit.model.body_mass.sum() == pytest.approx(env.model.body_mass.sum())
    assert rollout(env, 0, n_steps=5)[0].shape == (6, 45)


def test_model_without_the_tracking_camera_gets_one(tmp_path):
    tree = ElementTree.parse(primitive_model_path())
    base = tree.getroot().find(".//body[@name='base']")
    base.remove(base.find("camera"))
    tree.write(tmp_path / "no_camera.xml")
    env = AnymalEnv(model_path=tmp_path / "no_camera.xml")
    assert env.model.ncam == 1 and env.model.camera("track").mode == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM


def test_menagerie_without_root_or_file_gives_clear_errors(tmp_path, monkeypatch):
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    with pytest.raises(ValueError, match="MENAGERIE_ROOT"):
        AnymalEnv(model_path="menagerie")
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="MENAGERIE_ROOT"):
        AnymalEnv(model_path="menagerie")
    with pytest.raises(FileNotFoundError, match="model_path"):
        AnymalEnv(model_path=tmp_path / "missing.xml")


def test_model_lacking_anymal_joints_is_rejected(tmp_path):
    shutil.copy(primitive_model_path(), tmp_path / "renamed.xml")
    text = (tmp_path / "renamed.xml").read_text().replace('name="LF_KFE"', 'name="LF_KNEE"')
    (tmp_path / "renamed.xml").write_text(text)
    with pytest.raises(ValueError, match="LF_KFE"):
        AnymalEnv(model_path=tmp_path / "renamed.xml")


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"task": "trot"}, "task"),
        ({"kp": -1.0}, "kp"),
        ({"kd": -0.5}, "kd"),
        ({"torque_limit": 0.0}, "torque_limit"),
        ({"action_scale": 0.0}, "action_scale"),
        ({"substeps": 0}, "substeps"),
        ({"physics_dt": 0.0}, "physics_dt"),
        ({"min_upright": 1.5}, "min_upright"),
        ({"max_forward_velocity": -1.0}, "max_forward_velocity"),
        ({"reset_noise_scale": -0.1}, "reset_noise_scale"),
        ({"use_numba": "yes"}, "use_numba"),
    ],
)
def test_bad_arguments_raise_errors_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        AnymalEnv(**kwargs)
