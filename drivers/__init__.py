"""Device I/O behind small async interfaces, with real and simulated backends.

Interfaces (each an async context manager on the template of :mod:`drivers.device`:
open with a deadline, idempotent close, and one bounded call behind every public
method that checks the device is open, enforces the deadline and raises
:class:`~drivers.errors.DriverTimeout`; the interfaces check arguments and log,
backends implement ``_``-hooks):

- :mod:`drivers.fence`: :class:`~drivers.fence.FenceAxis` (enable, disable, home,
  move_to, position_deg, status, quick_stop, fault_reset; with stop sensors
  stop_sense, wait_stop);
- :mod:`drivers.curtain`: :class:`~drivers.curtain.LightCurtain` (read -> mask, seq,
  time; the device, not the sensor model ``planning.orienting.sensor.Curtain``);
- :mod:`drivers.belt`: :class:`~drivers.belt.BeltDrive` (start, stop, set_speed,
  status, fault_reset).

Backends by name through :mod:`drivers.registry` (imported lazily): fence ``canopen``
(:mod:`drivers.cia402.fence`, CiA 402 profile position over python-can) and ``sim``;
curtain ``serial`` (:mod:`drivers.curtain.serial_link`, protocol in
:mod:`drivers.curtain.protocol`) and ``sim``; belt ``canopen``
(:mod:`drivers.cia402.belt`, CiA 402 profile velocity) and ``sim``
(:mod:`drivers.simdev`). Both CANopen backends share the supervised link of
:mod:`drivers.cia402.link`; the CiA 402 power state machine is one table,
:mod:`drivers.cia402.drive`.

Simulated devices speaking the real protocols, on the thread template of
:mod:`drivers.emulator`: :mod:`drivers.cia402.emulator` (a canopen LocalNode on a
virtual CAN bus: the fence drive and the belt drive, stepping the table of
:mod:`drivers.cia402.drive`) and :mod:`drivers.curtain.emulator` (firmware on a pty
pair). They and the ``sim`` backends reach the simulated world only through
:mod:`drivers.world` (the stop photo-eyes through :class:`drivers.eyes.StopEyes`, the
fence drive's digital inputs).

Simulated worlds: the kinematic station simulator (:mod:`drivers.sim`) and the MuJoCo
twin (:mod:`drivers.twin`) both implement :class:`drivers.world.World`; on it run the
one set of primitives (:mod:`drivers.primitives`: catch, tilt, stable push, release,
eject), the one plan executor (:mod:`drivers.executor`) and the one threaded stepper
(:mod:`drivers.stepper`).
Errors: :mod:`drivers.errors` (one tree).

``drivers`` may use ``planning`` only for the station simulator's mechanics.
"""
