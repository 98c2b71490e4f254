"""Loads an EDS written by this crate with the Python `canopen` package (PyPI), the peer
tool canopen.md names, and checks what it understood; exits 1 on any mismatch. Run by
eds-pycanopen.sh next to it (venv, pip install, EDS from the `drive_eds` example):

    crates/canopen/tests/eds-pycanopen.sh
"""

import sys

import canopen
from canopen.objectdictionary import datatypes


def main(path: str) -> int:
    node_id = 5
    od = canopen.import_od(path, node_id)
    failures = []

    def check(what, got, want):
        if got != want:
            failures.append(f"{what}: got {got!r}, want {want!r}")

    check("0x1000 default", od[0x1000].default, 0x00020192)
    check("0x1000 access", od[0x1000].access_type, "ro")
    check("0x1008 default", od[0x1008].default, "Marcha joint drive")
    check("0x1018 subs", sorted(od[0x1018].subindices), [0, 1, 2, 3, 4])
    check("0x1018:2 default", od[0x1018][2].default, 0x0402)
    check("0x1017 default", od[0x1017].default, 100)
    check("0x1014 $NODEID", od[0x1014].default, 0x80 + node_id)
    check("0x1800:1 $NODEID", od[0x1800][1].default, 0xC0000180 + node_id)
    check("0x1400:1 $NODEID", od[0x1400][1].default, 0x80000200 + node_id)
    check("0x1600:0 limits", (od[0x1600][0].min, od[0x1600][0].max), (0, 8))
    check("0x6041 access", od[0x6041].access_type, "ro")
    check("0x6041 mappable", od[0x6041].pdo_mappable, True)
    check("0x6040 type", od[0x6040].data_type, datatypes.UNSIGNED16)
    check("0x607A type", od[0x607A].data_type, datatypes.INTEGER32)
    check("0x6060 type", od[0x6060].data_type, datatypes.INTEGER8)
    check("0x60C2:2 default", od[0x60C2][2].default, -3)
    check("0x607D kind", type(od[0x607D]).__name__, "ODArray")
    check("0x6502 default", od[0x6502].default, (1 << 7) | (1 << 8) | (1 << 9))
    check("0x6502 access", od[0x6502].access_type, "const")
    count = sum(1 for _ in od)
    if count < 40:
        failures.append(f"only {count} objects loaded")
    for f in failures:
        print("FAIL", f)
    print(f"python canopen {canopen.__version__}: {count} objects, {len(failures)} failures")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
