import os
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sb3_hmp.hmp import HMP

_version_file = os.path.join(os.path.dirname(__file__), "version.txt")
with open(_version_file) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["HMP", "__version__"]


def __getattr__(name: str) -> Any:
    # HMP is imported on first use, not with the package, so that importing a submodule (sb3_hmp.envs in env worker
    # processes, sb3_hmp.common.checkpoints) does not import the learner.
    if name == "HMP":
        from sb3_hmp.hmp import HMP

        return HMP
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
