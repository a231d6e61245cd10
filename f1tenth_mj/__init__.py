"""f1tenth_mj: a MuJoCo racing testbed for F1TENTH cars and the reward signals that train them."""

import os
import sys

__version__ = "0.1.0"

# Both are read once, when mujoco/dm_control and torchrl are first imported, which is after this package
# on every path into the library. Without a display, dm_control's default GL back end (GLFW) prints a
# GLFWError on import: headless EGL (else OSMesa) instead, unless the user chose a back end; a display keeps
# GLFW, for windows. TorchRL's coloured log lines go to stderr, so a script's stdout is its JSON summary.
if "MUJOCO_GL" not in os.environ and sys.platform.startswith("linux") and not (
    os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
):
    import ctypes.util

    # dm_control fails to import with a back end whose library is missing: then GLFW stays, which only warns.
    for _backend, _library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(_library):
            os.environ["MUJOCO_GL"] = _backend
            break
os.environ.setdefault("TORCHRL_CONSOLE_STREAM", "stderr")
