"""Mission events for the ground station: the daemon's log, teed into short STATUSTEXT lines.

QGroundControl shows STATUSTEXT in its message list and speaks warnings, so a pilot beside the
field hears "rtdpd: aborted ..." without a terminal. Only milestones go out (a 57600-baud radio
has no room for the flight log): :func:`mission_text` picks them from the events the daemon
already logs, so no call site sends texts of its own, and the severity follows the event's
level (error → MAV_SEVERITY_ERROR, warning → WARNING, info → INFO).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rtdpd.logtypes import Log

#: A STATUSTEXT carries 50 bytes; ours are ASCII (QGroundControl and radios vary with UTF-8).
MAX_TEXT = 50


def _short(text: str) -> str:
    text = "rtdpd: " + " ".join(str(text).split())
    text = text.encode("ascii", "replace").decode("ascii")
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 3] + "..."


def _num(value: Any) -> str:
    try:
        return f"{float(value):g}"
    except (TypeError, ValueError):
        return "?"


def _goal(goal: Any) -> str:
    try:
        north, east = goal
    except (TypeError, ValueError):
        return "?"
    return f"{_num(north)} N {_num(east)} E"


def mission_text(event: str, fields: dict[str, Any]) -> str | None:
    """The STATUSTEXT for a logged event, or None for events the ground station need not hear."""
    if event == "mission.state":
        new, old, reason = fields.get("new"), fields.get("old"), str(fields.get("reason", ""))
        if old in ("idle", "aborted", "handed over") and new in ("takeoff", "starting offboard"):
            return _short(reason.replace("mission accepted: ", "mission ").replace("λ", "lambda"))
        if new == "transport" and reason.startswith("return leg"):  # from hover at B or the release
            short = reason.replace("λ", "lambda").replace("without the payload", "no payload")
            return _short(short.replace("with the payload", "with payload"))
        if new == "transport" and old in ("starting offboard", "hover at B"):
            return _short("transport" if old == "starting offboard" else f"transport: {reason}")
        where = "A" if reason.endswith(" of A") else "B"  # the return leg's hover is at A
        texts = {
            "hover at B": f"arrived at {where} ({reason})",
            "handing back": f"handing back: {reason}",
            "aborted": f"aborted: {reason}",
            "handed over": f"handed over: {reason}",
        }
        if new == "idle" and old == "handing back":
            return _short("mission complete")
        return _short(texts[new]) if new in texts else None
    if event == "mission.takeoff":
        return _short(f"take-off to {_num(fields.get('altitude_m'))} m")
    if event == "mission.goal":
        return _short(f"goal {_goal(fields.get('goal_ne_m'))}")
    if event == "mission.lambda":
        return _short(f"lambda {_num(fields.get('lambda'))}")
    if event == "wind.learned":
        return _short(f"wind {_num(fields.get('headwind_mps'))} m/s head ({fields.get('source', '?')})")
    if event == "wind.autopilot":
        ap, tilt = _num(fields.get("autopilot_mps")), _num(fields.get("tilt_mps"))
        return _short(f"PX4 wind {ap} m/s {'used' if fields.get('used') else 'refused'}, tilt says {tilt}")
    if event == "gripper.released":
        return _short("payload released")
    if event == "payload.released":  # the operator's release during a mission (in flight: --force)
        if not str(fields.get("where", "")).startswith("mid-transport"):
            return _short("payload released")
        return _short(f"payload released in flight, {_num(fields.get('remaining_m'))} m to go")
    if event == "mission.failed":
        return _short(f"mission failed: {fields.get('error', '')}")
    if event == "watchdog.fired":
        return _short(f"watchdog hold: {fields.get('reason', '')}")
    if event == "energy.mismatch":  # a leg's measured energy far off the model's
        kj = [_num(round(float(fields[k]) / 1000.0, 1)) for k in ("energy_measured_j", "energy_predicted_j")]
        return _short(f"{fields.get('leg', '')} energy {kj[0]} kJ, model {kj[1]} kJ")
    if event == "link.regained" and fields.get("down_s") is not None:  # not the first connection
        return _short(f"link regained after {_num(fields.get('down_s'))} s")
    return None


def tee(log: Log, send: Callable[[str, str], None]) -> Log:
    """``log`` as before, and each mission milestone also to ``send(text, level)``, which must
    not block (the daemon's is :meth:`MavsdkLink.status_text`). A failure to send never reaches
    the caller: the log line is what counts."""

    def both(event: str, level: str = "info", **fields: Any) -> None:
        log(event, level=level, **fields)
        try:
            text = mission_text(event, fields)
            if text is not None:
                send(text, level)
        except Exception:  # the ground station's copy is a courtesy
            pass

    return both
