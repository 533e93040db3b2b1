"""Import a file of ``scripts/`` as a module: the scripts are not a package, so the tests load them by path."""

import importlib.util
from pathlib import Path
from types import ModuleType

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(name: str) -> ModuleType:
    """
    Import ``scripts/<name>.py`` as a fresh module, to call its functions and its ``main`` in-process.

    :param name: The script's file name without ``.py``.
    :return: The executed module, named ``scripts_<name>``.
    """
    spec = importlib.util.spec_from_file_location(f"scripts_{name}", SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
