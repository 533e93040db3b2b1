"""
Checks of a saved model file before SB3 deserializes it, so that a missing, truncated, corrupt or foreign file, or a
model of another algorithm, gets an error naming the file and the fix instead of a traceback from deep inside SB3.
"""

import io
import json
import os
import zipfile
import zlib
from pathlib import Path

from sb3_hmp.common.checkpoints import checkpoint_steps, latest_checkpoint


class ModelFileError(ValueError):
    """A file given to ``load`` is not a usable model of the expected algorithm."""


def resolve_model_path(path: str | os.PathLike[str], algorithm: str = "<algorithm class>") -> Path:
    """
    :param path: What the user passed to ``load``; like SB3, ``.zip`` may be left out.
    :param algorithm: Name of the algorithm class, for the message about a folder of checkpoints (e.g. ``"HMP"``).
    :return: The existing file.
    :raises FileNotFoundError: Naming the paths that were tried.
    """
    given = Path(path)
    if given.is_dir():
        hint = "Pass the .zip file saved by model.save()."
        if checkpoint_steps(given) is not None or latest_checkpoint(given) is not None:
            hint = (
                "It holds checkpoints: resume with sb3_hmp.common.checkpoints.load_checkpoint"
                f"({algorithm}, folder, env), or pass its model.zip."
            )
        raise FileNotFoundError(f"{given} is a folder, not a saved model. {hint}")
    for candidate in (given, given.with_name(given.name + ".zip")):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"No saved model at {given} (nor {given}.zip). Check the path, or save the model first.")


def check_model_file(path: str | os.PathLike[str], algorithm: str, required_members: tuple[str, ...]) -> Path:
    """
    Check that ``path`` is an intact SB3 zip of ``algorithm``.

    :param path: The file, with or without ``.zip``.
    :param algorithm: Name of the algorithm, for the messages (e.g. ``"HMP"``).
    :param required_members: Files the zip must hold besides ``data``, which mark the algorithm (e.g. ``"duals.pth"``).
    :return: The resolved file.
    :raises FileNotFoundError: If there is no such file.
    :raises ModelFileError: If it is truncated, corrupt, not an SB3 model, or a model of another algorithm.
    """
    file = resolve_model_path(path, algorithm)
    if not zipfile.is_zipfile(file):
        size = file.stat().st_size
        raise ModelFileError(
            f"{file} ({size} bytes) is not a zip archive: it is truncated (e.g. the save was interrupted), corrupt, or "
            f"not a saved model. Load an intact copy or an earlier checkpoint, or re-save the model with {algorithm}.save()."
        )
    try:
        with zipfile.ZipFile(file) as archive:
            damaged = archive.testzip()
            members = set(archive.namelist())
            raw_data = archive.read("data") if "data" in members else None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as error:
        raise ModelFileError(
            f"{file} is a damaged zip archive ({error}). Load an intact copy or an earlier checkpoint."
        ) from error
    if damaged is not None:
        raise ModelFileError(
            f"{file} is corrupt: its member {damaged!r} fails the CRC check. Load an intact copy or an earlier checkpoint."
        )
    if raw_data is None:
        raise ModelFileError(
            f"{file} is not a complete Stable-Baselines3 model: it has no 'data' member (it holds {sorted(members)[:3]}), so "
            f"it is truncated or another kind of zip. Load an intact copy or an earlier checkpoint, or pass the file "
            f"written by {algorithm}.save()."
        )
    try:
        data = json.load(io.BytesIO(raw_data))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ModelFileError(f"{file} has an unreadable 'data' member ({error}). Load an intact copy.") from error
    policy = data.get("policy_class", {}) if isinstance(data, dict) else {}
    saved_module = policy.get("__module__", "unknown") if isinstance(policy, dict) else "unknown"
    missing = [member for member in required_members if member not in members]
    if missing:
        owner = saved_module.split(".")[1] if saved_module.startswith("stable_baselines3.") else None
        fix = f"load it with stable_baselines3.{owner.upper()}.load()" if owner else "load it with the class that saved it"
        raise ModelFileError(
            f"{file} is not a {algorithm} model: its policy comes from {saved_module!r} and it lacks {missing}. It was "
            f"saved by another algorithm; {fix}, or pass a model saved by {algorithm}.save()."
        )
    return file
