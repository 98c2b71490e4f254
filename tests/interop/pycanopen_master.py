"""A third-party CANopen master drives the simulated arm: python-canopen (PyPI, pinned in
venv.sh) with its CiA 402 `BaseNode402`, over a SocketCAN interface, against `marcha sim`.

Run by tests/tests/interop.rs (which starts `marcha sim --eds DIR --iface IFACE` first and
passes the EDS files it wrote):

    python pycanopen_master.py --iface vcan0 --increments-per-rad 260759.46 \
        --node 1=DIR/joint1_....eds ... --node 6=DIR/joint6_....eds

It checks, as an integrator's tool would use them: the EDS files; heartbeats, NMT reset
communication with boot-ups, NMT start; SDO expedited, segmented and block uploads, a block
download read back, abort codes; the PDOs read back as the bus contract (TPDOs "no RTR"); the traffic lowered
with python-canopen's own `PdoMap.save()` and SDO writes; every drive to Operation Enabled with
BaseNode402; a CSP move of joint 1 through RPDO1; quick stop with 0x605A 6 (statusword bit 10
once halted) and 2; the drives' EMCY 0x8130 when the master's heartbeat stops, and fault reset.
Every check prints `ok` or `FAIL`; the exit status is 1 if any failed or a step could not run.
"""

import argparse
import sys
import threading
import time

import can
import canopen
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError

# What an integrator lowers for a slow host (see crates/driver/README.md, "Driving the
# simulated arm from another master"): SYNC every 20 ms instead of 4, TPDO2 off, the drives'
# heartbeat 100 ms instead of 20, the consumer time for the master 500 ms instead of 150.
SYNC_PERIOD = 0.020
DRIVE_HEARTBEAT_MS = 100
MASTER_HEARTBEAT = 0.050
MASTER_CONSUMER_MS = 500
MASTER_NODE = 0x7F

SW_STATE_MASK = 0x6F
SW_TARGET_REACHED = 1 << 10


class Checks:
    def __init__(self):
        self.passed = 0
        self.failed = []
        self.t0 = time.monotonic()

    def check(self, ok, what, detail=""):
        stamp = f"{time.monotonic() - self.t0:6.2f} s"
        if ok:
            self.passed += 1
            print(f"ok   {stamp}  {what}{': ' + detail if detail else ''}", flush=True)
        else:
            self.failed.append(what)
            print(f"FAIL {stamp}  {what}{': ' + detail if detail else ''}", flush=True)
        return ok

    def equal(self, got, want, what):
        return self.check(got == want, what, f"{fmt(got)}" if got == want else f"got {fmt(got)}, want {fmt(want)}")


def fmt(v):
    if isinstance(v, int) and not isinstance(v, bool):
        return f"0x{v:X}"
    return repr(v)


class FrameCounter(can.Listener):
    """Counts the frames python-canopen's notifier hands over: what this master must keep up
    with (its own cyclic sends come back too: they leave through other sockets)."""

    def __init__(self):
        self.n = 0

    def on_message_received(self, msg):
        self.n += 1

    def rate_since(self, mark):
        n0, t0 = mark
        return (self.n - n0) / max(time.monotonic() - t0, 1e-9)

    def mark(self):
        return (self.n, time.monotonic())


def abort_code(fn):
    try:
        fn()
    except SdoAbortedError as e:
        return e.code
    return None


def wait_for(predicate, timeout, step=0.005):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iface", required=True)
    p.add_argument("--node", action="append", required=True, help="ID=EDS")
    p.add_argument("--increments-per-rad", type=float, required=True)
    args = p.parse_args()
    c = Checks()
    print(f"python-canopen {canopen.__version__}, python-can {can.__version__}, on {args.iface}", flush=True)
    # The emulated guest answers slower than real drives: python-canopen's own timeouts up.
    BaseNode402.TIMEOUT_SWITCH_STATE_SINGLE = 2.0
    BaseNode402.TIMEOUT_SWITCH_STATE_FINAL = 5.0
    BaseNode402.TIMEOUT_SWITCH_OP_MODE = 2.0
    BaseNode402.TIMEOUT_CHECK_TPDO = 1.0

    net = canopen.Network()
    net.connect(interface="socketcan", channel=args.iface)
    frames = FrameCounter()
    net.notifier.add_listener(frames)
    tasks = []
    try:
        run(c, net, args, tasks, frames)
    except Exception as e:  # a step that cannot run ends the check, named
        c.check(False, "the checks ran to the end", f"{type(e).__name__}: {e}")
    finally:
        for t in tasks:
            try:
                t.stop()
            except Exception:
                pass
        try:
            net.sync.stop()
        except Exception:
            pass
        net.disconnect()
    print(
        f"pycanopen master: {c.passed + len(c.failed)} checks, {len(c.failed)} failed, "
        f"{time.monotonic() - c.t0:.1f} s",
        flush=True,
    )
    for f in c.failed:
        print(f"  failed: {f}")
    return 1 if c.failed else 0


def run(c, net, args, tasks, frames):
    nodes = {}
    for spec in args.node:
        nid, path = spec.split("=", 1)
        n = BaseNode402(int(nid), path)
        n.sdo.RESPONSE_TIMEOUT = 1.0
        net.add_node(n)
        nodes[n.id] = n
    ipr = args.increments_per_rad
    ids = sorted(nodes)
    counts = [sum(1 for _ in nodes[i].object_dictionary) for i in ids]
    c.check(all(k >= 40 for k in counts), "EDS files load", f"objects per node {counts}")
    c.equal(nodes[ids[0]].object_dictionary[0x1800][1].default, 0x40000180 + ids[0], "EDS 0x1800:1 default ($NODEID, valid, no RTR)")

    # NMT and heartbeats.
    states = {i: nodes[i].nmt.wait_for_heartbeat(5) for i in ids}
    c.check(all(s == "PRE-OPERATIONAL" for s in states.values()), "heartbeats from every drive", f"{states}")
    bootups = {}
    lock = threading.Lock()
    for i in ids:
        def on_hb(state, i=i):
            if state == 0:
                with lock:
                    bootups.setdefault(i, time.monotonic())
        nodes[i].nmt.add_heartbeat_callback(on_hb)
    t = time.monotonic()
    net.nmt.state = "RESET COMMUNICATION"
    wait_for(lambda: len(bootups) == len(ids), 5)
    c.check(sorted(bootups) == ids, "NMT reset communication: a boot-up from every drive",
            ", ".join(f"{i}: {1000 * (bootups[i] - t):.0f} ms" for i in sorted(bootups)))

    # SDO: expedited and segmented uploads, a download read back.
    n1 = nodes[ids[0]]
    c.equal(n1.sdo[0x1000].raw, 0x00020192, "SDO expedited upload 0x1000 device type")
    c.equal(n1.sdo[0x1018][2].raw, 0x4D530402, "SDO expedited upload 0x1018:2 product code")
    name = n1.sdo.upload(0x1008, 0)
    c.equal(name, b"Marcha simulated servo drive", f"SDO segmented upload 0x1008 ({len(name)} bytes)")
    # Block transfers (CiA 301, with CRC): an upload of the device name, and node 1's new
    # heartbeat time written by block download.
    f = n1.sdo.open(0x1008, 0, "rb", block_transfer=True, buffering=0)
    block = f.readall()
    crc = f.crc_supported
    f.close()
    c.check(block == name and crc, f"SDO block upload 0x1008 ({len(block)} bytes, CRC checked: {crc})",
            repr(block))
    f = n1.sdo.open(0x1017, 0, "wb", size=2, block_transfer=True, buffering=0)
    f.write(DRIVE_HEARTBEAT_MS.to_bytes(2, "little"))
    crc = f.crc_supported
    f.close()
    c.check(crc, "SDO block download 0x1017 (CRC)", f"server CRC support {crc}")
    for i in ids:
        n = nodes[i]
        if i != n1.id:
            n.sdo[0x1017].raw = DRIVE_HEARTBEAT_MS
        n.sdo[0x1016][1].raw = (MASTER_NODE << 16) | MASTER_CONSUMER_MS
    c.equal(n1.sdo[0x1017].raw, DRIVE_HEARTBEAT_MS, "SDO block download read back: 0x1017 heartbeat 100 ms")
    c.equal(n1.sdo[0x1016][1].raw, (MASTER_NODE << 16) | MASTER_CONSUMER_MS, "SDO download read back: 0x1016:1")
    beats = []
    n1.nmt.add_heartbeat_callback(lambda s: beats.append(time.monotonic()))
    time.sleep(1.05)
    gaps = [b - a for a, b in zip(beats, beats[1:])]
    mean = sum(gaps) / len(gaps) if gaps else 0
    c.check(len(gaps) >= 5 and 0.07 < mean < 0.15, "drive heartbeat at the new 0x1017",
            f"{len(beats)} beats in 1.05 s, mean gap {1000 * mean:.0f} ms")

    # Aborts, as CiA 301 numbers them.
    for what, fn, want in [
        ("upload of a missing object 0x2FFF", lambda: n1.sdo.upload(0x2FFF, 0), 0x06020000),
        ("upload of a missing sub 0x1018:09", lambda: n1.sdo.upload(0x1018, 9), 0x06090011),
        ("download to read-only 0x1000", lambda: n1.sdo.download(0x1000, 0, b"\0\0\0\0"), 0x06010002),
        ("download of 4 bytes to u16 0x6040", lambda: n1.sdo.download(0x6040, 0, b"\0\0\0\0"), 0x06070010),
        ("download of unsupported mode 1 to 0x6060", lambda: n1.sdo.download(0x6060, 0, b"\x01"), 0x06090030),
        ("enabling TPDO1 with RTR allowed (bit 30 clear)",
         lambda: n1.sdo.download(0x1800, 1, (0x180 + n1.id).to_bytes(4, "little")), 0x06090030),
    ]:
        c.equal(abort_code(fn), want, f"SDO abort: {what}")

    # The PDOs as the bus contract says, read back by python-canopen.
    for i in ids:
        nodes[i].setup_402_state_machine(read_pdos=True)
    contract = {
        ("tpdo", 1): (0x180, [0x6041, 0x6061, 0x6064]),
        ("tpdo", 2): (0x280, [0x606C, 0x6077, 0x603F]),
        ("rpdo", 1): (0x200, [0x6040, 0x6060, 0x607A]),
        ("rpdo", 2): (0x300, [0x6071, 0x60B2, 0x60FF]),
    }
    bad = []
    for i in ids:
        n = nodes[i]
        for (kind, k), (base, objs) in contract.items():
            m = getattr(n, kind)[k]
            got = (m.cob_id, m.enabled, m.trans_type, [v.index for v in m])
            if got != (base + i, True, 1, objs):
                bad.append(f"node {i} {kind}{k} {got}")
            if kind == "tpdo" and m.rtr_allowed:
                bad.append(f"node {i} {kind}{k} says RTR allowed")
    c.check(not bad, "PDOs read back as the bus contract (TPDOs: no RTR)", "; ".join(bad))

    # The full bus contract for a second: SYNC every 4 ms, both TPDOs on every SYNC (12 frames
    # per SYNC). What reaches this master and what it handles are printed, not judged: on the
    # emulated guest it falls behind (the backlog waits in the socket's queue, drained below).
    mark = frames.mark()
    net.sync.start(0.004)
    net.nmt.state = "OPERATIONAL"
    time.sleep(1.0)
    handled = frames.rate_since(mark)
    net.sync.stop()
    net.nmt.state = "PRE-OPERATIONAL"
    t = time.monotonic()
    last = -1
    while frames.n != last and time.monotonic() - t < 15:
        last = frames.n
        time.sleep(0.3)
    arrived = frames.n - mark[0]
    print(
        f"info         full bus contract for 1 s (SYNC 4 ms, TPDO1+TPDO2 every SYNC): {arrived} "
        f"frames reached this master, {handled:.0f}/s handled while they came; the backlog "
        f"drained {time.monotonic() - t:.1f} s later",
        flush=True,
    )
    ok = wait_for(lambda: all(nodes[i].nmt.state == "PRE-OPERATIONAL" for i in ids), 3)
    c.check(ok, "NMT enter pre-operational: every heartbeat says so", f"{ {i: nodes[i].nmt.state for i in ids} }")

    # Lower the traffic with python-canopen's own tools: TPDO2 off (PdoMap.save), the
    # interpolation period at the SYNC period (0x60C2 = 20 ms).
    for i in ids:
        n = nodes[i]
        n.tpdo[2].enabled = False
        n.tpdo[2].save()
        n.sdo[0x60C2][1].raw = int(SYNC_PERIOD * 1000)
        n.sdo[0x60C2][2].raw = -3
    c.equal(n1.sdo[0x1801][1].raw, 0xC0000280 + n1.id, "TPDO2 disabled by PdoMap.save() (bit 31, bit 30 kept)")

    # Operational, the master's heartbeat and SYNC from python-can's broadcast manager.
    tasks.append(net.send_periodic(0x700 + MASTER_NODE, [0x05], MASTER_HEARTBEAT))
    net.sync.start(SYNC_PERIOD)
    net.nmt.state = "OPERATIONAL"
    ok = wait_for(lambda: all(nodes[i].nmt.state == "OPERATIONAL" for i in ids), 3)
    c.check(ok, "NMT start: every heartbeat says operational", f"{ {i: nodes[i].nmt.state for i in ids} }")
    lowered = frames.mark()

    # RPDO1 from where each joint is, sent every SYNC period; CSP; Operation Enabled.
    for i in ids:
        n = nodes[i]
        n.rpdo_pointers[0x607A].raw = n.sdo[0x6064].raw
        n.rpdo_pointers[0x6060].raw = 8
        n.rpdo_pointers[0x6040].raw = 0x00
        n.rpdo[1].start(SYNC_PERIOD)
        tasks.append(n.rpdo[1])
    # A synchronous RPDO takes effect at the SYNC after it arrives, and the drive shows its
    # new mode in 0x6061 from the TPDO after that, so a master waits for the mode display
    # (CiA 402: it confirms the change) rather than reading it once: python-canopen's
    # op_mode waits for the next TPDO, which can still be the SYNC's that applied it.
    modes = {}
    t = time.monotonic()

    def all_csp():
        modes.update({i: nodes[i].op_mode for i in ids})
        return all(m == "CYCLIC SYNCHRONOUS POSITION" for m in modes.values())

    ok = wait_for(all_csp, 25 * SYNC_PERIOD)
    c.check(ok, "mode display: CSP on every drive", f"{modes}, within {time.monotonic() - t:.2f} s")
    t = time.monotonic()
    for i in ids:
        nodes[i].state = "OPERATION ENABLED"
    words = {i: nodes[i].statusword for i in ids}
    c.check(all(w & SW_STATE_MASK == 0x27 for w in words.values()), "BaseNode402: every drive to Operation Enabled",
            f"{time.monotonic() - t:.2f} s, statuswords " + " ".join(f"0x{w:04X}" for w in words.values()))

    # A CSP move of joint 1 through RPDO1: +0.1 rad in 1 s, then holding.
    j = nodes[ids[0]]
    others = {i: nodes[i].tpdo_values[0x6064] for i in ids[1:]}
    q0 = j.tpdo_values[0x6064]
    goal = q0 + round(0.1 * ipr)
    steps = int(1.0 / SYNC_PERIOD)
    t = time.monotonic()
    for k in range(1, steps + 1):
        j.rpdo_pointers[0x607A].raw = q0 + round((goal - q0) * k / steps)
        time.sleep(max(0.0, t + k * SYNC_PERIOD - time.monotonic()))
    wait_for(lambda: abs(j.tpdo_values[0x6064] - goal) / ipr < 2e-5 and j.statusword & SW_TARGET_REACHED, 2.0)
    err = abs(j.tpdo_values[0x6064] - goal) / ipr
    c.check(err < 1e-4, "CSP move of joint 1 by +0.1 rad through RPDO1", f"ends {1000 * err:.3f} mrad from the target")
    c.check(j.statusword & SW_TARGET_REACHED != 0, "statusword bit 10 (target reached) after the move", f"0x{j.statusword:04X}")
    drift = max(abs(nodes[i].tpdo_values[0x6064] - q) / ipr for i, q in others.items())
    c.check(drift < 5e-3, "the other joints hold", f"largest drift {1000 * drift:.2f} mrad")

    print(
        f"info         lowered traffic (SYNC {1000 * SYNC_PERIOD:.0f} ms, TPDO1 only, drive heartbeat "
        f"{DRIVE_HEARTBEAT_MS} ms, RPDO1 every SYNC period): {frames.rate_since(lowered):.0f} "
        f"frames/s reached this master",
        flush=True,
    )

    # Quick stop with 0x605A = 6 while joint 1 moves at 0.5 rad/s: ramp, then stay, bit 10.
    for i in ids:
        nodes[i].sdo[0x605A].raw = 6
    decel = j.sdo[0x6085].raw / ipr
    v = 0.5
    q0 = j.tpdo_values[0x6064]
    t = time.monotonic()
    for k in range(1, int(0.4 / SYNC_PERIOD) + 1):
        j.rpdo_pointers[0x607A].raw = q0 + round(v * ipr * k * SYNC_PERIOD)
        time.sleep(max(0.0, t + k * SYNC_PERIOD - time.monotonic()))
    q_cmd = j.tpdo_values[0x6064]
    t = time.monotonic()
    for i in ids:
        nodes[i].state = "QUICK STOP ACTIVE"
    halted = wait_for(lambda: all(nodes[i].statusword & 0x046F == 0x0407 for i in ids), 3.0)
    dt = time.monotonic() - t
    travel = (j.tpdo_values[0x6064] - q_cmd) / ipr
    c.check(halted, "quick stop, 0x605A = 6: quick stop active with bit 10 once halted",
            f"{dt:.2f} s after the command; joint 1 ramped {1000 * travel:.1f} mrad "
            f"({1000 * v * v / (2 * decel):.1f} mrad at 0x6085 from {v} rad/s)")
    q_held = j.tpdo_values[0x6064]
    time.sleep(0.3)
    creep = abs(j.tpdo_values[0x6064] - q_held) / ipr
    c.check(creep < 5e-4 and j.statusword & 0x046F == 0x0407, "holds in quick stop active",
            f"crept {1000 * creep:.3f} mrad in 0.3 s, statusword 0x{j.statusword:04X}")

    # Back (transition 16), then quick stop with 0x605A = 2: switch on disabled after the ramp.
    for i in ids:
        nodes[i].rpdo_pointers[0x607A].raw = nodes[i].tpdo_values[0x6064]
    time.sleep(3 * SYNC_PERIOD)
    for i in ids:
        nodes[i].state = "OPERATION ENABLED"
    c.check(all(nodes[i].statusword & SW_STATE_MASK == 0x27 for i in ids), "quick stop active -> operation enabled (16)")
    for i in ids:
        nodes[i].sdo[0x605A].raw = 2
    for i in ids:
        nodes[i].controlword = 0x02
    ok = wait_for(lambda: all(nodes[i].state == "SWITCH ON DISABLED" for i in ids), 3.0)
    c.check(ok, "quick stop, 0x605A = 2: switch on disabled after the ramp", f"{ {i: nodes[i].state for i in ids} }")

    # The master's heartbeat stops: every drive faults with EMCY 0x8130 after 0x1016's time.
    for i in ids:
        nodes[i].sdo[0x605A].raw = 6
        nodes[i].rpdo_pointers[0x607A].raw = nodes[i].tpdo_values[0x6064]
    time.sleep(3 * SYNC_PERIOD)
    for i in ids:
        nodes[i].state = "OPERATION ENABLED"
    c.check(all(nodes[i].statusword & SW_STATE_MASK == 0x27 for i in ids), "enabled again before the heartbeat stops")
    emcys = {}
    for i in ids:
        def on_emcy(e, i=i):
            if e.code == 0x8130:
                emcys.setdefault(i, time.monotonic())
        nodes[i].emcy.add_callback(on_emcy)
    hb = tasks[0]
    hb.stop()
    t = time.monotonic()
    wait_for(lambda: len(emcys) == len(ids), MASTER_CONSUMER_MS / 1000 + 3.0)
    after = {i: round(1000 * (emcys[i] - t)) for i in sorted(emcys)}
    low, high = MASTER_CONSUMER_MS - 1000 * MASTER_HEARTBEAT - 20, MASTER_CONSUMER_MS + 1000
    c.check(sorted(emcys) == ids and all(low <= a <= high for a in after.values()),
            f"heartbeat stopped: EMCY 0x8130 from every drive ({MASTER_CONSUMER_MS} ms consumer time)",
            f"ms after the last send: {after}")
    words = {i: nodes[i].sdo[0x6041].raw for i in ids}
    codes = {i: nodes[i].sdo[0x603F].raw for i in ids}
    c.check(all(w & 0x4F == 0x08 for w in words.values()) and all(v == 0x8130 for v in codes.values()),
            "every drive in fault, 0x603F = 0x8130 (read by SDO)",
            " ".join(f"0x{w:04X}" for w in words.values()))

    # The master is back; fault reset (rising edge of bit 7) by SDO: switch on disabled.
    tasks[0] = net.send_periodic(0x700 + MASTER_NODE, [0x05], MASTER_HEARTBEAT)
    for i in ids:
        nodes[i].sdo[0x6040].raw = 0x00
        nodes[i].sdo[0x6040].raw = 0x80
    words = {i: nodes[i].sdo[0x6041].raw for i in ids}
    c.check(all(w & 0x4F == 0x40 for w in words.values()), "fault reset: switch on disabled",
            " ".join(f"0x{w:04X}" for w in words.values()))
    resets = wait_for(lambda: all(any(e.code == 0 for e in nodes[i].emcy.log) for i in ids), 2.0)
    c.check(resets, "EMCY 0x0000 (error reset) from every drive")


if __name__ == "__main__":
    sys.exit(main())
