#!/usr/bin/env bash
# Runs prebuilt cargo test binaries one after the other, each in its package's directory as
# `cargo test` would, and fails if any of them fails. run-tests.sh calls it through run.sh so
# that all the binaries share one vcan environment (one guest boot).
#
#   run-each.sh NARGS [TEST_ARG...] PACKAGE_DIR EXECUTABLE [PACKAGE_DIR EXECUTABLE...]
#
# The NARGS TEST_ARGs go to every binary (what follows `--` in `cargo test -- ...`).
# Exit status: 0 when every binary passed, else the status of the first one that failed.
# The whole script is one { ... } block: bash parses it completely before running any of it,
# so editing or updating this file while a run is going on cannot derail that run.
{
set -uo pipefail

[[ ${1:-} =~ ^[0-9]+$ ]] || {
    echo "run-each.sh: first argument must be the number of test arguments" >&2
    exit 2
}
nargs=$1
shift
(($# >= nargs)) || {
    echo "run-each.sh: fewer arguments than NARGS=$nargs" >&2
    exit 2
}
test_args=("${@:1:nargs}")
shift "$nargs"
if (($# == 0 || $# % 2 != 0)); then
    echo "run-each.sh: expected PACKAGE_DIR EXECUTABLE pairs, got $# arguments" >&2
    exit 2
fi

where="${MARCHA_VCAN_WHERE:-?} kernel ${MARCHA_VCAN_KERNEL:-?}, ${MARCHA_VCAN_IFACE:-?}"

# The end-to-end binaries run a 250 Hz master and a 500-1000 Hz simulated arm as ordinary
# processes. In the TCG guest those shared two emulated CPUs with candump and the test's own
# threads, and under the default scheduler the simulator went silent for 60-240 ms at a time
# (measured: "no process data for 15 cycles" in hold); with the binaries (and what they spawn)
# under SCHED_FIFO the same runs kept every SYNC window. The guest is root and has nothing
# else to run, so there it is the default; on a host it is used when allowed (root or
# CAP_SYS_NICE) and said either way. MARCHA_VCAN_RT=0 turns it off, MARCHA_VCAN_RT_PRIO sets
# the priority (default 20, below the kernel's threaded IRQs at 50).
rt_prio=${MARCHA_VCAN_RT_PRIO:-20}
[[ $rt_prio =~ ^[1-9][0-9]?$ ]] && ((rt_prio <= 94)) || {
    echo "run-each.sh: MARCHA_VCAN_RT_PRIO must be 1..94, not '$rt_prio'" >&2
    exit 2
}
launcher=()
if [[ ${MARCHA_VCAN_RT:-1} != 0 ]] && command -v chrt >/dev/null && chrt -f "$rt_prio" true 2>/dev/null; then
    launcher=(chrt -f "$rt_prio")
    where+=", SCHED_FIFO $rt_prio"
else
    where+=", default scheduling"
    if [[ ${MARCHA_VCAN_WHERE:-} == guest && ${MARCHA_VCAN_RT:-1} != 0 ]]; then
        echo "run-each.sh: cannot run under SCHED_FIFO in the guest (chrt missing or refused)" >&2
        exit 2
    fi
fi
# One CPU per sender: the kernel queues a sent frame on the sending CPU's backlog, so a thread
# that migrates between CPUs can have its frames delivered out of order when one CPU's backlog
# is drained late (a descheduled virtual CPU). Seen in the guest: the simulator read the
# driver's quick-stop RPDO before a SYNC sent 40 ms earlier. A real CAN controller has one
# transmit queue. So the driver's control thread runs on CPU 0 and `marcha sim` on CPU 1
# (tests/src/master.rs and process.rs read these); candump and the tests' other threads go
# where the scheduler puts them (pinning the whole test binary to CPU 0 slowed the driver's
# loop to a 7 ms median behind candump).
if (($(nproc) >= 2)) && command -v taskset >/dev/null; then
    export MARCHA_E2E_MASTER_CPUS=0 MARCHA_E2E_SIM_CPUS=1
    where+=", driver loop on CPU 0, marcha sim on CPU 1"
fi
# The two real-time parts (the driver's loop, the simulated drives) above the rest (candump,
# the tests' own threads), as a real controller's loop would be: 5 above the binaries'.
if ((${#launcher[@]})); then
    export MARCHA_E2E_LOOP_PRIO=$((rt_prio + 5))
    where+=" (both SCHED_FIFO $MARCHA_E2E_LOOP_PRIO)"
fi
# Kernel time stamps from the start: a frame is stamped when the sender queues it only while
# some socket on the machine asks for time stamps (a static key the kernel turns on, in
# deferred work, when the first such socket appears); before that, a capture's frames are
# stamped when the capture reads them. So each test's first capture began with frames in the
# wrong order, around the moment the key turned on (seen: a SYNC without its RPDOs, 7 ms in).
# A candump that asks for time stamps and receives nothing (filter: the unused ID 0x7FE) keeps
# the key on for the whole run.
keeper=
if [[ -n ${MARCHA_VCAN_IFACE:-} ]] && command -v candump >/dev/null; then
    candump -L "$MARCHA_VCAN_IFACE,7FE:7FF" >/dev/null 2>&1 &
    keeper=$!
    trap '[[ -n $keeper ]] && kill "$keeper" 2>/dev/null' EXIT
    sleep 0.2
fi
# A binary that fails is run again, up to MARCHA_VCAN_RETRIES more times (default 1), and
# counts as passed only if a later run passes; every failed attempt stays in the log and the
# summary names the binaries that needed one. Why: the end-to-end binaries hold a 4 ms control
# loop to its watchdogs inside an emulated (TCG) guest, and when the host is busy the guest
# itself is descheduled (measured: 200 ms to 1 s without a frame at host load 4-6, every
# end-to-end test alike). A defect fails every attempt; a starved guest rarely twice.
retries=${MARCHA_VCAN_RETRIES:-1}
[[ $retries =~ ^[0-9]$ ]] || {
    echo "run-each.sh: MARCHA_VCAN_RETRIES must be 0..9, not '$retries'" >&2
    exit 2
}
count=0
first_failure=0
failures=()
retried=()
while (($#)); do
    dir=$1 exe=$2
    shift 2
    count=$((count + 1))
    attempt=0
    while :; do
        attempt=$((attempt + 1))
        if ((attempt == 1)); then
            printf '     Running %s (vcan: %s)\n' "$exe" "$where" >&2
        else
            printf '     Running %s again, attempt %d of %d, after exit status %d (vcan: %s)\n' \
                "$exe" "$attempt" "$((retries + 1))" "$rc" "$where" >&2
        fi
        (cd -- "$dir" && CARGO_MANIFEST_DIR=$dir exec "${launcher[@]}" "$exe" "${test_args[@]}")
        rc=$?
        ((rc != 0 && attempt <= retries)) || break
    done
    if ((rc != 0)); then
        failures+=("$(basename "$exe") (exit status $rc in each of $attempt attempts)")
        ((first_failure != 0)) || first_failure=$rc
    elif ((attempt > 1)); then
        retried+=("$(basename "$exe") (passed on attempt $attempt)")
    fi
done

if ((${#retried[@]})); then
    printf 'vcan: %d of %d test binaries failed at first and passed when run again: %s\n' \
        "${#retried[@]}" "$count" "${retried[*]}" >&2
fi
if ((${#failures[@]})); then
    printf 'vcan: %d of %d test binaries failed: %s\n' "${#failures[@]}" "$count" "${failures[*]}" >&2
    exit "$first_failure"
fi
printf 'vcan: all %d test binaries passed (%s)\n' "$count" "$where" >&2
exit 0
}
