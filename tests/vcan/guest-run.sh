#!/bin/bash
# Guest side of run.sh, inside the QEMU guest, chrooted into the host's / (over 9p): brings up
# lo and the vcan interface, enlarges the socket queues, checks /tmp, then runs the caller's command with the caller's
# environment and cwd and leaves its exit status in the run directory.
#
#   guest-run.sh RUNDIR
#
# RUNDIR (written by run.sh on the host) holds: argv and env (NUL-separated), cwd, iface,
# umask; this script writes out and err (the command's stdout and stderr, which the host
# streams while they grow), and then status (the exit status) or error (why the command
# could not be run). Everything that goes wrong here is reported, never skipped.
set -u

rundir=$1

# Messages for the user go to the command's stderr stream, which the host shows live.
note() { printf 'vcan: %s\n' "$*" >>"$rundir/err"; }
fail() {
    printf '%s\n' "$*" >"$rundir/error"
    echo "marcha-vcan-guest: error: $*"
    exit 1
}

# Progress on the serial console (the host shows it on failure or with MARCHA_VCAN_VERBOSE=1).
stage() {
    local up _
    read -r up _ </proc/uptime
    echo "marcha-vcan-guest: $* (uptime $up s)"
}
stage "in the chroot"

iface=$(<"$rundir/iface") || fail "cannot read $rundir/iface"

# ARPHRD_CAN is 280; IFF_UP is bit 0 of the flags.
is_up() { (($(<"/sys/class/net/$1/flags") & 1)); }

out=$(ip link set dev lo up 2>&1) || fail "cannot bring up lo: $out"
is_up lo || fail "lo is not up"
out=$(ip link add dev "$iface" type vcan 2>&1) ||
    fail "ip link add dev $iface type vcan failed in the guest: $out"
out=$(ip link set dev "$iface" up 2>&1) || fail "cannot bring up $iface: $out"
[[ $(<"/sys/class/net/$iface/type") == 280 ]] || fail "$iface is not a CAN interface"
is_up "$iface" || fail "$iface is not up"

stage "lo and $iface up"

# Socket queues of 4 MiB (and a longer per-CPU backlog): the guest's CPUs are host threads,
# and a busy host stalls them for tens of milliseconds at a time (200 ms seen). At the bus's
# 6,000 frames/s the kernel's default 208 KiB holds about 35 ms of frames, so a stalled
# reader lost frames to its full receive queue and a writer got ENOBUFS for frames not yet
# looped back. The tests check the protocol frame by frame; the frames must survive the
# emulator's stalls, which no real bus has.
for knob in rmem_default rmem_max wmem_default wmem_max; do
    echo 4194304 >"/proc/sys/net/core/$knob" || fail "cannot set net.core.$knob in the guest"
done
echo 10000 >/proc/sys/net/core/netdev_max_backlog || fail "cannot set net.core.netdev_max_backlog"

# /tmp is the host's /tmp over 9p: make sure it takes a write, a read back and a delete.
probe=$(mktemp /tmp/marcha-vcan-probe.XXXXXX 2>/dev/null) &&
    echo ok >"$probe" && [[ $(<"$probe") == ok ]] && rm -f "$probe"
probe_ok=$?
if ((probe_ok != 0)); then
    mount -t tmpfs -o mode=1777 tmpfs /tmp || fail "host /tmp unusable over 9p, and no tmpfs either"
    note "the host's /tmp is not usable over 9p in the guest; /tmp is a guest tmpfs" \
        "(files written to /tmp do not reach the host)"
fi

stage "/tmp checked"
mapfile -d '' -t argv <"$rundir/argv" || fail "cannot read $rundir/argv"
mapfile -d '' -t envs <"$rundir/env" || fail "cannot read $rundir/env"
((${#argv[@]} > 0)) || fail "empty command"
cwd=$(<"$rundir/cwd") || fail "cannot read $rundir/cwd"
cd -- "$cwd" || fail "cannot enter the caller's directory $cwd in the guest"
umask "$(<"$rundir/umask")" || fail "bad umask in $rundir/umask"

read -r uptime _ </proc/uptime
printf '%s\n' "$uptime" >"$rundir/started"

# `env -i` gives the command exactly the caller's environment (exported functions included).
# A command whose name contains '=' would be taken for an assignment by env: go through sh.
if [[ ${argv[0]} == *=* ]]; then
    argv=(/bin/sh -c 'exec "$@"' sh "${argv[@]}")
fi
/usr/bin/env -i "${envs[@]}" "${argv[@]}" </dev/null >>"$rundir/out" 2>>"$rundir/err"
status=$?

read -r uptime_end _ </proc/uptime
printf '%s\n' "$uptime_end" >"$rundir/finished"
if ! { printf '%d\n' "$status" >"$rundir/status.tmp" && mv -f "$rundir/status.tmp" "$rundir/status"; }; then
    fail "cannot write the exit status to $rundir"
fi
sync
exit 0
