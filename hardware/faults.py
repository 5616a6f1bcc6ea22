"""Bus and servo failures: which servo (ID and joint), what happened, and what to do, as one line each.

Every failure of the servo bus is a :class:`BusError`. One servo's is a :class:`ServoError` (its ID, its
joint, the problem and the remedy): a shutdown (:class:`ServoFaultError`, Hardware Error Status at address
70), no reply (:class:`NoReplyError`), replies that are corrupt every time (:class:`CorruptReplyError`), a
status packet with an error number (:class:`ErrorReplyError`), position reads that never agree
(:class:`ImplausibleReadError`), a joint that does not follow its goal (:class:`FollowingError`) and a joint
outside its limits when torque is to go on (:class:`OutOfLimitsError`). Several at once (one sync read can
hold a fault on one servo and silence on another) are one :class:`MultiServoError` that names every one. A serial
port that fails under the bus, whatever the serial layer raises, is a :class:`PortLostError`; torque-off that
did not reach every servo is a :class:`TorqueOffError` naming the unreachable ones.

An exception that already says what torque-off did (``torque_reported = True``, e.g. a stopped recording) is
passed on as it is by the bus's clean-up; any other gets that outcome added (:func:`with_torque_report`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from hardware import protocol as p

FAULT_ADVICE = {
    p.HW_OVERLOAD: "free the joint (a jam, a cable, a collision) and lower arm.max_acceleration or the load",
    p.HW_OVERHEATING: "let the servo cool down and pace the recording (record.min_frame_interval)",
    p.HW_INPUT_VOLTAGE: "check the 5 V supply and its cable (3.7-6 V at the servo)",
    p.HW_ELECTRICAL_SHOCK: "check the wiring and the supply for a short",
    p.HW_ENCODER: "check the servo (an encoder error that returns after a reboot means a broken servo)",
}
AGAIN = "then run the same command again (a recording resumes where it stopped)"
# what a status packet's error number means (Protocol 2.0) and what to do about it
ERROR_NUMBERS = {
    p.ERR_RESULT_FAIL: ("result fail (it could not process the instruction)",
                        "power-cycle the arm and check the 5 V supply"),
    p.ERR_INSTRUCTION: ("instruction error (an undefined instruction for it)",
                        "check that the servo speaks Protocol 2.0 (address 13 in Dynamixel Wizard) and that its "
                        "firmware is current"),
    p.ERR_CRC: ("CRC error (the instruction reached it corrupt)",
                "reseat the cables and connectors up to it, or lower arm.baudrate"),
    p.ERR_DATA_RANGE: ("data range error (a value outside what its control table holds)",
                       "check that the servo is the configured model (arm.model_number, XL330-M288 = 1200) and "
                       "power-cycle the arm"),
    p.ERR_DATA_LENGTH: ("data length error (fewer bytes than the address needs)",
                        "check that the servo is the configured model (arm.model_number) and power-cycle the arm"),
    p.ERR_DATA_LIMIT: ("data limit error (a value outside its limits, e.g. a goal outside its EEPROM Min/Max "
                       "Position Limit)", "compare its EEPROM limits (addresses 48/52, Dynamixel Wizard) with "
                       "arm.limits"),
    p.ERR_ACCESS: ("access error (a read-only address, or an EEPROM address with torque on)",
                   "power-cycle the arm (torque off) and check that the servo is the configured model "
                   "(arm.model_number)"),
}


class BusError(RuntimeError):
    """The bus answered, but wrongly (corrupt packets after every retry, or a servo reported an error)."""

    short = "bus error"  # a few words for a list of unreachable servos


class BusTimeoutError(BusError, TimeoutError):
    """No answer: the servo is unpowered, unplugged, or has another ID or baud rate."""

    short = "no reply"


def servo_name(dxl_id: int, joint: str) -> str:
    """``"ID 3 (elbow)"``."""
    return f"ID {dxl_id} ({joint})"


class ServoError(BusError):
    """One servo failed: ``dxl_id``, ``joint``, ``problem`` (what happened) and ``advice`` (what to do)."""

    def __init__(self, dxl_id: int, joint: str, problem: str, advice: str, sep: str = ": ") -> None:
        self.dxl_id, self.joint, self.problem, self.advice, self.sep = dxl_id, joint, problem, advice, sep
        super().__init__(f"servo {servo_name(dxl_id, joint)}{sep}{problem}. What to do: {advice}")


class ServoFaultError(ServoError):
    """A servo shut itself down (Hardware Error Status != 0): which one, why, and what to do."""

    short = "shut down"

    def __init__(self, dxl_id: int, joint: str, status: int) -> None:
        self.status = status
        advice = "; ".join(text for bit, text in FAULT_ADVICE.items() if status & bit) or "check the servo"
        super().__init__(
            dxl_id, joint,
            f"shut down: {p.describe_hardware_error(status)} (Hardware Error Status 0x{status:02x}, address 70); "
            "its torque is off",
            f"{advice}; then power-cycle the arm or reboot the servo (python -m hardware.reboot ids=[{dxl_id}]) "
            "and run the same command again (a recording resumes where it stopped)",
            sep=" ",
        )


class NoReplyError(ServoError, BusTimeoutError):
    """A servo did not answer after every retry: unpowered, unplugged, another ID or baud rate, or lost replies."""

    short = "no reply"

    def __init__(self, dxl_id: int, joint: str, what: str, attempts: int, baudrate: int) -> None:
        super().__init__(
            dxl_id, joint, f"no reply to {what} after {attempts} attempts",
            "check the 5 V supply and the daisy-chain cables from the U2D2 up to the servo, and that its ID is in "
            f"arm.ids and its baud rate is arm.baudrate = {baudrate} (Dynamixel Wizard); {AGAIN}",
        )


class CorruptReplyError(ServoError):
    """Every reply of a servo was corrupt (bad CRC, or cut short): noise or a loose contact on the bus."""

    short = "corrupt replies"

    def __init__(self, dxl_id: int, joint: str, what: str, attempts: int) -> None:
        super().__init__(
            dxl_id, joint, f"every reply to {what} was corrupt (bad CRC or cut short) in {attempts} attempts",
            "reseat the cables and connectors up to it (and the U2D2's), keep them away from the motor supply, "
            f"or lower arm.baudrate; {AGAIN}",
        )


class ErrorReplyError(ServoError):
    """A servo answered with an error number (Protocol 2.0 status error) every time."""

    def __init__(self, dxl_id: int, joint: str, what: str, error: int) -> None:
        self.error = error
        number = error & ~p.ERRBIT_ALERT
        meaning, advice = ERROR_NUMBERS.get(number, (f"error number {number}", "power-cycle the arm"))
        self.short = meaning.split(" (")[0]
        super().__init__(dxl_id, joint, f"refused {what}: {meaning} (status error {number})", f"{advice}; {AGAIN}",
                         sep=" ")


class ImplausibleReadError(ServoError):
    """A servo's position reads disagree with each other (and with its goal) however often they are read."""

    short = "implausible reads"

    def __init__(self, dxl_id: int, joint: str, values: Sequence[float], goal: float | None, tolerance: float) -> None:
        self.values = list(values)
        reads = ", ".join(f"{v:.4f}" for v in values)
        against = f"; its goal is {goal:.4f} rad" if goal is not None else ""
        super().__init__(
            dxl_id, joint,
            f"implausible Present Position reads (address 132): {reads} rad in {len(values)} reads, no two "
            f"consecutive within {tolerance:g} rad{against}",
            "an encoder or bus fault: reseat its cable, power-cycle the arm; a servo that keeps doing this has a "
            f"failing encoder (replace it); {AGAIN}",
        )


class FollowingError(ServoError):
    """A joint is farther from its goal than ``arm.following_error`` and does not catch up (no hardware error)."""

    short = "does not follow"

    def __init__(self, dxl_id: int, joint: str, position: float, goal: float, limit: float) -> None:
        self.position, self.goal = position, goal
        super().__init__(
            dxl_id, joint,
            f"does not follow its goal: it stays at {position:.4f} rad, {abs(goal - position):.4f} rad from the "
            f"goal {goal:.4f} rad (arm.following_error = {limit:g} rad), without a hardware error; no further goal "
            "was sent",
            "free the joint (a jam, a cable, a collision), check the 5 V supply, or lower arm.max_velocity / "
            f"arm.max_acceleration; {AGAIN}",
            sep=" ",
        )


class OutOfLimitsError(ServoError):
    """A joint is outside its configured limits (or the servo's EEPROM limits) when torque is to go on."""

    short = "outside its limits"

    def __init__(self, dxl_id: int, joint: str, j: int, position: float, limits: tuple[float, float]) -> None:
        super().__init__(
            dxl_id, joint,
            f"is at {position:.4f} rad, outside arm.limits[{j}] = [{limits[0]:.4f}, {limits[1]:.4f}]; torque stays "
            "off and no goal was sent",
            "move the joint by hand inside its limits (torque is off) or widen arm.limits (within the servo's "
            f"EEPROM Min/Max Position Limit); {AGAIN}",
            sep=" ",
        )


class MultiServoError(BusError):
    """Several servos failed in one transaction or check; ``errors`` holds every one, in ``arm.ids`` order.

    Its message names each; servos with the same problem and remedy (every servo silent) share one sentence.
    """

    short = "several faults"

    def __init__(self, errors: Sequence[ServoError]) -> None:
        self.errors = list(errors)
        groups: dict[tuple[str, str, str], list[ServoError]] = {}
        for e in self.errors:
            groups.setdefault((e.sep, e.problem, e.advice), []).append(e)
        parts = []
        for (sep, problem, advice), same in groups.items():
            who = ", ".join(servo_name(e.dxl_id, e.joint) for e in same)
            parts.append(f"servo{'s' if len(same) > 1 else ''} {who}{sep}{problem}. What to do: {advice}")
        super().__init__(f"{len(self.errors)} servos failed: " + " | ".join(parts))


def one_or_all(errors: Sequence[ServoError]) -> BusError:
    """The error to raise for ``errors`` (at least one): itself if alone, else a :class:`MultiServoError`."""
    return errors[0] if len(errors) == 1 else MultiServoError(errors)


class PortLostError(BusError):
    """The serial port failed under the bus (unplugged U2D2, lost power): any exception of the serial layer."""

    short = "the serial port is gone"

    def __init__(self, port: str, what: str, cause: BaseException) -> None:
        kind = f"{type(cause).__module__}.{type(cause).__name__}".removeprefix("builtins.")
        super().__init__(
            f"serial port {port} failed during {what} ({kind}: {cause}). What to do: plug the U2D2 back in and check "
            f"that {port} exists, close any other program that uses it (Dynamixel Wizard); {AGAIN}"
        )


class TorqueOffError(BusError):
    """Torque-off was tried on every servo and did not reach some: ``unreachable`` {ID: why}; ``names`` {ID:
    joint} of every servo. ``before``: the failure that came first, said ahead of it."""

    def __init__(self, unreachable: Mapping[int, str], names: Mapping[int, str], before: str | None = None) -> None:
        self.unreachable, self.names = dict(unreachable), dict(names)
        by_reason: dict[str, list[str]] = {}
        for i, why in self.unreachable.items():
            by_reason.setdefault(why, []).append(servo_name(i, names[i]))
        failed = "; ".join(f"{', '.join(who)} ({why})" for why, who in by_reason.items())
        done = [servo_name(i, names[i]) for i in names if i not in self.unreachable]
        which = f"{failed}; it is off on {', '.join(done)}" if done else f"every servo: {failed}"
        self.torque_reported = True  # it is the report
        super().__init__(
            ("" if before is None else f"{before}; ") + f"torque off failed on {which}: a servo not reached may "
            "still hold its goal with torque on: power the arm down now (support the arm first)"
        )


def describe(err: BaseException) -> str:
    """``err`` as one line: its message, or what it is when it has none (Ctrl-C)."""
    if isinstance(err, KeyboardInterrupt):
        return "interrupted (Ctrl-C)"
    text = " ".join(str(err).split())
    return text or type(err).__name__


def with_torque_report(err: BaseException, off: TorqueOffError | None) -> BaseException:
    """``err`` once torque-off was tried: itself when every servo is off or ``err`` already reports it, else a
    :class:`TorqueOffError` whose message is ``err``'s followed by the unreachable servos (``err`` its cause)."""
    if off is None or getattr(err, "torque_reported", False):
        return err
    combined = TorqueOffError(off.unreachable, off.names, before=describe(err))
    combined.__cause__ = err
    return combined
