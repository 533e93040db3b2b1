"""ANYmal C locomotion: the MuJoCo environment, its PD controller and the model files."""

from sb3_hmp.envs.optional_dependency import import_optional

# Before the modules below import mujoco, so that a missing MuJoCo names the extra that installs it.
import_optional("mujoco", extra="anymal")

from sb3_hmp.envs.anymal.anymal_env import DEFAULT_JOINT_ANGLES, JOINT_NAMES, AnymalEnv  # noqa: E402
from sb3_hmp.envs.anymal.model_path import primitive_model_path, resolve_model_path  # noqa: E402
from sb3_hmp.envs.anymal.pd_controller import PDController  # noqa: E402

__all__ = ["DEFAULT_JOINT_ANGLES", "JOINT_NAMES", "AnymalEnv", "PDController", "primitive_model_path", "resolve_model_path"]
