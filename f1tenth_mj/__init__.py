"""f1tenth_mj: a MuJoCo racing testbed for F1TENTH cars and the reward signals that train them."""

import os
import sys

__version__ = "0.1.0"

# Both are read once, when mujoco/dm_control and torchrl are first imported, which is after this package
# on every path into the library. Without a display, dm_control's default GL back end (GLFW) prints a
# GLFWError on import: headless EGL instead, unless the user chose a back end (a display keeps GLFW, for
# windows). TorchRL's coloured log lines go to stderr, so a script's stdout is its JSON summary.
if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TORCHRL_CONSOLE_STREAM", "stderr")
