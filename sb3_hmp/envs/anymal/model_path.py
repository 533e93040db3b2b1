"""Where the ANYmal C model is read from: our primitive model, MuJoCo Menagerie's model, or a user's file."""

import os
from importlib import resources
from pathlib import Path

MENAGERIE = "menagerie"
"""Value of ``model_path`` that selects MuJoCo Menagerie's ANYmal C under ``$MENAGERIE_ROOT``."""

MENAGERIE_SCENE = Path("anybotics_anymal_c") / "scene.xml"


def primitive_model_path() -> Path:
    """
    Path of the ANYmal C model shipped with ``sb3_hmp`` (primitive collision geometry, no meshes).

    :return: Absolute path of ``sb3_hmp/envs/assets/anymal_c.xml``.
    """
    return Path(str(resources.files("sb3_hmp.envs") / "assets" / "anymal_c.xml")).resolve()


def resolve_model_path(model_path: str | os.PathLike[str] | None) -> Path:
    """
    Absolute path of the MJCF file to load; nothing is ever downloaded.

    :param model_path: ``None`` for the shipped model; ``"menagerie"`` for ``$MENAGERIE_ROOT/anybotics_anymal_c/scene.xml``
        (a local checkout of MuJoCo Menagerie); otherwise the path of an MJCF file.
    :return: The absolute path.
    :raises ValueError: If ``"menagerie"`` is asked for while ``MENAGERIE_ROOT`` is unset.
    :raises FileNotFoundError: If the file does not exist.
    """
    if model_path is None:
        return primitive_model_path()
    if str(model_path) == MENAGERIE:
        root = os.environ.get("MENAGERIE_ROOT")
        if not root:
            raise ValueError(
                "model_path='menagerie' needs the environment variable MENAGERIE_ROOT set to a local checkout of "
                "https://github.com/google-deepmind/mujoco_menagerie (or pass model_path='<path>/scene.xml')."
            )
        path = Path(root).expanduser() / MENAGERIE_SCENE
        if not path.is_file():
            raise FileNotFoundError(f"MENAGERIE_ROOT={root!r} has no {MENAGERIE_SCENE}; check the checkout.")
        return path.resolve()
    path = Path(model_path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"model_path={str(model_path)!r} is not an existing MJCF file.")
    return path.resolve()
