"""The 12 commanded pressures as bars, grouped by physical limb and labelled with each limb's role.

After a topple and a remap (Sec. V-E) physical limb p plays another role: the label says which (role 1
is the body limb on top, role 2 the front limb, roles 3 and 4 the left and right thrusters that crawl),
so the operator sees which limb now does what. Pressures are in bar (Sec. III-A: 0-3 bar commanded),
ordered limb-major by physical limb as on the wire (common/protocol.py).
"""

from __future__ import annotations

from collections.abc import Sequence

from rich.text import Text
from textual.widgets import Static

from console.widgets.stick_view import bar

ROLE_NAMES = {1: "body/top", 2: "front", 3: "left", 4: "right"}
"""What each role does in the gaits of Sec. IV (Limb1 body, Limb2 front, Limb3 left, Limb4 right)."""


def role_of_limb(roles: Sequence[int]) -> list[int]:
    """Inverse of ``roles`` (physical limb playing role 1..4): the role of physical limb 1..4."""
    inverse = [0, 0, 0, 0]
    for role, limb in enumerate(roles, start=1):
        inverse[limb - 1] = role
    return inverse


class PressureBars(Static):
    """See the module docstring."""

    DEFAULT_CSS = """
    PressureBars { height: auto; width: 1fr; }
    """

    def __init__(self, *, p_max: float = 3.0, rest: float = 0.5, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.p_max = p_max
        self.rest = rest
        self.pressures: tuple[float, ...] | None = None
        self.roles: tuple[int, ...] = (1, 2, 3, 4)
        self.stale = True

    def show(self, pressures: Sequence[float] | None, roles: Sequence[int], *, stale: bool = False) -> None:
        """New pressures (bar, 12, physical-limb order) and roles; ``stale`` greys them (robot offline)."""
        new = (None if pressures is None else tuple(pressures), tuple(roles), stale)
        if new == (self.pressures, self.roles, self.stale):
            return
        self.pressures, self.roles, self.stale = new
        self.refresh()

    def render(self) -> Text:
        width = self.size.width or 50
        bar_width = max(3, (width - 14) // 3 - 6)
        roles = role_of_limb(self.roles)
        text = Text()
        for limb in range(1, 5):
            role = roles[limb - 1]
            moved = role != limb
            label = f"L{limb}{'→' if moved else ' '}{ROLE_NAMES.get(role, '?')}"
            text.append(f"{label:<13}", style="bold yellow" if moved else "bold")
            for pma in range(3):
                if self.pressures is None:
                    text.append(f" {'·' * bar_width} -.--", style="dim")
                    continue
                p = self.pressures[3 * (limb - 1) + pma]
                style = "dim" if self.stale else ("yellow" if p > 0.9 * self.p_max else "green")
                text.append(f" {bar(p, self.p_max, bar_width)} {p:4.2f}", style=style)
            if limb < 4:
                text.append("\n")
        return text
