"""Device I/O behind small async interfaces, with real and simulated backends.

Interfaces (each an async context manager; public methods are template methods that
check arguments, log and enforce a deadline; backends implement ``_``-hooks):

- :mod:`drivers.fence`: :class:`~drivers.fence.FenceAxis` (enable, disable, home,
  move_to, position_deg, status, quick_stop, fault_reset);
- :mod:`drivers.curtain`: :class:`~drivers.curtain.Curtain` (read -> mask, seq, time);
- :mod:`drivers.belt`: :class:`~drivers.belt.BeltDrive` (start, stop, set_speed,
  status, fault_reset).

Backends by name through :mod:`drivers.registry` (imported lazily): fence ``canopen``
(:mod:`drivers.cia402.fence`, CiA 402 profile position over python-can) and ``sim``;
curtain ``serial`` (:mod:`drivers.curtain.serial_link`, protocol in
:mod:`drivers.curtain.protocol`) and ``sim``; belt ``canopen``
(:mod:`drivers.cia402.belt`, CiA 402 profile velocity) and ``sim``
(:mod:`drivers.simdev`). Both CANopen backends share the supervised link of
:mod:`drivers.cia402.link`.

Simulated devices speaking the real protocols: :mod:`drivers.cia402.emulator` (a
canopen LocalNode on a virtual CAN bus: the fence drive and the belt drive) and
:mod:`drivers.curtain.emulator` (firmware on a pty pair). They and the ``sim``
backends reach the simulated world only through :mod:`drivers.world`.

Simulated worlds: the kinematic station simulator (:mod:`drivers.sim`) and the MuJoCo
twin (:mod:`drivers.twin`) both implement :class:`drivers.world.World`; on it run the
one set of primitives (:mod:`drivers.primitives`: catch, tilt, stable push, release,
eject), the one plan executor (:mod:`drivers.executor`) and the one threaded stepper
(:mod:`drivers.stepper`).
Errors: :mod:`drivers.errors` (one tree).

``drivers`` may use ``planning`` only for the station simulator's mechanics.
"""
