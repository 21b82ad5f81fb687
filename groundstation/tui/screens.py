"""Modal screens of the console: the emergency-stop confirmation and the replay's seek prompt."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Static


class ConfirmStopScreen(ModalScreen[bool]):
    """Asks before an emergency stop and names every vehicle it will stop."""

    DEFAULT_CSS = """
    ConfirmStopScreen { align: center middle; }
    ConfirmStopScreen > Vertical {
        width: 64; max-width: 100%; height: auto; max-height: 100%;
        border: thick $error; background: $surface; padding: 0 1;
    }
    ConfirmStopScreen #estop-title { text-style: bold; color: $error; }
    ConfirmStopScreen Horizontal { height: auto; align: center middle; }
    ConfirmStopScreen Button { margin: 0 1; }
    """
    BINDINGS = [Binding("y", "confirm", "Stop them"), Binding("n,escape", "cancel", "Cancel")]

    def __init__(self, vehicles: list[str]) -> None:
        super().__init__()
        self.vehicles = vehicles

    def compose(self) -> ComposeResult:
        names = "\n".join(f"  - {v}" for v in self.vehicles) or "  (no vehicle connected)"
        with Vertical():
            yield Static("EMERGENCY STOP", id="estop-title")
            yield Static("Extruders off, and every vehicle lands where it is, now:\n" + names,
                         id="estop-vehicles")
            with Horizontal():
                yield Button("Stop all (y)", variant="error", id="estop-yes")
                yield Button("Cancel (n)", id="estop-no")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "estop-yes")

    def action_confirm(self) -> None:
        self.dismiss(True)

    def action_cancel(self) -> None:
        self.dismiss(False)


def parse_time(text: str) -> float:
    """Seconds from ``"95"``, ``"95.5"``, ``"1:35"`` or ``"1:35.5"``; raises ValueError."""
    text = text.strip()
    if ":" in text:
        minutes, seconds = text.split(":", 1)
        value = int(minutes) * 60 + float(seconds)
    else:
        value = float(text)
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(text)
    return value


class SeekScreen(ModalScreen[float | None]):
    """Prompts for a vehicle time to seek to (seconds or m:ss)."""

    DEFAULT_CSS = """
    SeekScreen { align: center middle; }
    SeekScreen > Vertical {
        width: 50; height: auto; border: thick $accent; background: $surface; padding: 0 1;
    }
    SeekScreen #seek-error { color: $error; }
    """
    BINDINGS = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, t_start: float, t_end: float) -> None:
        super().__init__()
        self.t_start, self.t_end = t_start, t_end

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Static(f"Seek to vehicle time ({self.t_start:.0f} to {self.t_end:.0f} s, "
                         "seconds or m:ss)")
            yield Input(placeholder="e.g. 95 or 1:35", id="seek-input")
            yield Static("", id="seek-error")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        try:
            value = parse_time(event.value)
        except ValueError:
            self.query_one("#seek-error", Static).update(f"not a time: {event.value!r}")
            return
        self.dismiss(value)

    def action_cancel(self) -> None:
        self.dismiss(None)
