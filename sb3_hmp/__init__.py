import os

# Imported with the package, as SB3 does: a lazy module __getattr__ here made Ray's workers hang while unpickling
# sweep trials (scripts/sweep.py). The checkpoint mechanics still import no learner themselves.
from sb3_hmp.hmp import HMP

_version_file = os.path.join(os.path.dirname(__file__), "version.txt")
with open(_version_file) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["HMP", "__version__"]
