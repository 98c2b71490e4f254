"""python-can's cyclic sends on a SocketCAN interface: what python-canopen's SYNC producer,
heartbeat and `PdoMap.start` use. On SocketCAN they go through the kernel's broadcast
manager (can-bcm), which the QEMU guest must load (tests/vcan/run.sh's module list): without it
`send_periodic` fails with "Protocol not supported".

    python pycan_cyclic.py --iface vcan0

Sends 0x456 every 10 ms for 0.3 s from one bus and counts what another bus receives; exits
1 unless at least 10 frames arrived with the data sent.
"""

import argparse
import sys
import time

import can


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iface", required=True)
    args = p.parse_args()
    rx = can.Bus(interface="socketcan", channel=args.iface)
    tx = can.Bus(interface="socketcan", channel=args.iface)
    msg = can.Message(arbitration_id=0x456, data=b"\xab\xcd", is_extended_id=False)
    try:
        task = tx.send_periodic(msg, 0.010)
    except OSError as e:
        print(f"FAIL python-can send_periodic on {args.iface}: {e}", flush=True)
        return 1
    got = []
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        m = rx.recv(0.05)
        if m is not None and m.arbitration_id == 0x456:
            got.append(bytes(m.data))
    task.stop()
    tx.shutdown()
    rx.shutdown()
    ok = len(got) >= 10 and all(d == b"\xab\xcd" for d in got)
    print(
        f"{'ok  ' if ok else 'FAIL'} python-can {can.__version__} send_periodic (broadcast manager) "
        f"on {args.iface}: {len(got)} frames of 0x456 in 0.3 s at a 10 ms period",
        flush=True,
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
