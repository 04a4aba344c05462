"""The simulated robot (MuJoCo): model, worlds, simulation, regulator and camera drivers (docs/simulation.md).

MuJoCo picks its OpenGL backend when it is first imported. The simulated camera only ever renders offscreen,
and on a machine without a display the default (GLFW) cannot, so without an explicit choice we ask for EGL
(headless, works on these machines). An explicit ``MUJOCO_GL`` always wins.
"""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
