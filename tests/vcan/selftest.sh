#!/usr/bin/env bash
# Smoke test of the vcan harness (run.sh), wherever it runs (host kernel or QEMU guest):
# vcan0 up, a frame through can-utils, a raw CAN socket from Python, the caller's cwd,
# environment and arguments, files written inside seen outside, stdout and stderr kept
# apart, exit statuses 0, 3 and 127 passed back, the timeout, and (in a guest) a kernel
# panic reported as a failure.
#
#   tests/vcan/selftest.sh            (MARCHA_VCAN_MODE=guest forces the guest path)
# The whole script is one { ... } block: bash parses it completely before running any of it,
# so editing or updating this file while a run is going on cannot derail that run.
{
set -uo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
run=$here/run.sh

# ---------------------------------------------------------------------------------------------
# Inside: the checks that need the vcan environment. Prints "ok NAME" / "not ok NAME: why".
if [[ ${1:-} == --inside ]]; then
    expected_cwd=$2 expected_var=$3 token=$4
    bad=0
    ok() { printf 'ok %s\n' "$1"; }
    nok() {
        printf 'not ok %s: %s\n' "$1" "$2"
        bad=1
    }
    # judge STATUS WHAT_OK NAME WHY: ok when STATUS is 0.
    judge() {
        if (($1 == 0)); then ok "$2"; else nok "$3" "$4"; fi
    }
    iface=${MARCHA_VCAN_IFACE:-}
    # Debian's python3 rather than a version manager's shim: a shim's many forks and file
    # look-ups take tens of seconds in a TCG guest.
    python=$(command -v /usr/bin/python3 || command -v python3)

    if [[ $iface == vcan0 ]] && ip -details link show dev vcan0 | grep -q 'vcan' &&
        ip link show dev vcan0 | grep -q '[<,]UP[,>]'; then
        ok "vcan0 exists, is a vcan and is up"
    else
        nok "vcan0" "$(ip -details link show dev vcan0 2>&1 | tr '\n' ' ')"
    fi
    if ip link show dev lo | grep -q '[<,]UP[,>]'; then ok "lo is up"; else nok "lo" "lo is down"; fi

    # candump must be listening before the frame goes out: resend until it has one.
    dump=$(mktemp)
    timeout 30 candump -n 1 -L vcan0 >"$dump" 2>&1 &
    dump_pid=$!
    for _ in $(seq 1 100); do
        kill -0 "$dump_pid" 2>/dev/null || break
        cansend vcan0 123#DEADBEEF
        sleep 0.2
    done
    wait "$dump_pid"
    dump_rc=$?
    if ((dump_rc == 0)) && grep -q ' vcan0 123#DEADBEEF$' "$dump"; then
        ok "cansend vcan0 123#DEADBEEF received by candump -n 1: $(<"$dump")"
    else
        nok "candump" "exit status $dump_rc, got '$(<"$dump")'"
    fi
    rm -f "$dump"

    if out=$("$python" - 2>&1 <<'PY'
import socket, struct
fmt = "=IB3x8s"
rx = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
tx = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
rx.bind(("vcan0",))
tx.bind(("vcan0",))
rx.settimeout(10)
tx.send(struct.pack(fmt, 0x321, 3, b"\x01\x02\x03".ljust(8, b"\x00")))
can_id, dlc, data = struct.unpack(fmt, rx.recv(16))
assert (can_id, dlc, data[:dlc]) == (0x321, 3, b"\x01\x02\x03"), (hex(can_id), dlc, data)
print(f"id=0x{can_id:x} dlc={dlc} data={data[:dlc].hex()}")
PY
    ); then
        ok "$python raw CAN socket (AF_CAN, SOCK_RAW, CAN_RAW) on vcan0: $out"
    else
        nok "$python raw CAN socket" "$out"
    fi

    # The broadcast manager (can-bcm): python-can sends cyclic frames through it (python-canopen's
    # SYNC producer, heartbeat, PdoMap.start), so a third-party master needs it. Two frames
    # of a 10 ms cyclic job must arrive on a raw socket.
    if out=$("$python" - 2>&1 <<'PY'
import socket, struct
rx = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
rx.bind(("vcan0",))
rx.settimeout(10)
bcm = socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, socket.CAN_BCM)
bcm.connect(("vcan0",))
TX_SETUP, SETTIMER, STARTTIMER = 1, 0x0001, 0x0002
# struct bcm_msg_head (opcode, flags, count, ival1, ival2, can_id, nframes) + one can_frame,
# in native sizes and alignment (the timevals are two longs each, 8-aligned)
head = struct.pack("@3I4l2I0q", TX_SETUP, SETTIMER | STARTTIMER, 0, 0, 0, 0, 10000, 0x456, 1)
frame = struct.pack("=IB3x8s", 0x456, 2, b"\xAB\xCD".ljust(8, b"\x00"))
bcm.send(head + frame)
got = [struct.unpack("=IB3x8s", rx.recv(16))[0] for _ in range(2)]
assert got == [0x456, 0x456], got
print("two cyclic frames 0x456 from a CAN_BCM socket")
PY
    ); then
        ok "$python broadcast manager (AF_CAN, SOCK_DGRAM, CAN_BCM) on vcan0: $out"
    else
        nok "$python broadcast manager (can-bcm)" "$out"
    fi

    [[ $PWD == "$expected_cwd" ]]
    judge $? "cwd is the caller's ($PWD)" "cwd" "$PWD, not $expected_cwd"
    [[ ${MARCHA_SELFTEST_VAR:-} == "$expected_var" ]]
    judge $? "environment and arguments kept byte for byte" \
        "environment" "MARCHA_SELFTEST_VAR='${MARCHA_SELFTEST_VAR:-}'"
    [[ ${MARCHA_VCAN_WHERE:-} == host || ${MARCHA_VCAN_WHERE:-} == guest ]]
    judge $? "MARCHA_VCAN_WHERE=${MARCHA_VCAN_WHERE:-}, kernel ${MARCHA_VCAN_KERNEL:-?} (uname -r: $(uname -r))" \
        "MARCHA_VCAN_WHERE" "'${MARCHA_VCAN_WHERE:-}'"
    # Project tests write CSVs: the host must see these after the run.
    printf 'written inside %s\n' "$token" >"$PWD/written-in-cwd.txt"
    judge $? "wrote a file in cwd" "write cwd" "failed"
    printf 'written inside %s\n' "$token" >"/tmp/marcha-vcan-selftest-$token.txt"
    judge $? "wrote a file in /tmp" "write /tmp" "failed"
    echo "selftest-stdout-marker"
    echo "selftest-stderr-marker" >&2
    printf 'clock %s\n' "$(date +%s.%N)"

    # Not a pass/fail check: how regular 5 ms sleeps are here (under TCG they are not).
    "$python" - <<'PY' || true
import time, statistics
period, n = 0.005, 400
late = []
t_next = time.monotonic()
for _ in range(n):
    t_next += period
    time.sleep(max(0.0, t_next - time.monotonic()))
    late.append((time.monotonic() - t_next) * 1e3)
late.sort()
print("info: 5 ms periodic sleep, lateness ms: median %.3f p99 %.3f max %.3f"
      % (statistics.median(late), late[int(0.99 * n) - 1], late[-1]))
PY
    exit "$bad"
fi

# Inside a guest: host mode exercised on the guest's kernel, which has vcan (a nested run.sh).
if [[ ${1:-} == --inside-host-mode ]]; then
    # Creates vcan1 itself, passes the status back and deletes vcan1 afterwards.
    # shellcheck disable=SC2016 # expanded by the inner sh
    MARCHA_VCAN_IFACE=vcan1 "$run" --mode host -- sh -c '[ "$MARCHA_VCAN_WHERE" = host ] &&
        [ "$MARCHA_VCAN_IFACE" = vcan1 ] && [ "$(cat /sys/class/net/vcan1/type)" = 280 ] && exit 4'
    rc=$?
    ((rc == 4)) || { echo "not ok host mode: created vcan1, expected status 4, got $rc"; exit 1; }
    [[ ! -e /sys/class/net/vcan1 ]] || { echo "not ok host mode left vcan1 behind"; exit 1; }
    # Uses the vcan0 that exists and leaves it in place.
    "$run" --mode host -- true || { echo "not ok host mode with an existing vcan0"; exit 1; }
    [[ -e /sys/class/net/vcan0 ]] || { echo "not ok host mode deleted a vcan0 it had not created"; exit 1; }
    echo "ok host mode: vcan1 created, status 4 passed back, vcan1 deleted; existing vcan0 kept"
    exit 0
fi

# ---------------------------------------------------------------------------------------------
# Outside: drive run.sh and check what comes back.
passed=0
failed=0
pass() {
    printf 'PASS %s\n' "$*"
    passed=$((passed + 1))
}
fail() {
    printf 'FAIL %s\n' "$*"
    failed=$((failed + 1))
}
# judge STATUS PASS_TEXT FAIL_TEXT: PASS when STATUS is 0.
judge() {
    if (($1 == 0)); then pass "$2"; else fail "$3"; fi
}
work=$(mktemp -d "${TMPDIR:-/tmp}/marcha-vcan-selftest.XXXXXX")
token=$(basename "$work")
# This selftest's own run directories (kept ones too: its failures are on purpose), which
# also tell its QEMU processes from those of other runs going on at the same time.
export MARCHA_VCAN_RUNS_DIR=$here/.cache/$token
trap 'rm -rf -- "$work" "$MARCHA_VCAN_RUNS_DIR"' EXIT
t_all=$SECONDS

# Runs run.sh with the given arguments; leaves status, stdout, stderr and seconds taken.
invoke() {
    local t0=$SECONDS
    "$run" "$@" >"$work/stdout" 2>"$work/stderr"
    status=$?
    took=$((SECONDS - t0))
    sed 's/^/    | /' "$work/stderr"
}

echo "== 1. vcan0, can-utils, raw socket, cwd/env/args, files, stdout/stderr"
expected_var=$'spaces  "double" \'single\' $dollar `tick` \\ back\nnewline'
mkdir -p "$work/cwd with space"
host_before=$(date +%s.%N)
cd "$work/cwd with space" || exit 1
export MARCHA_SELFTEST_VAR=$expected_var
invoke -- bash "$here/selftest.sh" --inside "$work/cwd with space" "$expected_var" "$token"
unset MARCHA_SELFTEST_VAR
cd "$here" || exit 1
host_after=$(date +%s.%N)
sed 's/^/    > /' "$work/stdout"
((status == 0))
judge $? "inside checks exit 0 (${took} s)" "inside checks exit $status"
if grep -q '^not ok' "$work/stdout" || ! grep -q '^ok' "$work/stdout"; then
    fail "inside checks: $(grep '^not ok' "$work/stdout" | tr '\n' ';')"
else
    pass "inside checks ($(grep -c '^ok' "$work/stdout") ok)"
fi
if grep -q '^vcan: host kernel ' "$work/stderr"; then
    pass "mode printed: $(grep -m1 '^vcan: host kernel ' "$work/stderr")"
elif grep -q '^vcan: QEMU guest, kernel ' "$work/stderr"; then
    pass "mode printed: $(grep -m1 '^vcan: QEMU guest, kernel ' "$work/stderr")"
else
    fail "run.sh did not say where vcan ran"
fi
grep -q '^selftest-stdout-marker$' "$work/stdout" && ! grep -q 'selftest-stdout-marker' "$work/stderr" &&
    grep -q '^selftest-stderr-marker$' "$work/stderr" && ! grep -q 'selftest-stderr-marker' "$work/stdout"
judge $? "stdout and stderr came back apart" "stdout/stderr mixed up or lost"
[[ -f "$work/cwd with space/written-in-cwd.txt" &&
    $(<"$work/cwd with space/written-in-cwd.txt") == "written inside $token" ]]
judge $? "file written in cwd inside is on the host" "file written in cwd inside not on the host"
if [[ -f /tmp/marcha-vcan-selftest-$token.txt ]]; then
    pass "file written in /tmp inside is on the host's /tmp"
    rm -f "/tmp/marcha-vcan-selftest-$token.txt"
elif grep -q '/tmp is a guest tmpfs' "$work/stderr"; then
    pass "/tmp is a guest tmpfs (run.sh said so)"
else
    fail "file written in /tmp inside is nowhere"
fi
clock=$(sed -n 's/^clock //p' "$work/stdout")
if [[ -n $clock ]] && awk -v c="$clock" -v a="$host_before" -v b="$host_after" \
    'BEGIN { exit !(c >= a - 2 && c <= b + 2) }'; then
    pass "guest wall clock within the host's run window ($host_before .. $host_after: $clock)"
else
    fail "wall clock inside ($clock) outside the host's window $host_before .. $host_after"
fi

echo "== 2. exit status 3 comes back as 3"
invoke -- sh -c 'exit 3'
((status == 3))
judge $? "exit 3 -> run.sh exit $status (${took} s)" "exit 3 -> run.sh exit $status"

echo "== 3. success comes back as 0"
invoke -- true
((status == 0))
judge $? "true -> run.sh exit 0 (${took} s)" "true -> run.sh exit $status"

echo "== 4. a missing command is a failure (127)"
invoke -- /nonexistent/marcha-vcan-command
((status == 127))
judge $? "missing command -> run.sh exit 127 (${took} s)" "missing command -> run.sh exit $status"

echo "== 5. the timeout kills the command and fails"
invoke --timeout 30 -- sleep 600
((status == 124 && took < 60)) && grep -q 'timed out after 30 s' "$work/stderr"
judge $? "sleep 600 with --timeout 30 -> exit 124 after ${took} s" "timeout: exit $status after ${took} s"

if grep -q '^vcan: QEMU guest' "$work/stderr"; then
    echo "== 6. --mode host on this host (no CAN) fails and says why"
    invoke --mode host -- true
    ((status == 125)) && grep -q 'vcan: error: the host kernel cannot create vcan0' "$work/stderr"
    judge $? "--mode host -> run.sh exit 125 with a message" "--mode host -> run.sh exit $status"

    echo "== 7. host mode on a kernel with vcan (the guest's), through a nested run.sh"
    invoke -- bash "$here/selftest.sh" --inside-host-mode
    sed 's/^/    > /' "$work/stdout"
    ((status == 0)) && grep -q '^ok host mode' "$work/stdout" &&
        grep -q '^vcan: host kernel .*, interface vcan1$' "$work/stderr"
    judge $? "host mode in the guest (${took} s)" "host mode in the guest: exit $status"

    echo "== 8. a guest that panics before running the command is a failure"
    MARCHA_VCAN_APPEND=rdinit=/nonexistent invoke -- true
    ((status == 125)) && grep -q 'vcan: error: guest failure' "$work/stderr"
    judge $? "kernel panic -> run.sh exit 125 with a message (${took} s)" "kernel panic -> run.sh exit $status"
    if pgrep -f "qemu-system-x86_64 .*$MARCHA_VCAN_RUNS_DIR/" >/dev/null; then
        fail "a QEMU process of this harness is still running"
    else
        pass "no QEMU process left behind"
    fi
fi

echo "selftest: $passed passed, $failed failed ($((SECONDS - t_all)) s)"
((failed == 0))
exit
}
