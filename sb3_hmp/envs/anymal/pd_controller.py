"""Joint PD control of ANYmal: policy actions become joint position targets tracked by a torque-limited PD law."""

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class PDController:
    """
    The PD law ``tau = clip(kp * (q_des - q) - kd * dq, -torque_limit, torque_limit)`` with ``q_des = q_default +
    action_scale * action``. Defaults are legged_gym's ANYmal C settings.

    The law runs inside MuJoCo as ``position`` actuators (:meth:`configure` writes the gains into the model) rather
    than in Python at every physics substep: MuJoCo evaluates it in C at each substep, and its implicit integrators
    treat the ``kd`` term implicitly, which keeps it stable at a 5 ms step.

    :param kp: Proportional gain in N m / rad.
    :param kd: Derivative gain in N m s / rad.
    :param torque_limit: Largest absolute joint torque in N m.
    :param action_scale: Joint-angle offset in rad of an action of 1.
    """

    kp: float = 80.0
    kd: float = 2.0
    torque_limit: float = 80.0
    action_scale: float = 0.5

    def __post_init__(self) -> None:
        for name in ("kp", "torque_limit", "action_scale"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}.")
        if not np.isfinite(self.kd) or self.kd < 0:
            raise ValueError(f"kd must be a non-negative number, got {self.kd!r}.")

    def targets(self, action: np.ndarray, default_positions: np.ndarray) -> np.ndarray:
        """
        Joint position targets of an action.

        :param action: Action in [-1, 1] per joint; values outside are clipped.
        :param default_positions: Joint angles of the nominal stance, in rad.
        :return: ``q_des`` in rad.
        """
        return default_positions + self.action_scale * np.clip(action, -1.0, 1.0)

    def torques(self, targets: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """
        Joint torques the PD law commands.

        :param targets: ``q_des`` in rad.
        :param positions: Joint angles ``q`` in rad.
        :param velocities: Joint velocities ``dq`` in rad/s.
        :return: Torques in N m.
        """
        return np.clip(self.kp * (targets - positions) - self.kd * velocities, -self.torque_limit, self.torque_limit)

    def configure(self, model: mujoco.MjModel, actuator_ids: np.ndarray, default_positions: np.ndarray) -> None:
        """
        Turn the given actuators into this PD law, driven directly by the action: ``ctrl = action``.

        MuJoCo's affine actuator ``gain * ctrl + bias0 + bias1 * q + bias2 * dq`` is the PD law with
        ``gain = kp * action_scale``, ``bias0 = kp * q_default``, ``bias1 = -kp`` and ``bias2 = -kd``; its control
        range [-1, 1] clips the action and its force range the torque.

        :param model: MuJoCo model; modified in place.
        :param actuator_ids: Indices of the joint actuators, which must act directly on one joint each.
        :param default_positions: ``q_default`` of each actuator's joint, in rad.
        """
        for actuator_id in actuator_ids:
            # int() on both sides: MuJoCo 4 no longer equates its enums with numpy integers.
            if int(model.actuator_trntype[actuator_id]) != int(mujoco.mjtTrn.mjTRN_JOINT):
                raise ValueError(f"Actuator {model.actuator(actuator_id).name!r} must drive a joint to be PD-controlled.")
            if int(model.actuator_dyntype[actuator_id]) != int(mujoco.mjtDyn.mjDYN_NONE):
                raise ValueError(f"Actuator {model.actuator(actuator_id).name!r} must have no activation dynamics.")
        model.actuator_gaintype[actuator_ids] = mujoco.mjtGain.mjGAIN_FIXED
        model.actuator_biastype[actuator_ids] = mujoco.mjtBias.mjBIAS_AFFINE
        model.actuator_gainprm[actuator_ids, :] = 0.0
        model.actuator_gainprm[actuator_ids, 0] = self.kp * self.action_scale
        model.actuator_biasprm[actuator_ids, :] = 0.0
        model.actuator_biasprm[actuator_ids, 0] = self.kp * np.asarray(default_positions)
        model.actuator_biasprm[actuator_ids, 1] = -self.kp
        model.actuator_biasprm[actuator_ids, 2] = -self.kd
        model.actuator_gear[actuator_ids, :] = 0.0
        model.actuator_gear[actuator_ids, 0] = 1.0
        model.actuator_forcelimited[actuator_ids] = 1
        model.actuator_forcerange[actuator_ids] = (-self.torque_limit, self.torque_limit)
        model.actuator_ctrllimited[actuator_ids] = 1
        model.actuator_ctrlrange[actuator_ids] = (-1.0, 1.0)
