"""Default to headless OpenGL so that ``render_mode="rgb_array"`` works on machines without a display."""

import os


def default_to_headless_rendering() -> None:
    """
    Select MuJoCo's EGL backend when the user chose no backend and there is no display.

    MuJoCo and dm_control read ``MUJOCO_GL`` when their rendering modules are first imported, so this must run before
    those imports. An explicit ``MUJOCO_GL`` (e.g. ``osmesa``) is always respected.
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
