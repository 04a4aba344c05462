"""The ``tetra`` command: one entry point, one sub-command per job.

Each sub-command lives in its own module and is imported only when it runs, so that, for example,
``tetra console`` on an operator laptop never imports OpenCV, MuJoCo or a DAQ driver.
"""

from __future__ import annotations

import importlib
import sys

#: sub-command -> ("module:function", one-line help). The function takes argv and returns an exit code.
COMMANDS: dict[str, tuple[str, str]] = {
    "kinematics": ("common.gait_cli:main", "print a gait's 12 pressure trajectories as CSV"),
    "edge": ("robot_edge.service:main", "run the onboard edge service (control loop, camera, Zenoh)"),
    "console": ("console.app:main", "run the operator console (Textual TUI)"),
    "calibrate": ("robot_edge.vision.calibrate:main", "calibrate the stereo camera from chessboard views"),
    "demo": ("tetra.demo:main", "simulated robot + console over Zenoh on this machine"),
    "router": ("robot_edge.router:main", "run a Zenoh router (Python session in router mode)"),
    "record": ("recording.cli:main", "record a robot's messages to an MCAP file"),
    "replay": ("recording.replay:main", "publish a recording on Zenoh at its recorded pace"),
    "report": ("console.report:main", "draw figures from a recording"),
    "foxglove": ("viewer.bridge:main", "serve a robot's live streams to Foxglove (WebSocket, localhost)"),
    "pilot": ("pilot.main:main", "drive a robot to a goal by itself, as a console would (docs/autonomy.md)"),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: tetra <command> [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "Run 'tetra <command> --help' for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``tetra <command> ...`` to the command's ``main(argv)``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help", "help"}:
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"tetra: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    target, _ = COMMANDS[name]
    module_name, func_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"tetra: the '{name}' command is not available in this build ({exc})", file=sys.stderr)
            return 2
        raise
    result: int = getattr(module, func_name)(rest)
    return result


if __name__ == "__main__":
    sys.exit(main())
