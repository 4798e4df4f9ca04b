"""The driver layer's error tree.

::

    DriverError
     ├── DriverTimeout (TimeoutError)     a call missed its deadline; ``operation`` names it
     ├── OutOfLimits (ValueError)         an argument outside the device's configured limits
     ├── DeviceNotReady                   the device is not open / not enabled / not homed
     ├── IllegalState                     the device is in a state that forbids the call
     ├── TargetMissed                     a move ended away from its target
     ├── StopSignalMissed                 a stop sensor did not see the part by its deadline;
     │                                    ``side`` and ``timeout_s`` say which and when
     ├── BusError                         CAN bus trouble: error frames, bus-off, send failed
     ├── HeartbeatLost                    the drive's heartbeat stopped arriving
     ├── DriveFault                       the drive reports a fault (CiA 402 FAULT / EMCY);
     │    │                               ``code`` is the EMCY error code (0 if unknown)
     │    ├── OverCurrentFault            EMCY 0x2xxx  current
     │    ├── VoltageFault                EMCY 0x3xxx  voltage
     │    ├── OverTemperatureFault        EMCY 0x4xxx  temperature
     │    ├── DeviceHardwareFault         EMCY 0x5xxx  device hardware
     │    ├── DeviceSoftwareFault         EMCY 0x6xxx  device software
     │    ├── FollowingErrorFault         EMCY 0x8611  following error (position control)
     │    ├── MonitoringFault             EMCY 0x8xxx  other monitoring (communication...)
     │    └── ExternalFault               EMCY 0x9xxx  external error (e.g. emergency stop)
     └── CurtainError                     the LED light curtain
          ├── FrameError                  corrupted frames (CRC) or garbage on the line
          ├── PortLost                    the serial port vanished; reconnecting
          │    └── ForeignDevice          the port came back as another device; refused
          └── ImplausibleMask             a gap inside the blocked beams; ``reading`` has it

Every message names the device (its configured name) and what was expected.
Foreign exceptions (python-can, canopen, pyserial, OS errors) are translated at the
boundary of the backend that uses them, with ``raise ... from exc`` so the cause is
kept. ``ValueError`` (and :class:`OutOfLimits`) is for bad arguments.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BusError",
    "CurtainError",
    "DeviceHardwareFault",
    "DeviceNotReady",
    "DeviceSoftwareFault",
    "DriveFault",
    "DriverError",
    "DriverTimeout",
    "ExternalFault",
    "FollowingErrorFault",
    "ForeignDevice",
    "FrameError",
    "HeartbeatLost",
    "IllegalState",
    "ImplausibleMask",
    "MonitoringFault",
    "OutOfLimits",
    "OverCurrentFault",
    "OverTemperatureFault",
    "PortLost",
    "StopSignalMissed",
    "TargetMissed",
    "VoltageFault",
    "drive_fault_from_emcy",
]


class DriverError(Exception):
    """Base of every error raised by ``drivers``."""


class DriverTimeout(DriverError, TimeoutError):
    """A device call did not complete before its deadline.

    Parameters
    ----------
    operation : str
        What was being done, e.g. ``"fence 'fence0' move_to(30.0 deg)"``.
    timeout_s : float
        The deadline that was missed, seconds.
    """

    def __init__(self, operation: str, timeout_s: float, detail: str = "") -> None:
        message = f"{operation} did not complete within {timeout_s:.3f} s"
        if detail:
            message += f": {detail}"
        super().__init__(message)
        self.operation = operation
        self.timeout_s = timeout_s


class OutOfLimits(DriverError, ValueError):
    """An argument (angle, speed...) outside the device's configured limits."""


class DeviceNotReady(DriverError):
    """The device cannot do this yet: not open, not enabled, not homed."""


class IllegalState(DriverError):
    """The device is in a state that forbids the call (e.g. quick stop active)."""


class TargetMissed(DriverError):
    """The drive said the move was done but the axis is not at the target."""


class StopSignalMissed(DriverError):
    """The photo-eye at a fence stop did not see the part before the deadline.

    Not a :class:`DriverTimeout`: the device answered, the part did not arrive (or the
    eye is dead). The worst-case slide is the deadline; missing it is a fault, never a
    longer wait.

    Parameters
    ----------
    device : str
        Label of the fence, e.g. ``"fence 'station1/fence'"``.
    side : {"left", "right"}
        The stop whose eye was waited for.
    timeout_s : float
        The deadline that was missed, wall seconds.
    """

    def __init__(self, device: str, side: str, timeout_s: float) -> None:
        super().__init__(f"{device}: the {side} stop sensor did not see the part within "
                         f"{timeout_s:.3f} s")
        self.side = side
        self.timeout_s = timeout_s


class BusError(DriverError):
    """The CAN bus failed: error frames, bus-off, or a frame could not be sent."""


class HeartbeatLost(DriverError):
    """No heartbeat from the drive within the consumer time."""


class DriveFault(DriverError):
    """The drive is in FAULT or sent an emergency (EMCY) message.

    Parameters
    ----------
    message : str
        What happened, naming the device.
    code : int
        CiA 301 EMCY error code (``0`` if the fault came without an EMCY).
    register : int
        CiA 301 error register (object 0x1001) sent with the EMCY.
    """

    def __init__(self, message: str, code: int = 0, register: int = 0) -> None:
        super().__init__(message)
        self.code = code
        self.register = register


class OverCurrentFault(DriveFault):
    """EMCY 0x2xxx: current (short circuit, over-current, I2t)."""


class VoltageFault(DriveFault):
    """EMCY 0x3xxx: mains or DC-link voltage."""


class OverTemperatureFault(DriveFault):
    """EMCY 0x4xxx: ambient or device temperature."""


class DeviceHardwareFault(DriveFault):
    """EMCY 0x5xxx: device hardware."""


class DeviceSoftwareFault(DriveFault):
    """EMCY 0x6xxx: device software."""


class FollowingErrorFault(DriveFault):
    """EMCY 0x8611: the position following error exceeded its window."""


class MonitoringFault(DriveFault):
    """EMCY 0x8xxx other than 0x8611: monitoring (communication, protocol...)."""


class ExternalFault(DriveFault):
    """EMCY 0x9xxx: external error, e.g. an emergency-stop chain opened."""


def drive_fault_from_emcy(device: str, code: int, register: int = 0) -> DriveFault:
    """The typed :class:`DriveFault` for a CiA 301 EMCY error code.

    Parameters
    ----------
    device : str
        Label of the device for the message, e.g. ``"fence 'station1/fence'"``.
    code : int
        EMCY error code, 0..0xFFFF.
    register : int
        Error register byte sent with the EMCY.
    """
    group = code & 0xF000
    cls: type[DriveFault]
    if code == 0x8611:
        cls = FollowingErrorFault
    else:
        cls = {
            0x2000: OverCurrentFault,
            0x3000: VoltageFault,
            0x4000: OverTemperatureFault,
            0x5000: DeviceHardwareFault,
            0x6000: DeviceSoftwareFault,
            0x8000: MonitoringFault,
            0x9000: ExternalFault,
        }.get(group, DriveFault)
    return cls(
        f"{device}: drive fault, EMCY 0x{code:04X} ({cls.__name__}), "
        f"error register 0x{register:02X}",
        code=code,
        register=register,
    )


class CurtainError(DriverError):
    """Base of the LED light curtain's errors."""


class FrameError(CurtainError):
    """Corrupted frames (CRC mismatch, bad length) or garbage bytes on the line."""


class PortLost(CurtainError):
    """The serial port vanished (unplugged, EIO); the backend keeps reconnecting."""


class ForeignDevice(PortLost):
    """After a reconnect the port is not this curtain (wrong device node, no valid
    frames, another beam count); the backend refuses it and keeps reconnecting."""


class ImplausibleMask(CurtainError):
    """The blocked beams have a gap: a convex part cannot cast that shadow.

    Parameters
    ----------
    message : str
        What is wrong, naming the device and the mask.
    reading : object
        The :class:`drivers.curtain.CurtainReading` that failed the check.
    """

    def __init__(self, message: str, reading: Any) -> None:
        super().__init__(message)
        self.reading = reading
