"""Text panels: the robot (safety first, then gait, phase, remap) and the link (liveliness, endpoint, ages, rates).

Both render from one :class:`console.link.LinkStatus` snapshot, so what they show is consistent. When
the robot is offline the last known robot values stay visible, dimmed and marked as such, so the
operator knows what the robot was doing when the link went.

Both panels size themselves to their text (:class:`AutoHeight`): a state that adds a line (an e-stop
notice, an error, a wrapped hint) grows the panel on the screen, not only in the widget's render.
"""

from __future__ import annotations

from rich.cells import cell_len
from rich.text import Text
from textual.widgets import Static

from common.remap import ORIENTATIONS
from console.link import LinkStatus
from console.widgets.stick_view import bar

STATE_STALE = 0.5
"""s. A state older than this is shown as stale even while the robot's token is present."""


def _ms(seconds: float | None) -> str:
    return "—" if seconds is None else f"{seconds * 1000:.0f} ms" if seconds < 10 else f"{seconds:.0f} s"


def online(status: LinkStatus) -> bool:
    """The robot is reachable: its token is present and its state is fresh."""
    return status.robot_alive and status.state_age is not None and status.state_age < STATE_STALE


def _short(name: str, width: int = 24) -> str:
    """An id cut to ``width`` characters (console ids are "<hostname>-<pid>": the line must not grow without bound)."""
    return name if len(name) <= width else name[: width - 1] + "…"


def safety_line(status: LinkStatus | None) -> Text:
    """The safety state in words: e-stop (latched, by whom), safety state, fault, watchdog, who holds control.

    The first line of the robot panel, and what the too-small screen still shows: it is never left out.
    """
    text = Text()
    state = status.state if status is not None else None
    if status is None or state is None:
        text.append("safety unknown: no state from the robot yet", style="bold yellow")
        if status is not None and status.controls.estop:
            text.append("  E-STOP SENT ", style="bold white on red")
        return text
    sf = state.safety
    dim = "" if online(status) else "dim"
    if sf.estop_latched:
        text.append(f" E-STOP LATCHED by {_short(sf.estop_source or '?')} ", style="bold white on red")
        text.append(" r: reset", style="dim")
    elif status.controls.estop:
        text.append(" E-STOP SENT ", style="bold white on red")
    else:
        text.append("e-stop off", style=f"green {dim}")
    text.append("  safety ", style="dim")
    if sf.state == "fault":
        text.append(" FAULT ", style="bold white on red")
    else:
        text.append(sf.state, style=f"bold {dim}")
    text.append("  watchdog ", style="dim")
    text.append("TRIPPED" if sf.watchdog_tripped else "ok", style="bold yellow" if sf.watchdog_tripped else "green")
    text.append("  control ", style="dim")
    if sf.lease_holder is None:
        text.append("free", style="bold yellow")
        if not status.controls.want_control:
            text.append(" (t to take it)", style="dim")
    elif sf.lease_holder == status.console_id:
        text.append("this console", style="bold green")
    else:
        text.append(f"{_short(sf.lease_holder)}: watching only", style="bold yellow")
    if status.controls.want_control and sf.lease_holder != status.console_id:
        text.append(" – asking", style="dim")
    return text


class AutoHeight(Static):
    """A text panel whose height follows its text: a new text that needs another number of rows at the
    panel's width (more lines, or a line that now wraps) asks for a new layout, so the panel never stays at
    the height of its first text.

    Only then: a layout re-renders the whole screen (about 90 ms at 120x40 with a depth map in view, against a
    few ms for the panel alone), and the link panel's numbers change width with nearly every status update.
    """

    DEFAULT_CSS = """
    AutoHeight { height: auto; width: 1fr; }
    """

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self._text = Text()
        self._asked: tuple[int, int] | None = None
        self.layouts_asked = 0
        """Layouts this panel asked for (tests and the benchmark count them)."""

    def set_text(self, text: Text) -> None:
        """Show ``text``; lay the screen out again only when it needs a different number of rows."""
        self._text = text
        width = self.size.width
        if not self.is_mounted or width < 1:
            self.refresh(layout=True)  # not laid out yet: the first layout measures it
            return
        self.refresh()  # repaints, and drops the measures of the old text
        lines = text.plain.split("\n")
        if text.plain.endswith("\n") or any(cell_len(line) > width for line in lines):
            needed = self.get_content_height(self.size, self.app.size, width)  # it wraps: measure it
        else:
            needed = len(lines)  # no line wraps: one row a line (the common case, measured cheaply)
        # a layout when the height is not the one needed, unless it was asked for at this width already (a
        # panel clipped by its container would otherwise ask at every update)
        relayout = needed != self.size.height and self._asked != (width, needed)
        if relayout:
            self._asked = (width, needed)
            self.layouts_asked += 1
            self.refresh(layout=True)

    def render(self) -> Text:
        return self._text


class RobotPanel(AutoHeight):
    """Safety first (e-stop, safety state, watchdog, control), then gait mode and phase, rho3/rho4, CoG
    shift, top limb and orientation, notices and errors."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.status: LinkStatus | None = None
        self._key: object = None
        self.set_text(self.compose_text())

    def show(self, status: LinkStatus) -> None:
        """Redraw only if something shown changed (the state's seq and time change with every state)."""
        s = status.state
        key = (
            None
            if s is None
            else (s.gait, s.pose, s.safety, s.errors[-1:], s.assist and (s.assist.action, s.assist.reason)),
            online(status),
            None if status.state_age is None or online(status) else round(status.state_age),
            status.controls,
            status.console_id,
        )
        if key == self._key:
            return
        self._key = key
        self.status = status
        self.set_text(self.compose_text())

    def compose_text(self) -> Text:
        st = self.status
        text = safety_line(st)
        text.append("\n")
        if st is None or st.state is None:
            text.append("robot: no state received yet", style="dim")
            return text
        s = st.state
        dim = "" if online(st) else "dim"
        g, sf, pose = s.gait, s.safety, s.pose
        if not online(st):
            text.append(f"last known ({_ms(st.state_age)} ago)  ", style="bold yellow")
        text.append("gait ", style="dim")
        text.append(f"{g.mode:<13}", style=f"bold {dim}")
        text.append(f" phase {bar(g.phase, 1.0, 10)} {g.phase:.2f}", style=dim)
        text.append(f"  ρ3 {g.rho3:.3f} ρ4 {g.rho4:.3f} m", style=dim)
        text.append(f"  CoG shift {g.cog_shift:.2f} ({st.controls.cog_shift})", style=dim)
        if g.controllers or st.controls.closed_loop != "auto":  # closed loop (k): what runs, (what is asked)
            text.append(f"  loop {'+'.join(g.controllers) or 'open'} ({st.controls.closed_loop})", style=dim)
        text.append("\n")
        o = ORIENTATIONS[g.orientation]
        text.append("top limb ", style="dim")
        text.append(f"L{pose.top_limb}" if pose.top_limb is not None else "?", style=f"bold {dim}")
        text.append(f"  orientation {g.orientation} (top L{o.top_limb}, front L{o.front_limb})", style=dim)
        if pose.suggested_orientation is not None and pose.suggested_orientation != g.orientation:
            so = ORIENTATIONS[pose.suggested_orientation]
            text.append(f"  ⚠ toppled? robot suggests {so.index} (top L{so.top_limb}): press m", style="bold yellow")
        if st.controls.manoeuvre:
            text.append(f"  manoeuvre {st.controls.manoeuvre}", style="bold magenta")
        if s.assist is not None:  # the edge's speed and ledge guards (robot_edge/assist.py)
            a = s.assist
            style = "dim" if a.action in ("off", "none") else "bold yellow" if a.action != "stop" else "bold red"
            text.append(f"\nassist {a.action}" + (f": {a.reason}" if a.reason else ""), style=style)
        if sf.notice:
            text.append(f"\nnotice: {sf.notice}", style="yellow")
        if s.errors:
            text.append(f"\nerror: {s.errors[-1]}", style="red")
        return text


def connection_words(status: LinkStatus, probe: str | None = None) -> tuple[str, str]:
    """(words, style) for the Zenoh connection: the endpoint(s) and connecting / connected / refused.

    ``probe`` is what the last reachability probe of the connect endpoints found (console.endpoints),
    used only while no Zenoh peer is connected: "refused", "unreachable: ...", "timed out", "reachable".
    """
    where = ", ".join(status.endpoints) if status.endpoints else "no endpoint (scouting)"
    if status.session.startswith("failed"):
        return f"zenoh {where}: {status.session}", "bold red"
    if status.session != "open":
        return f"zenoh {where}: {status.session}…", "yellow"
    if status.peers > 0:
        return f"zenoh {where} connected", "green"
    if probe is not None and probe != "reachable":
        return f"zenoh {where}: {probe}, retrying", "bold red"
    return f"zenoh {where}: connecting…", "yellow"


class LinkPanel(AutoHeight):
    """Connected or not (liveliness), the endpoint and whether Zenoh reached it, state and map age, map
    rate, round trip, rejections, drops."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.status: LinkStatus | None = None
        self.drawn_rate = 0.0
        self.probe: str | None = None

    def show(self, status: LinkStatus, drawn_rate: float, probe: str | None = None) -> None:
        self.status, self.drawn_rate, self.probe = status, drawn_rate, probe
        self.set_text(self.compose_text())

    def compose_text(self) -> Text:
        st = self.status
        text = Text()
        if st is None:
            return text
        if online(st):
            text.append(" ONLINE ", style="bold black on green")
        elif st.robot_alive:
            text.append(" NO STATE ", style="bold black on yellow")
        else:
            text.append(" OFFLINE ", style="bold white on red")
            text.append(" robot gone, reconnecting…" if st.robot_seen else " waiting for the robot…", style="yellow")
            others = [r for r in st.robots_online if r != (st.state.robot_id if st.state else None)]
            if others and not st.robot_seen:
                text.append(f" (robots online: {', '.join(others[:4])})", style="bold yellow")
        words, style = connection_words(st, self.probe)
        text.append(f"  {words}", style=style)
        text.append(f"  state {_ms(st.state_age)} map {_ms(st.map_age)}")
        text.append(f"  maps {st.map_rate:.1f}/s drawn {self.drawn_rate:.1f}/s")
        text.append("\n")
        text.append(f"cmd round trip {_ms(st.round_trip)}  map latency {_ms(st.map_latency)}")
        text.append(f"  sent {st.intents_sent}")
        rejected = st.state.rejected if st.state is not None else {}
        total = sum(rejected.values())
        text.append("  rejected ", style="dim")
        if total:
            detail = ", ".join(f"{k} {v}" for k, v in sorted(rejected.items()) if v)
            text.append(f"{total} ({detail})", style="bold yellow")
        else:
            text.append("0")
        c = st.counters
        dropped = c.get("state_malformed", 0) + c.get("map_malformed", 0)
        text.append("  dropped ", style="dim")
        text.append(
            f"state {c.get('state_malformed', 0)} map {c.get('map_malformed', 0)}",
            style="bold yellow" if dropped else "",
        )
        if c.get("callback_errors", 0) or c.get("send_errors", 0):
            text.append(f"  errors cb {c.get('callback_errors', 0)} send {c.get('send_errors', 0)}", style="bold red")
        return text
