"""Import of optional dependencies, with an error that names the extra to install."""

import importlib
from types import ModuleType


def import_optional(module_name: str, extra: str) -> ModuleType:
    """
    Import a module that ships with one of ``sb3_hmp``'s optional extras.

    :param module_name: Dotted name of the module, e.g. ``"dm_control.suite"``.
    :param extra: Name of the ``sb3_hmp`` extra that installs it, e.g. ``"dmc"``.
    :return: The imported module.
    :raises ImportError: If the module is missing; the message names the ``pip install`` command that fixes it.
    """
    try:
        return importlib.import_module(module_name)
    except ImportError as error:
        raise ImportError(
            f"This environment needs the optional dependency '{module_name.split('.')[0]}', "
            f"which is not installed. Install it with: pip install sb3_hmp[{extra}]"
        ) from error
