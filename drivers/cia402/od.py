"""The object dictionary of the emulated CiA 402 drives (fence and belt), built in code.

Both sides use it: :mod:`drivers.cia402.emulator` serves it from a
:class:`canopen.LocalNode`, and :mod:`drivers.cia402.fence` reads and writes it on a
:class:`canopen.RemoteNode` (a real drive's vendor EDS can be given instead through
``CanopenFenceConfig.eds_path``; the objects below are the ones the backend needs).

Built in code rather than shipped as an EDS file so the package needs no data files
and the dictionary is typed and reviewed like any other code;
:func:`canopen.export_od` writes it out as EDS for tools that want one.

=======  ===  ==========================================  ======  ======
index    sub  name                                        type    access
=======  ===  ==========================================  ======  ======
0x1000        Device type (0x00020192: CiA 402 servo)     U32     ro
0x1001        Error register                              U8      ro
0x1017        Producer heartbeat time, ms                 U16     rw
0x1018   1-4  Identity (vendor, product, revision, serial) U32    ro
0x1400+  1,2  RPDO1-2 communication (COB-ID, type)        U32/U8  rw
0x1600+  0-8  RPDO1-2 mapping                             U8/U32  rw
0x1800+  1-5  TPDO1-2 communication (COB-ID, type, inh.)  mixed   rw
0x1A00+  0-8  TPDO1-2 mapping                             U8/U32  rw
0x603F        Error code                                  U16     ro
0x6040        Controlword                                 U16     rw
0x6041        Statusword                                  U16     ro
0x6060        Modes of operation                          I8      rw
0x6061        Modes of operation display                  I8      ro
0x6064        Position actual value, counts               I32     ro
0x606C        Velocity actual value, counts/s             I32     ro
0x607A        Target position, counts                     I32     rw
0x607C        Home offset, counts                         I32     rw
0x6081        Profile velocity, counts/s                  U32     rw
0x6083        Profile acceleration, counts/s^2            U32     rw
0x60FD        Digital inputs (16-31: the stop photo-eyes)  U32     ro
0x60FF        Target velocity (profile velocity), cnt/s   I32     rw
0x6098        Homing method                               I8      rw
0x6099   1,2  Homing speeds (switch, zero), counts/s      U32     rw
0x6502        Supported drive modes (pp, pv, homing)      U32     ro
=======  ===  ==========================================  ======  ======
"""

from __future__ import annotations

from canopen import objectdictionary as od

__all__ = ["DEVICE_TYPE_402_SERVO", "SUPPORTED_MODES", "fence_drive_od"]

DEVICE_TYPE_402_SERVO = 0x00020192
#: 0x6502 bits: profile position (bit 0), profile velocity (bit 2) and homing (bit 5).
SUPPORTED_MODES = 0x25


def _var(
    name: str,
    index: int,
    subindex: int,
    data_type: int,
    access: str = "rw",
    default: int | None = 0,
    *,
    pdo: bool = False,
) -> od.ODVariable:
    var = od.ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    var.pdo_mappable = pdo
    return var


def _record(name: str, index: int, members: list[od.ODVariable]) -> od.ODRecord:
    record = od.ODRecord(name, index)
    for member in members:
        record.add_member(member)
    return record


def fence_drive_od(node_id: int) -> od.ObjectDictionary:
    """The fence drive's object dictionary for a node.

    Parameters
    ----------
    node_id : int
        CANopen node id, 1..127 (the PDO COB-IDs of the predefined connection set
        depend on it).
    """
    if not 1 <= node_id <= 127:
        raise ValueError(f"node_id: expected 1..127, got {node_id}")
    # canopen 2.4 leaves ObjectDictionary.__init__ unannotated.
    d = od.ObjectDictionary()  # type: ignore[no-untyped-call]
    d.node_id = node_id
    d.add_object(_var("Device type", 0x1000, 0, od.UNSIGNED32, "ro", DEVICE_TYPE_402_SERVO))
    d.add_object(_var("Error register", 0x1001, 0, od.UNSIGNED8, "ro", 0, pdo=True))
    d.add_object(_var("Producer heartbeat time", 0x1017, 0, od.UNSIGNED16, "rw", 0))
    d.add_object(_record("Identity object", 0x1018, [
        _var("Number of entries", 0x1018, 0, od.UNSIGNED8, "ro", 4),
        _var("Vendor-ID", 0x1018, 1, od.UNSIGNED32, "ro", 0),
        _var("Product code", 0x1018, 2, od.UNSIGNED32, "ro", 0xCE11D),
        _var("Revision number", 0x1018, 3, od.UNSIGNED32, "ro", 1),
        _var("Serial number", 0x1018, 4, od.UNSIGNED32, "ro", 1),
    ]))
    for n in range(2):
        d.add_object(_record(f"RPDO{n + 1} communication parameter", 0x1400 + n, [
            _var("Highest sub-index supported", 0x1400 + n, 0, od.UNSIGNED8, "ro", 2),
            _var("COB-ID used by RPDO", 0x1400 + n, 1, od.UNSIGNED32, "rw",
                 0x200 + 0x100 * n + node_id),
            _var("Transmission type", 0x1400 + n, 2, od.UNSIGNED8, "rw", 255),
        ]))
        d.add_object(_record(f"RPDO{n + 1} mapping parameter", 0x1600 + n, [
            _var("Number of mapped objects", 0x1600 + n, 0, od.UNSIGNED8, "rw", 0),
            *(_var(f"Mapped object {k}", 0x1600 + n, k, od.UNSIGNED32, "rw", 0)
              for k in range(1, 9)),
        ]))
        d.add_object(_record(f"TPDO{n + 1} communication parameter", 0x1800 + n, [
            _var("Highest sub-index supported", 0x1800 + n, 0, od.UNSIGNED8, "ro", 5),
            _var("COB-ID used by TPDO", 0x1800 + n, 1, od.UNSIGNED32, "rw",
                 0x180 + 0x100 * n + node_id),
            _var("Transmission type", 0x1800 + n, 2, od.UNSIGNED8, "rw", 255),
            _var("Inhibit time", 0x1800 + n, 3, od.UNSIGNED16, "rw", 0),
            _var("Event timer", 0x1800 + n, 5, od.UNSIGNED16, "rw", 0),
        ]))
        d.add_object(_record(f"TPDO{n + 1} mapping parameter", 0x1A00 + n, [
            _var("Number of mapped objects", 0x1A00 + n, 0, od.UNSIGNED8, "rw", 0),
            *(_var(f"Mapped object {k}", 0x1A00 + n, k, od.UNSIGNED32, "rw", 0)
              for k in range(1, 9)),
        ]))
    d.add_object(_var("Error code", 0x603F, 0, od.UNSIGNED16, "ro", 0, pdo=True))
    d.add_object(_var("Controlword", 0x6040, 0, od.UNSIGNED16, "rw", 0, pdo=True))
    d.add_object(_var("Statusword", 0x6041, 0, od.UNSIGNED16, "ro", 0, pdo=True))
    d.add_object(_var("Modes of operation", 0x6060, 0, od.INTEGER8, "rw", 0, pdo=True))
    d.add_object(_var("Modes of operation display", 0x6061, 0, od.INTEGER8, "ro", 0, pdo=True))
    d.add_object(_var("Position actual value", 0x6064, 0, od.INTEGER32, "ro", 0, pdo=True))
    d.add_object(_var("Velocity actual value", 0x606C, 0, od.INTEGER32, "ro", 0, pdo=True))
    d.add_object(_var("Target position", 0x607A, 0, od.INTEGER32, "rw", 0, pdo=True))
    d.add_object(_var("Home offset", 0x607C, 0, od.INTEGER32, "rw", 0))
    d.add_object(_var("Digital inputs", 0x60FD, 0, od.UNSIGNED32, "ro", 0, pdo=True))
    d.add_object(_var("Target velocity", 0x60FF, 0, od.INTEGER32, "rw", 0, pdo=True))
    d.add_object(_var("Profile velocity", 0x6081, 0, od.UNSIGNED32, "rw", 0, pdo=True))
    d.add_object(_var("Profile acceleration", 0x6083, 0, od.UNSIGNED32, "rw", 0))
    d.add_object(_var("Homing method", 0x6098, 0, od.INTEGER8, "rw", 35))
    d.add_object(_record("Homing speeds", 0x6099, [
        _var("Highest sub-index supported", 0x6099, 0, od.UNSIGNED8, "ro", 2),
        _var("Speed during search for switch", 0x6099, 1, od.UNSIGNED32, "rw", 0),
        _var("Speed during search for zero", 0x6099, 2, od.UNSIGNED32, "rw", 0),
    ]))
    d.add_object(_var("Supported drive modes", 0x6502, 0, od.UNSIGNED32, "ro", SUPPORTED_MODES))
    return d
