"""CiA 402 drives over CANopen (python-can + canopen).

* :mod:`~drivers.cia402.drive` -- the power state machine as a table and a pure step,
  with the controlword / statusword bits and the modes of operation;
* :mod:`~drivers.cia402.od` -- the object dictionary as a table in code;
* :mod:`~drivers.cia402.link` -- the supervised CANopen link both backends share;
* :mod:`~drivers.cia402.fence` -- the fence axis backend (profile position);
* :mod:`~drivers.cia402.belt` -- the belt drive backend (profile velocity);
* :mod:`~drivers.cia402.emulator` -- simulated drives on a virtual bus.
"""
