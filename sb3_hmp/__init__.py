import os

from sb3_hmp.hmp import HMP

_version_file = os.path.join(os.path.dirname(__file__), "version.txt")
with open(_version_file) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["HMP", "__version__"]
