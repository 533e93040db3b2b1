"""
AnymalEnv's arithmetic after each physics step, compiled by numba (extra ``numba``).

The kernel does in one call what ``AnymalEnv._step_outcome`` does with numpy and Python floats when numba is absent:
right after a MuJoCo step each numpy call costs about 1 % of the control step, and it replaces about eight. The
observation is computed with the same float32 operations in the same order, so it is bitwise equal to the numpy
path's; the torque cost sums its squares in another order, so rewards agree to rounding. A test checks both.
(Writing the action stays in numpy: two slice assignments cost less than a kernel call's argument checks.)
"""

import numpy as np
from numba import njit


@njit(cache=True)
def step_outcome(
    sensordata: np.ndarray,
    observed_start: int,
    observation_offset: np.ndarray,
    observation_scale: np.ndarray,
    scalars_start: int,
    n_joints: int,
    n_touches: int,
    forward_reward_weight: float,
    max_forward_velocity: float,
    torque_cost_weight: float,
    min_upright: float,
    termination_reward: float,
) -> tuple[np.ndarray, float, bool, float, float, float]:  # pragma: no cover - compiled; checked against numpy
    """
    Observation, reward and termination from the two sensor blocks that ``AnymalEnv._add_sensors`` lays out.

    :param sensordata: ``MjData.sensordata`` after the step.
    :param observed_start: Address of the observed block.
    :param observation_offset: float32 offsets subtracted from the observed block.
    :param observation_scale: float32 scales applied after the offsets.
    :param scalars_start: Address of the scalar block: velocity (3), up axis (3), base position (3), torques, touches.
    :param n_joints: Number of torques.
    :param n_touches: Number of touch sensors.
    :param forward_reward_weight: Weight of the capped forward speed.
    :param max_forward_velocity: Cap of the forward speed in m/s.
    :param torque_cost_weight: Weight of the squared torques.
    :param min_upright: Smallest allowed world z-component of the base's up axis.
    :param termination_reward: Reward added on a terminating step.
    :return: Observation (float32), reward, terminated, forward velocity, torque cost, base height.
    """
    observation = np.empty(observation_offset.shape[0], dtype=np.float32)
    for index in range(observation.shape[0]):
        observation[index] = (np.float32(sensordata[observed_start + index]) - observation_offset[index]) * (
            observation_scale[index]
        )
    torques_start = scalars_start + 9
    squared_torques = 0.0
    for joint in range(n_joints):
        squared_torques += sensordata[torques_start + joint] ** 2
    terminated = sensordata[scalars_start + 5] < min_upright
    for touch in range(n_touches):
        terminated |= sensordata[torques_start + n_joints + touch] != 0.0
    forward_velocity = sensordata[scalars_start]
    torque_cost = torque_cost_weight * squared_torques
    reward = forward_reward_weight * min(forward_velocity, max_forward_velocity) - torque_cost
    if terminated:
        reward += termination_reward
    return observation, reward, terminated, forward_velocity, torque_cost, sensordata[scalars_start + 8]
