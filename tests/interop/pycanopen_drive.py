"""A third-party CiA 402 arm for our driver to bring up and move: one python-canopen
`LocalNode` per joint (PyPI, pinned in venv.sh), its SDO server and PDO parameters from the
EDS files `marcha sim --eds` writes, with a small power state machine and a first-order joint
on top. Nothing here is Marcha code: it is what an integrator's own drive could be.

Run by tests/tests/interop.rs, which then starts our driver against it:

    python pycanopen_drive.py --iface vcan0 --node 1=DIR/joint1_....eds ... [--tau 0.02]

Prints `ready` once every node has booted, a line for each NMT command and power state
change, and a summary on SIGTERM (frames handled, SYNCs answered, the last states).

What python-canopen's LocalNode leaves to the application, and this script does:
- NMT: LocalNode changes state on a command but sends no boot-up after a reset and does not
  restore the communication area: here a reset node / reset communication sends the boot-up,
  restores 0x1000..0x1FFF to the EDS defaults and restarts the heartbeat (0x1017).
- PDOs: LocalNode keeps the mapping but neither applies a received RPDO nor sends a TPDO on
  SYNC: here RPDOs are latched and applied at the next SYNC, and every valid synchronous TPDO
  is sampled and sent on every SYNC (transmission type 1..240), while operational. The
  mapping is re-read from the SDO-written parameters whenever one changes.
- CiA 402: the power state machine (statusword in the EPOS pattern), 0x605A quick stop
  options 2 and 6, modes 8 (CSP) and 10 (CST); the joint follows the target position as a
  first-order lag with time constant --tau (CSP), or stays where it is (CST, no dynamics).
Not done: consumer heartbeat (0x1016) monitoring, EMCY, following error, limits.
"""

import argparse
import math
import signal
import sys
import threading
import time

import canopen
from canopen.sdo import SdoAbortedError

SYNC = 0x080
STATE_MASKS = [  # (name, mask, value) as CiA 402 table 30
    ("NOT READY TO SWITCH ON", 0x4F, 0x00),
    ("SWITCH ON DISABLED", 0x4F, 0x40),
    ("READY TO SWITCH ON", 0x6F, 0x21),
    ("SWITCHED ON", 0x6F, 0x23),
    ("OPERATION ENABLED", 0x6F, 0x27),
    ("QUICK STOP ACTIVE", 0x6F, 0x07),
    ("FAULT REACTION ACTIVE", 0x4F, 0x0F),
    ("FAULT", 0x4F, 0x08),
]
PATTERN = {name: value for name, _, value in STATE_MASKS}


class Drive:
    """One joint: a LocalNode and the application on top."""

    SIGNED = {0x6060, 0x6061, 0x6064, 0x606C, 0x6071, 0x6077, 0x607A, 0x60B2, 0x60FF}

    def __init__(self, net, node_id, eds, tau, log):
        self.node = canopen.LocalNode(node_id, eds)
        net.add_node(self.node)
        self.net = net
        self.id = node_id
        self.tau = tau
        self.log = log
        self.lock = threading.Lock()
        self.state = "SWITCH ON DISABLED"
        self.prev_cw = 0
        self.halted = False
        self.q = float(self.get(0x607A))  # increments; starts at the EDS's start position
        self.v = 0.0
        self.latched = {}  # cob-id -> data, applied at the next SYNC
        self.rpdos = {}  # cob-id -> [(index, sub, bits)]
        self.tpdos = []  # [(cob-id, transmission type, [(index, sub, bits)])]
        self.dirty = True
        self.syncs = 0
        self.sent = 0
        self.counts = {}
        self.node.add_write_callback(self.on_write)
        net.subscribe(0, self.on_nmt)
        for k in range(4):
            net.subscribe(0x200 + 0x100 * k + node_id, self.on_rpdo)
        self.node.nmt.send_command(0x82)  # initialising: the boot-up goes out
        self.node.nmt.send_command(0x80)  # pre-operational, heartbeat from 0x1017

    # -- the dictionary (LocalNode's data store over the EDS defaults)
    def get(self, index, sub=0):
        raw = self.node.get_data(index, sub)
        obj = self.node._find_object(index, sub)
        return obj.decode_raw(raw)

    def put(self, index, value, sub=0):
        obj = self.node._find_object(index, sub)
        self.node.data_store.setdefault(index, {})[sub] = obj.encode_raw(value)

    def on_write(self, index, subindex, od, data):
        # SDO writes from the master. PDO parameters: refuse what this drive cannot do.
        if 0x1800 <= index <= 0x1803 and subindex == 2 and data[0] in (252, 253):
            raise SdoAbortedError(0x06090030)
        if 0x1400 <= index <= 0x1BFF:
            self.dirty = True
        self.counts["sdo writes"] = self.counts.get("sdo writes", 0) + 1

    # -- NMT
    def on_nmt(self, can_id, data, timestamp):
        cmd, target = data[0], data[1]
        if target not in (0, self.id):
            return
        self.log(f"node {self.id}: NMT 0x{cmd:02X}")
        if cmd in (0x81, 0x82):
            with self.lock:
                # Back to the EDS defaults: the communication area (and everything on reset node).
                for index in list(self.node.data_store):
                    if cmd == 0x81 or 0x1000 <= index <= 0x1FFF:
                        del self.node.data_store[index]
                if cmd == 0x81:
                    self.state = "SWITCH ON DISABLED"
                self.latched.clear()
                self.dirty = True
            self.node.nmt.send_command(0x82)  # state 0: the boot-up goes out
            self.node.nmt.send_command(0x80)  # pre-operational, heartbeat from 0x1017

    def operational(self):
        return self.node.nmt.state == "OPERATIONAL"

    # -- PDOs
    def reload(self):
        def entries(map_index):
            n = self.get(map_index, 0)
            out = []
            for s in range(1, n + 1):
                e = self.get(map_index, s)
                out.append((e >> 16, (e >> 8) & 0xFF, e & 0xFF))
            return out

        self.rpdos = {}
        self.tpdos = []
        for k in range(4):
            cob = self.get(0x1400 + k, 1)
            if not cob & 0x80000000:
                self.rpdos[cob & 0x7FF] = entries(0x1600 + k)
            cob = self.get(0x1800 + k, 1)
            tt = self.get(0x1800 + k, 2)
            if not cob & 0x80000000 and 1 <= tt <= 240:
                self.tpdos.append((cob & 0x7FF, tt, entries(0x1A00 + k)))
        self.dirty = False

    def on_rpdo(self, can_id, data, timestamp):
        with self.lock:
            self.latched[can_id] = bytes(data)

    def unpack(self, layout, data):
        values, off = [], 0
        word = int.from_bytes(bytes(data).ljust(8, b"\0"), "little")
        for index, sub, bits in layout:
            v = (word >> off) & ((1 << bits) - 1)
            if index in self.SIGNED and v >> (bits - 1):
                v -= 1 << bits
            values.append((index, sub, v))
            off += bits
        return values, (off + 7) // 8

    def pack(self, layout):
        word, off = 0, 0
        for index, sub, bits in layout:
            v = int(self.get(index, sub)) & ((1 << bits) - 1)
            word |= v << off
            off += bits
        return word.to_bytes(8, "little")[: (off + 7) // 8]

    # -- SYNC: TPDOs sampled now, then the latched RPDOs, the machine and the joint.
    def on_sync(self, dt):
        with self.lock:
            if self.dirty:
                self.reload()
            if not self.operational():
                self.latched.clear()
                return
            self.syncs += 1
            self.publish()
            for cob, tt, layout in self.tpdos:
                if self.syncs % tt == 0:
                    self.net.send_message(cob, self.pack(layout))
                    self.sent += 1
            for cob, data in self.latched.items():
                layout = self.rpdos.get(cob)
                if layout is None:
                    continue
                values, need = self.unpack(layout, data)
                if len(data) < need:
                    continue
                for index, sub, v in values:
                    self.put(index, v, sub)
            self.latched.clear()
            self.controlword(self.get(0x6040))
            self.step(dt)

    def controlword(self, cw):
        s = self.state
        fault_reset = cw & 0x80 and not self.prev_cw & 0x80
        self.prev_cw = cw
        enable = cw & 0x8F == 0x0F
        switch_on = cw & 0x87 == 0x07
        shutdown = cw & 0x87 == 0x06
        quick_stop = cw & 0x86 == 0x02
        disable = cw & 0x82 == 0x00
        new = s
        if s == "FAULT":
            new = "SWITCH ON DISABLED" if fault_reset else s
        elif disable:
            new = "SWITCH ON DISABLED"
        elif s == "SWITCH ON DISABLED" and shutdown:
            new = "READY TO SWITCH ON"
        elif s == "READY TO SWITCH ON":
            new = "SWITCHED ON" if switch_on else ("OPERATION ENABLED" if enable else ("SWITCH ON DISABLED" if quick_stop else s))
        elif s == "SWITCHED ON":
            new = "OPERATION ENABLED" if enable else ("READY TO SWITCH ON" if shutdown else ("SWITCH ON DISABLED" if quick_stop else s))
        elif s == "OPERATION ENABLED":
            if quick_stop:
                new = "QUICK STOP ACTIVE"
            elif shutdown:
                new = "READY TO SWITCH ON"
            elif switch_on and not enable:
                new = "SWITCHED ON"
        elif s == "QUICK STOP ACTIVE" and enable and self.get(0x605A) >= 5:
            new = "OPERATION ENABLED"
        if new != s:
            self.log(f"node {self.id}: {s} -> {new}")
            if new == "OPERATION ENABLED":
                # Hold where the joint is: a stale target never makes it jump.
                self.put(0x607A, round(self.q))
            if new == "QUICK STOP ACTIVE":
                self.halted = False
                self.stop_at = self.q
            self.state = new

    def step(self, dt):
        if self.state == "OPERATION ENABLED" and self.get(0x6061) == 8:
            target = float(self.get(0x607A))
        elif self.state == "QUICK STOP ACTIVE":
            target = self.stop_at
        else:
            self.v = 0.0
            return
        a = 1.0 - math.exp(-dt / self.tau) if self.tau > 0 else 1.0
        q = self.q + (target - self.q) * a
        self.v = (q - self.q) / dt if dt > 0 else 0.0
        self.q = q
        if self.state == "QUICK STOP ACTIVE" and abs(target - q) < 1.0:
            if not self.halted and self.get(0x605A) < 5:
                self.log(f"node {self.id}: QUICK STOP ACTIVE -> SWITCH ON DISABLED (ramp done)")
                self.state = "SWITCH ON DISABLED"
            self.halted = True

    def publish(self):
        mode = self.get(0x6060)
        if mode in (8, 10):
            self.put(0x6061, mode)
        word = PATTERN[self.state] | 0x0200  # bit 9 remote
        if self.state in ("OPERATION ENABLED", "QUICK STOP ACTIVE", "FAULT REACTION ACTIVE"):
            word |= 0x0010  # voltage enabled
        if self.state == "OPERATION ENABLED":
            word |= 0x1000  # follows the command
            if abs(self.get(0x607A) - self.q) < 10:
                word |= 0x0400
        elif self.state == "QUICK STOP ACTIVE":
            if self.halted:
                word |= 0x0400
        else:
            word |= 0x0400
        self.put(0x6041, word)
        self.put(0x6064, round(self.q))
        self.put(0x606C, round(self.v))
        self.put(0x6077, max(-32768, min(32767, self.get(0x60B2) + (self.get(0x6071) if self.get(0x6061) == 10 else 0))))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iface", required=True)
    p.add_argument("--node", action="append", required=True, help="ID=EDS")
    p.add_argument("--tau", type=float, default=0.02)
    args = p.parse_args()
    log = lambda s: print(f"{time.monotonic() - t0:7.3f} {s}", flush=True)
    t0 = time.monotonic()
    net = canopen.Network()
    net.connect(interface="socketcan", channel=args.iface)
    drives = []
    for spec in args.node:
        nid, path = spec.split("=", 1)
        drives.append(Drive(net, int(nid), path, args.tau, log))
    last = [None]
    frames = [0]

    def on_sync(can_id, data, timestamp):
        frames[0] += 1
        dt = 0.0 if last[0] is None else timestamp - last[0]
        last[0] = timestamp
        for d in drives:
            try:
                d.on_sync(min(max(dt, 0.0), 0.5))
            except Exception as e:  # one drive's trouble must not silence the others
                log(f"node {d.id}: SYNC handling failed: {type(e).__name__}: {e}")

    net.subscribe(SYNC, on_sync)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    print(f"pycanopen drive: ready on {args.iface}: nodes {[d.id for d in drives]} "
          f"(python-canopen {canopen.__version__})", flush=True)
    while not stop.wait(0.2):
        pass
    print(f"pycanopen drive: stopped: {frames[0]} SYNCs seen", flush=True)
    for d in drives:
        print(f"  node {d.id}: {d.node.nmt.state}, {d.state}, statusword 0x{d.get(0x6041):04X}, "
              f"{d.syncs} SYNCs answered, {d.sent} TPDOs sent, position {round(d.q)}, {d.counts}", flush=True)
    for d in drives:
        d.node.nmt.stop_heartbeat()
    net.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
