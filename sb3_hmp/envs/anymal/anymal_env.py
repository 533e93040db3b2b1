"""ANYmal C locomotion with joint PD position targets, in MuJoCo."""

import importlib
import importlib.util
import math
import os
from types import ModuleType
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.utils import EzPickle

from sb3_hmp.envs.anymal.model_path import resolve_model_path
from sb3_hmp.envs.anymal.pd_controller import PDController
from sb3_hmp.envs.headless import default_to_headless_rendering
from sb3_hmp.envs.optional_dependency import import_optional

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{joint}" for leg in ("LF", "RF", "LH", "RH") for joint in ("HAA", "HFE", "KFE"))
"""Joint order of actions and observations (ANYbotics' order)."""

DEFAULT_JOINT_ANGLES = np.array([0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8])
"""Nominal stance in rad, legged_gym's ``default_joint_angles`` for ANYmal C."""

MAX_FORWARD_VELOCITY = {"walk": 1.0, "run": 4.0}
"""Forward speed in m/s beyond which a task stops rewarding speed (``run`` uses RaiSim rsg_anymal's 4 m/s)."""

# legged_gym's observation scales, which bring the terms to comparable magnitudes.
LINEAR_VELOCITY_SCALE = 2.0
ANGULAR_VELOCITY_SCALE = 0.25
JOINT_VELOCITY_SCALE = 0.05

OBSERVATION_SIZE = 3 + 3 + 3 + 12 + 12 + 12

# The observed sensors are, in order, base velocity, base angular velocity, world z axis in the base frame, q, dq and the
# last action (clipped); subtracting the offset and scaling turns them into the documented observation (gravity = -z).
_OBSERVATION_OFFSET = np.concatenate([np.zeros(9), DEFAULT_JOINT_ANGLES, np.zeros(24)]).astype(np.float32)
_OBSERVATION_SCALE = np.concatenate(
    [
        np.full(3, LINEAR_VELOCITY_SCALE),
        np.full(3, ANGULAR_VELOCITY_SCALE),
        np.full(3, -1.0),
        np.ones(12),
        np.full(12, JOINT_VELOCITY_SCALE),
        np.ones(12),
    ]
).astype(np.float32)

_TERMINAL_BODIES = ("base", "LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH")
_PREFIX = "sb3_hmp_"
_TOUCH_MARGIN = 0.01
_HIDDEN_GROUP = 5  # the viewer shows site groups 0-2 by default; the sites added here are not for looking at
_SITE_SHAPES = {
    int(shape)
    for shape in (
        mujoco.mjtGeom.mjGEOM_SPHERE,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        mujoco.mjtGeom.mjGEOM_BOX,
    )
}

TRACKING_CAMERA = "track"


def _index_or_slice(indices: np.ndarray) -> slice | np.ndarray:
    # Slicing returns a view without a gather; every supported model stores its leg joints contiguously.
    if np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


def _compiled_step_module(use_numba: bool | None) -> ModuleType | None:
    if use_numba is None:
        use_numba = importlib.util.find_spec("numba") is not None
    elif not isinstance(use_numba, bool):
        raise ValueError(f"use_numba must be True, False or None, got {use_numba!r}.")
    if not use_numba:
        return None
    import_optional("numba", extra="numba")
    return importlib.import_module("sb3_hmp.envs.anymal.compiled_step")


class AnymalEnv(MujocoEnv, EzPickle):
    """
    ANYmal C on flat ground, rewarded for forward speed.

    Actions ``a`` in [-1, 1]^12 (joint order :data:`JOINT_NAMES`) set joint targets ``q_des = q_default +
    action_scale * a`` that a torque-limited PD law tracks for ``substeps`` physics steps (defaults: legged_gym's
    kp 80, kd 2, 80 N m, 50 Hz control over 4 steps of 5 ms).

    Observation (45, float32): base linear velocity (x2) and angular velocity (x0.25) in the body frame, gravity
    in the body frame, joint angles minus the stance, joint velocities (x0.05), the last action.

    Reward (RaiSim rsg_anymal's): ``forward_reward_weight * min(v_x, max_forward_velocity) - torque_cost_weight *
    |tau|^2`` with ``v_x`` the base's forward speed in its own frame, plus ``termination_reward`` on the step that
    ends the episode. An episode terminates when the base or a thigh touches the ground or the base tilts until its
    up axis has a world z-component below ``min_upright``; registered ids truncate after 1000 steps (20 s).

    :param task: ``"walk"`` (speed rewarded up to 1 m/s) or ``"run"`` (up to 4 m/s).
    :param model_path: ``None`` for the shipped primitive model, ``"menagerie"`` for MuJoCo Menagerie's ANYmal C
        under ``$MENAGERIE_ROOT``, or the path of an MJCF file with the same joint and body names.
    :param kp: PD proportional gain in N m / rad.
    :param kd: PD derivative gain in N m s / rad.
    :param torque_limit: Joint torque limit in N m.
    :param action_scale: Joint-angle offset in rad of an action of 1.
    :param physics_dt: Physics step in s.
    :param substeps: Physics steps per control step.
    :param max_forward_velocity: Speed cap of the reward in m/s; ``None`` uses the task's.
    :param forward_reward_weight: Weight of the forward-speed term.
    :param torque_cost_weight: Weight of the squared-torque cost.
    :param termination_reward: Reward added on the step that terminates the episode.
    :param min_upright: Smallest allowed world z-component of the base's up axis; below it the episode terminates.
    :param init_height: Base height in m at reset, with the legs in the nominal stance.
    :param reset_noise_scale: Half-width in rad of the uniform noise added to the joint angles at reset.
    :param render_mode: ``None``, ``"human"``, ``"rgb_array"`` or ``"depth_array"``.
    :param width: Width in pixels of rendered frames.
    :param height: Height in pixels of rendered frames.
    :param use_numba: Whether the observation, reward and termination are computed by a numba kernel
        (:mod:`sb3_hmp.envs.anymal.compiled_step`, extra ``numba``) instead of numpy: about 3 % of a step faster,
        with bitwise-equal observations. ``None`` uses numba when it is installed.
    """

    # An instance attribute in gymnasium.Env (render_fps depends on the control step), hence no ClassVar.
    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        task: str = "walk",
        model_path: str | os.PathLike[str] | None = None,
        kp: float = 80.0,
        kd: float = 2.0,
        torque_limit: float = 80.0,
        action_scale: float = 0.5,
        physics_dt: float = 0.005,
        substeps: int = 4,
        max_forward_velocity: float | None = None,
        forward_reward_weight: float = 0.3,
        torque_cost_weight: float = 4e-5,
        termination_reward: float = -10.0,
        min_upright: float = 0.5,
        init_height: float = 0.56,
        reset_noise_scale: float = 0.1,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        use_numba: bool | None = None,
    ) -> None:
        EzPickle.__init__(
            self,
            task,
            model_path,
            kp,
            kd,
            torque_limit,
            action_scale,
            physics_dt,
            substeps,
            max_forward_velocity,
            forward_reward_weight,
            torque_cost_weight,
            termination_reward,
            min_upright,
            init_height,
            reset_noise_scale,
            render_mode,
            width,
            height,
            use_numba,
        )
        if task not in MAX_FORWARD_VELOCITY:
            raise ValueError(f"Unknown ANYmal task={task!r}; choose one of {sorted(MAX_FORWARD_VELOCITY)}.")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}.")
        for name, value in (("physics_dt", physics_dt), ("init_height", init_height)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}.")
        if not reset_noise_scale >= 0:
            raise ValueError(f"reset_noise_scale must be non-negative, got {reset_noise_scale!r}.")
        if not -1.0 <= min_upright < 1.0:
            raise ValueError(f"min_upright must lie in [-1, 1), got {min_upright!r}.")
        if max_forward_velocity is not None and not max_forward_velocity > 0:
            raise ValueError(f"max_forward_velocity must be positive or None, got {max_forward_velocity!r}.")
        self._compiled_step = _compiled_step_module(use_numba)
        self.controller = PDController(kp=kp, kd=kd, torque_limit=torque_limit, action_scale=action_scale)
        resolved_model_path = resolve_model_path(model_path)
        default_to_headless_rendering()

        self.task = task
        self.max_forward_velocity = MAX_FORWARD_VELOCITY[task] if max_forward_velocity is None else max_forward_velocity
        self.forward_reward_weight = forward_reward_weight
        self.torque_cost_weight = torque_cost_weight
        self.termination_reward = termination_reward
        self.min_upright = min_upright
        self.init_height = init_height
        self.reset_noise_scale = reset_noise_scale
        self._physics_dt = physics_dt
        self.metadata = {**self.metadata, "render_fps": round(1.0 / (physics_dt * substeps))}

        observation_space = spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_SIZE,), dtype=np.float32)
        MujocoEnv.__init__(
            self,
            str(resolved_model_path),
            frame_skip=substeps,
            observation_space=observation_space,
            render_mode=render_mode,
            width=width,
            height=height,
            camera_name=TRACKING_CAMERA,
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(len(JOINT_NAMES),), dtype=np.float32)

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        # Called by MujocoEnv.__init__; edits the model before MujocoEnv reads its timestep.
        spec = mujoco.MjSpec.from_file(self.fullpath)
        unedited = spec.compile()
        self._check_model(unedited)
        actuator_ids = self._joint_actuators(unedited)
        self._add_camera(spec)
        self._add_sensors(spec, unedited, actuator_ids)
        model = spec.compile()  # adds no actuators, so actuator_ids stay valid
        model.opt.timestep = self._physics_dt
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self.actuator_ids = actuator_ids
        self.controller.configure(model, actuator_ids, DEFAULT_JOINT_ANGLES)
        data = mujoco.MjData(model)
        self._index_data(model, data)
        return model, data

    def _check_model(self, model: mujoco.MjModel) -> None:
        joints = {model.joint(joint_id).name for joint_id in range(model.njnt)}
        bodies = {model.body(body_id).name for body_id in range(model.nbody)}
        missing = [name for name in JOINT_NAMES if name not in joints] + [
            name for name in _TERMINAL_BODIES if name not in bodies
        ]
        if missing:
            raise ValueError(f"The model at model_path={self.fullpath!r} lacks the ANYmal joints or bodies {missing}.")
        root_joint = model.body_jntadr[model.body("base").id]
        # int() on both sides: MuJoCo 4 no longer equates its enums with numpy integers.
        if root_joint < 0 or int(model.jnt_type[root_joint]) != int(mujoco.mjtJoint.mjJNT_FREE):
            raise ValueError(f"The body 'base' of the model at model_path={self.fullpath!r} needs a free joint.")

    @staticmethod
    def _add_camera(spec: mujoco.MjSpec) -> None:
        if TRACKING_CAMERA in [camera.name for camera in spec.cameras]:
            return
        camera = spec.body("base").add_camera(name=TRACKING_CAMERA, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM)
        camera.pos = [0.0, -2.2, 0.45]
        camera.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        camera.alt.xyaxes = [1.0, 0.0, 0.0, 0.0, 0.25, 1.0]

    def _joint_actuators(self, model: mujoco.MjModel) -> np.ndarray:
        actuator_ids = []
        for name in JOINT_NAMES:
            driving = np.flatnonzero(model.actuator_trnid[:, 0] == model.joint(name).id)
            if len(driving) != 1:
                raise ValueError(f"The model at model_path={self.fullpath!r} needs exactly one actuator on joint {name}.")
            actuator_ids.append(int(driving[0]))
        return np.array(actuator_ids)

    @staticmethod
    def _add_sensors(spec: mujoco.MjSpec, model: mujoco.MjModel, actuator_ids: np.ndarray) -> None:
        # Sensors let MuJoCo compute the base state, torques and ground contacts in C, laid out in two contiguous blocks
        # that step() reads at once: the observation, then the scalars of reward and termination. The few sensors both
        # blocks need are duplicated; computing them twice in C costs less than another read in Python.
        spec.body("base").add_site(name=_PREFIX + "imu", group=_HIDDEN_GROUP)
        site, xbody = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_XBODY

        def add_base_velocity(name: str) -> None:
            spec.add_sensor(
                name=_PREFIX + name, type=mujoco.mjtSensor.mjSENS_VELOCIMETER, objtype=site, objname=_PREFIX + "imu"
            )

        def add_up_axis(name: str) -> None:  # the world z axis in the base frame; its z is the base up axis' world z
            spec.add_sensor(
                name=_PREFIX + name,
                type=mujoco.mjtSensor.mjSENS_FRAMEZAXIS,
                objtype=xbody,
                objname="world",
                reftype=xbody,
                refname="base",
            )

        add_base_velocity("linvel")
        spec.add_sensor(name=_PREFIX + "angvel", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=site, objname=_PREFIX + "imu")
        add_up_axis("up")
        for sensor_type in (mujoco.mjtSensor.mjSENS_JOINTPOS, mujoco.mjtSensor.mjSENS_JOINTVEL):
            for joint in JOINT_NAMES:
                spec.add_sensor(
                    name=f"{_PREFIX}{joint}_{int(sensor_type)}",
                    type=sensor_type,
                    objtype=mujoco.mjtObj.mjOBJ_JOINT,
                    objname=joint,
                )
        # No sensor reads ctrl, so step() writes the action into this user sensor, which MuJoCo leaves alone but for
        # clipping it to the cutoff at the next position stage.
        spec.add_sensor(
            name=_PREFIX + "last_action",
            type=mujoco.mjtSensor.mjSENS_USER,
            dim=len(JOINT_NAMES),
            cutoff=1.0,
            needstage=mujoco.mjtStage.mjSTAGE_POS,
            datatype=mujoco.mjtDataType.mjDATATYPE_REAL,
        )

        add_base_velocity("forward_velocity")
        add_up_axis("upright")
        spec.add_sensor(name=_PREFIX + "base_position", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=xbody, objname="base")
        for joint, actuator_id in zip(JOINT_NAMES, actuator_ids, strict=True):
            actuator = spec.actuators[actuator_id]
            actuator.name = actuator.name or f"{_PREFIX}{joint}"
            spec.add_sensor(
                name=f"{_PREFIX}{joint}_torque",
                type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
                objname=actuator.name,
            )
        # A touch sensor per collision geom of the base and thighs, on a site of the geom's shape, slightly larger.
        touch_count = 0
        for body_name in _TERMINAL_BODIES:
            body_id = model.body(body_name).id
            for geom_id in np.flatnonzero(model.geom_bodyid == body_id):
                if model.geom_contype[geom_id] == 0 and model.geom_conaffinity[geom_id] == 0:
                    continue
                geom_type = int(model.geom_type[geom_id])
                if geom_type not in _SITE_SHAPES:
                    raise ValueError(f"Collision geom {geom_id} of body {body_name!r} must be a primitive shape.")
                name = f"{_PREFIX}touch{touch_count}"
                spec.body(body_name).add_site(
                    name=name,
                    type=mujoco.mjtGeom(geom_type),
                    size=model.geom_size[geom_id] + _TOUCH_MARGIN,
                    pos=model.geom_pos[geom_id],
                    quat=model.geom_quat[geom_id],
                    group=_HIDDEN_GROUP,
                    rgba=[0.0, 0.0, 0.0, 0.0],
                )
                spec.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_TOUCH, objtype=site, objname=name)
                touch_count += 1

    def _index_data(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        # Views into data, made once: each access to an MjData attribute builds a new numpy array (about 0.5 us).
        joint_ids = [model.joint(name).id for name in JOINT_NAMES]
        self._joint_qpos = _index_or_slice(model.jnt_qposadr[joint_ids])
        root_joint = model.body_jntadr[model.body("base").id]
        self._base_height_qpos = int(model.jnt_qposadr[root_joint]) + 2
        self._ctrl = data.ctrl
        self._actuator_index = _index_or_slice(self.actuator_ids)
        self._sensordata = data.sensordata  # for the numba kernel, which takes addresses rather than views
        self._observed_start = int(model.sensor(_PREFIX + "linvel").adr[0])
        self._observed_sensors = data.sensordata[self._observed_start : self._observed_start + OBSERVATION_SIZE]
        self._last_action_sensor = self._observed_sensors[-len(JOINT_NAMES) :]
        self._scalars_start = int(model.sensor(_PREFIX + "forward_velocity").adr[0])
        self._scalar_sensors = data.sensordata[self._scalars_start :]
        # Indices into the scalar block, in the order _add_sensors adds its sensors: velocity (x: forward), up axis
        # (z: upright), base position (z: height), torques, touches.
        self._upright_index, self._height_index = 5, 8
        self._torques = slice(9, 9 + len(JOINT_NAMES))
        self._touches = slice(9 + len(JOINT_NAMES), None)
        self._n_touches = len(self._scalar_sensors) - self._torques.stop

    @property
    def default_joint_angles(self) -> np.ndarray:
        """Nominal stance in rad, in :data:`JOINT_NAMES` order."""
        return DEFAULT_JOINT_ANGLES.copy()

    def _get_obs(self) -> np.ndarray:
        observation = np.subtract(self._observed_sensors, _OBSERVATION_OFFSET, dtype=np.float32)
        observation *= _OBSERVATION_SCALE
        return observation

    # MujocoEnv annotates float64 observations and rewards; ours are float32 arrays and Python floats.
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """
        Track the joint targets of ``action`` for one control step.

        :param action: Action in [-1, 1]^12; values outside are clipped.
        :return: Observation, reward, terminated (fall), truncated (always False; the registered TimeLimit truncates),
            info with ``forward_velocity`` (m/s), ``torque_cost`` and ``base_height`` (m).
        """
        # Right after the physics (cold caches) each numpy call costs about 1 % of the step: hence few, fused ones, or
        # a numba kernel (compiled_step) that does the same in one call.
        model, data = self.model, self.data
        compiled = self._compiled_step
        # The actuators hold the stance offset and the action scale (PDController.configure): ctrl is the action, and
        # MuJoCo clamps it to their [-1, 1] control range, as the last-action sensor's cutoff clamps the observed copy.
        self._ctrl[self._actuator_index] = action
        self._last_action_sensor[:] = action
        # The same substeps as mj_step(nstep=frame_skip), with the first step's halves moved: its first half (mj_step1)
        # ran at the end of the previous step, so the position and velocity stages (and the sensors read below) are
        # computed for the state being observed rather than for the one a substep before.
        mujoco.mj_step2(model, data)
        if self.frame_skip > 1:
            mujoco.mj_step(model, data, nstep=self.frame_skip - 1)
        mujoco.mj_step1(model, data)
        if compiled is None:
            observation, reward, terminated, forward_velocity, torque_cost, base_height = self._step_outcome()
        else:
            observation, reward, terminated, forward_velocity, torque_cost, base_height = compiled.step_outcome(
                self._sensordata,
                self._observed_start,
                _OBSERVATION_OFFSET,
                _OBSERVATION_SCALE,
                self._scalars_start,
                len(JOINT_NAMES),
                self._n_touches,
                self.forward_reward_weight,
                self.max_forward_velocity,
                self.torque_cost_weight,
                self.min_upright,
                self.termination_reward,
            )
        if self.render_mode == "human":
            self.render()
        info = {"forward_velocity": forward_velocity, "torque_cost": torque_cost, "base_height": base_height}
        return observation, reward, terminated, False, info

    def _step_outcome(self) -> tuple[np.ndarray, float, bool, float, float, float]:
        # compiled_step.step_outcome in numpy; Python floats from one tolist() cost less than numpy indexing and
        # reductions on these short arrays.
        scalars = self._scalar_sensors.tolist()
        forward_velocity = scalars[0]
        torque_cost = self.torque_cost_weight * math.hypot(*scalars[self._torques]) ** 2
        reward = self.forward_reward_weight * min(forward_velocity, self.max_forward_velocity) - torque_cost
        terminated = scalars[self._upright_index] < self.min_upright or any(scalars[self._touches])
        if terminated:
            reward += self.termination_reward
        return self._get_obs(), reward, terminated, forward_velocity, torque_cost, scalars[self._height_index]

    def reset_model(self) -> np.ndarray:
        """
        Put the robot in the nominal stance at ``init_height``, with uniform noise on the joint angles.

        :return: The first observation.
        """
        qpos = self.init_qpos.copy()
        qpos[self._base_height_qpos] = self.init_height
        noise = self.np_random.uniform(-self.reset_noise_scale, self.reset_noise_scale, size=len(JOINT_NAMES))
        qpos[self._joint_qpos] = DEFAULT_JOINT_ANGLES + noise
        self.set_state(qpos, np.zeros_like(self.init_qvel))
        self._ctrl[self._actuator_index] = 0.0
        self._last_action_sensor[:] = 0.0
        return self._get_obs()
