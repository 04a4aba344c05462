"""Stick inputs: one interface (``StickInput``), four drivers, one lazy factory (``open_input``).

Every driver delivers the stick in the paper's units, sigma_x and sigma_y in [-sigma_max, sigma_max]
(Sec. V-B; +x = right/turn right, +y = forward), plus whether the operator's enable (deadman) is held.
Drivers that need a vendor library (evdev, nidaqmx) import it only when they are opened.
"""

from console.input.base import StickInput, StickSample, open_input

__all__ = ["StickInput", "StickSample", "open_input"]
