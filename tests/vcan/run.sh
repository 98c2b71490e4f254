#!/usr/bin/env bash
# Runs one command where a real kernel vcan interface exists and is up: on the host when its
# kernel can create vcan, else in a QEMU (TCG) guest running Debian's kernel with the host's /
# shared over 9p. The command's stdout, stderr and exit status come back to the caller.
# See tests/vcan/README.md.
# The whole script is one { ... } block: bash parses it completely before running any of it,
# so editing or updating this file while a run is going on cannot derail that run.
{
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
cache=$here/.cache
runs_dir=${MARCHA_VCAN_RUNS_DIR:-$cache/runs}
start_s=$SECONDS

usage() {
    cat <<'EOF'
usage: tests/vcan/run.sh [--timeout SECS] [--mode auto|host|guest] -- CMD [ARGS...]

Runs CMD (in the caller's cwd, with the caller's environment) where the vcan interface
$MARCHA_VCAN_IFACE (default vcan0) exists and is up, and exits with CMD's exit status.
CMD's stdout and stderr are passed through (in a guest, CMD's stdin is /dev/null).

  --timeout SECS  kill CMD (or the whole guest) after SECS seconds and fail (default 900,
                  or $MARCHA_VCAN_TIMEOUT)
  --mode MODE     auto (default, or $MARCHA_VCAN_MODE): the host if its kernel can create
                  vcan, else a QEMU guest; host or guest force one

CMD sees MARCHA_VCAN_IFACE, MARCHA_VCAN_WHERE (host|guest) and MARCHA_VCAN_KERNEL.
Guest tuning: MARCHA_VCAN_MEM (MiB, default 2048), MARCHA_VCAN_SMP (default: all CPUs),
MARCHA_VCAN_GUEST_KERNEL (a version under /lib/modules), MARCHA_VCAN_APPEND (extra kernel
arguments), MARCHA_VCAN_VERBOSE=1 (show the guest's console), MARCHA_VCAN_KEEP=1 (keep the
run directory), MARCHA_VCAN_RUNS_DIR (where run directories go; default
tests/vcan/.cache/runs); more in tests/vcan/README.md.
Exit status: CMD's; 124 on timeout; 125 when the harness or the guest failed before CMD's
status was known (the message says why); 2 on bad usage.
EOF
}

msg() { printf 'vcan: %s\n' "$*" >&2; }
die() {
    printf 'vcan: error: %s\n' "$*" >&2
    exit 125
}
usage_error() {
    printf 'vcan: %s\n\n' "$*" >&2
    usage >&2
    exit 2
}

timeout_s=${MARCHA_VCAN_TIMEOUT:-900}
mode=${MARCHA_VCAN_MODE:-auto}
while (($#)); do
    case $1 in
    --timeout)
        (($# >= 2)) || usage_error "--timeout needs a value"
        timeout_s=$2
        shift 2
        ;;
    --timeout=*)
        timeout_s=${1#*=}
        shift
        ;;
    --mode)
        (($# >= 2)) || usage_error "--mode needs a value"
        mode=$2
        shift 2
        ;;
    --mode=*)
        mode=${1#*=}
        shift
        ;;
    -h | --help)
        usage
        exit 0
        ;;
    --)
        shift
        break
        ;;
    *) usage_error "unknown option '$1' (the command goes after --)" ;;
    esac
done
(($#)) || usage_error "no command given"
[[ $timeout_s =~ ^[1-9][0-9]*$ ]] || usage_error "--timeout must be a whole number of seconds > 0, not '$timeout_s'"
[[ $mode == auto || $mode == host || $mode == guest ]] ||
    usage_error "--mode must be auto, host or guest, not '$mode'"
iface=${MARCHA_VCAN_IFACE:-vcan0}
[[ $iface =~ ^[A-Za-z0-9_.-]{1,15}$ ]] || usage_error "bad interface name MARCHA_VCAN_IFACE='$iface'"
mem=${MARCHA_VCAN_MEM:-2048}
[[ $mem =~ ^[1-9][0-9]*$ ]] || usage_error "MARCHA_VCAN_MEM must be MiB, not '$mem'"
smp=${MARCHA_VCAN_SMP:-$(nproc)}
[[ $smp =~ ^[1-9][0-9]*$ ]] || usage_error "MARCHA_VCAN_SMP must be a CPU count, not '$smp'"

sudo_cmd=()
if [[ $(id -u) != 0 ]] && command -v sudo >/dev/null; then
    sudo_cmd=(sudo)
fi

# State the EXIT trap cleans up.
host_created=0
qpid=
tail_pids=()
rundir=
keep_rundir=${MARCHA_VCAN_KEEP:-0}

# shellcheck disable=SC2317 # called by the EXIT trap
cleanup() {
    local pid
    if [[ -n $qpid ]] && kill -0 "$qpid" 2>/dev/null; then
        # `timeout` passes the TERM on to QEMU; give it a moment, then make sure.
        kill -TERM "$qpid" 2>/dev/null || true
        for _ in 1 2 3 4 5 6 7 8 9 10; do
            kill -0 "$qpid" 2>/dev/null || break
            sleep 0.5
        done
        pkill -KILL -P "$qpid" 2>/dev/null || true
        kill -KILL "$qpid" 2>/dev/null || true
    fi
    for pid in "${tail_pids[@]}"; do
        kill "$pid" 2>/dev/null || true
    done
    if ((host_created)); then
        "${sudo_cmd[@]}" ip link delete dev "$iface" 2>/dev/null || true
    fi
    if [[ -n $rundir && $keep_rundir != 1 ]]; then
        rm -rf -- "$rundir"
    fi
}
trap cleanup EXIT
trap 'msg "interrupted (SIGINT): stopping"; exit 130' INT
trap 'msg "terminated (SIGTERM): stopping"; exit 143' TERM
trap 'msg "hung up (SIGHUP): stopping"; exit 129' HUP

# ---------------------------------------------------------------------------------------------
# Packages: installed with apt-get only where missing (one `apt-get update` first).

apt_updated=0
apt_log=$cache/apt.log
apt_run() {
    printf '== %s: apt-get %s\n' "$(date -u +%FT%TZ)" "$*" >>"$apt_log"
    "${sudo_cmd[@]}" env DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 "$@" >>"$apt_log" 2>&1
}
ensure_packages() {
    local p t0=$SECONDS missing=() removed=()
    command -v dpkg-query >/dev/null || return 0 # not Debian: the checks below name what lacks
    for p; do
        [[ $(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null) == installed ]] || missing+=("$p")
    done
    ((${#missing[@]})) || return 0
    command -v apt-get >/dev/null || die "missing packages ${missing[*]} and no apt-get to install them"
    mkdir -p "$cache"
    msg "installing ${missing[*]} (apt-get, log in $apt_log)"
    if ((!apt_updated)); then
        apt_run update -qq || msg "apt-get update reported errors (see $apt_log); trying with the lists as they are"
        apt_updated=1
    fi
    # Say what the install would remove (a conflicting newer package, say) and put the
    # configured sources' version of it back afterwards, so no tool silently disappears.
    mapfile -t removed < <(LC_ALL=C apt-get -s install -y --no-install-recommends "${missing[@]}" 2>/dev/null |
        sed -n 's/^Remv \([^ ]*\).*/\1/p')
    ((${#removed[@]} == 0)) || msg "apt-get has to remove ${removed[*]} to install ${missing[*]} (conflicts)"
    apt_run install -y -qq --no-install-recommends "${missing[@]}" ||
        die "apt-get install ${missing[*]} failed; the end of $apt_log:$(printf '\n'; tail -n 20 "$apt_log")"
    if ((${#removed[@]})); then
        if apt_run install -y -qq --no-install-recommends "${removed[@]}"; then
            msg "reinstalled ${removed[*]} from the configured sources:" \
                "$(dpkg-query -W -f='${Package} ${Version}  ' "${removed[@]}" 2>/dev/null)"
        else
            msg "warning: could not reinstall ${removed[*]} (see $apt_log)"
        fi
    fi
    msg "packages installed in $((SECONDS - t0)) s"
}

# ---------------------------------------------------------------------------------------------
# Host mode.

host_reason=
# Makes $iface exist and be up on the host; on failure leaves the reason in host_reason.
host_setup() {
    local out
    command -v ip >/dev/null || ensure_packages iproute2
    if [[ -e /sys/class/net/$iface ]]; then
        [[ $(<"/sys/class/net/$iface/type") == 280 ]] ||
            die "$iface exists on the host but is not a CAN interface"
    elif out=$("${sudo_cmd[@]}" ip link add dev "$iface" type vcan 2>&1); then
        host_created=1
    elif command -v modprobe >/dev/null && "${sudo_cmd[@]}" modprobe vcan 2>/dev/null &&
        out=$("${sudo_cmd[@]}" ip link add dev "$iface" type vcan 2>&1); then
        host_created=1
    else
        host_reason=${out:-ip link add failed}
        return 1
    fi
    if ! out=$("${sudo_cmd[@]}" ip link set dev "$iface" up 2>&1); then
        host_reason="cannot bring $iface up: $out"
        return 1
    fi
}

# Runs the command on the host and exits with its status (the EXIT trap removes the interface).
run_on_host() {
    local rc
    msg "host kernel $(uname -r), interface $iface"
    MARCHA_VCAN_KERNEL=$(uname -r)
    export MARCHA_VCAN_IFACE=$iface MARCHA_VCAN_WHERE=host MARCHA_VCAN_KERNEL
    set +e
    timeout -k 10 "$timeout_s" "$@"
    rc=$?
    set -e
    if ((rc == 124 || rc == 137)) && ((SECONDS - start_s >= timeout_s)); then
        msg "error: timed out after ${timeout_s} s; the command was killed"
        exit 124
    fi
    msg "command exited with status $rc after $((SECONDS - start_s)) s (host)"
    exit "$rc"
}

# ---------------------------------------------------------------------------------------------
# Guest mode: the kernel, the initramfs, QEMU.

kver=
pick_kernel() {
    local d k candidates=()
    if [[ -n ${MARCHA_VCAN_GUEST_KERNEL:-} ]]; then
        candidates=("$MARCHA_VCAN_GUEST_KERNEL")
    else
        for d in /lib/modules/*/; do
            [[ -d $d ]] && candidates+=("$(basename "$d")")
        done
    fi
    for k in "${candidates[@]}"; do
        [[ -f /boot/vmlinuz-$k ]] || continue
        modinfo -k "$k" -F filename vcan >/dev/null 2>&1 || continue
        kver=$(printf '%s\n' "$kver" "$k" | sed '/^$/d' | sort -V | tail -n 1)
    done
    [[ -n $kver ]] || die "no kernel with /boot/vmlinuz-VERSION and a vcan module under /lib/modules" \
        "(${MARCHA_VCAN_GUEST_KERNEL:-looked at: ${candidates[*]:-none}})"
    [[ -r /boot/vmlinuz-$kver ]] || die "/boot/vmlinuz-$kver is not readable by $(id -un)"
}

# The guest needs CAN (vcan, can-raw, and can-bcm, the broadcast manager python-can's cyclic
# sends use: a SYNC producer, a heartbeat, `PdoMap.start`) and 9p over virtio-pci; their
# dependencies come from modinfo, in load order (each module after what it depends on). The
# guest cannot load a module on demand (its initramfs has no /sbin/modprobe).
module_roots=(vcan can-raw can-bcm 9p 9pnet_virtio virtio_pci)
module_files=()
declare -A module_seen=()
resolve_module() {
    local name=$1 key file deps dep
    key=${name//-/_}
    [[ -z ${module_seen[$key]:-} ]] || return 0
    module_seen[$key]=1
    file=$(modinfo -k "$kver" -F filename "$name" 2>/dev/null) ||
        die "module $name not found for kernel $kver (modinfo -k $kver $name)"
    deps=$(modinfo -k "$kver" -F depends "$name")
    local IFS=,
    for dep in $deps; do
        [[ -n $dep ]] && resolve_module "$dep"
    done
    [[ $file == "(builtin)" || -z $file ]] || module_files+=("$file")
}

find_busybox() {
    local bb
    bb=$(dpkg -L busybox-static 2>/dev/null | grep -m1 '/bin/busybox$' || command -v busybox || true)
    [[ -n $bb && -x $bb ]] || die "busybox not found (package busybox-static)"
    # ldd fails on a static binary: look at what it says, not at its status.
    [[ $(LC_ALL=C ldd "$bb" 2>&1 || true) == *'not a dynamic executable'* ]] ||
        die "$bb is not statically linked (install busybox-static)"
    printf '%s\n' "$bb"
}

# Packs busybox, init.sh and the modules into a gzipped newc cpio at $1.
build_initramfs() {
    local out=$1 busybox=$2 tmp f base
    tmp=$(mktemp -d "$cache/build.XXXXXX")
    mkdir -p "$tmp"/{bin,dev,proc,sys,host,modules,tmp}
    cp "$busybox" "$tmp/bin/busybox"
    cp "$here/init.sh" "$tmp/init"
    chmod 755 "$tmp/init" "$tmp/bin/busybox"
    for f in "${module_files[@]}"; do
        base=$(basename "$f")
        case $f in
        *.ko) cp "$f" "$tmp/modules/$base" ;;
        *.ko.xz) xz -dc "$f" >"$tmp/modules/${base%.xz}" ;;
        *.ko.gz) gzip -dc "$f" >"$tmp/modules/${base%.gz}" ;;
        *.ko.zst) zstd -qdc "$f" >"$tmp/modules/${base%.zst}" ;;
        *) die "unknown module file type: $f" ;;
        esac
        printf '%s\n' "${base%.ko*}.ko" >>"$tmp/modules/order"
    done
    # The kernel's own initramfs has /dev/console too; this one is a fallback (needs root).
    mknod -m 600 "$tmp/dev/console" c 5 1 2>/dev/null || true
    (cd "$tmp" && find . -print0 | LC_ALL=C sort -z | cpio --null -o -H newc -R 0:0 --quiet) |
        gzip -6 >"$out.tmp.$$"
    mv -f "$out.tmp.$$" "$out"
    rm -rf -- "$tmp"
}

# Cached files are named after the kernel's version and a fingerprint of its image (one
# package version can replace another under the same version string); older variants go.
kernel_fingerprint() {
    sha256sum <"/boot/vmlinuz-$kver" | cut -c1-12
}
prune_others() {
    local keep=$1 f
    shift
    for f in "$@"; do
        [[ $f == "$keep" || ! -e $f ]] || rm -f -- "$f"
    done
}

# Debian's vmlinuz is xz-compressed, and decompressing it under TCG costs 10-15 s every boot.
# QEMU boots the uncompressed ELF vmlinux directly through its PVH entry point, so extract
# it once and cache it; fall back to the vmlinuz where that is not possible.
kernel_image=
pick_kernel_image() {
    local vmlinuz=/boot/vmlinuz-$kver out off magic
    out=$cache/vmlinux-$kver-$(kernel_fingerprint)
    kernel_image=$vmlinuz
    [[ ${MARCHA_VCAN_PVH:-1} == 1 ]] || return 0
    if [[ -s $out ]]; then
        kernel_image=$out
        return 0
    fi
    grep -qx 'CONFIG_PVH=y' "/boot/config-$kver" 2>/dev/null || return 0
    command -v xz >/dev/null || return 0
    off=$(LC_ALL=C grep -obUaP '\xFD7zXZ\x00' "$vmlinuz" | head -n 1 | cut -d: -f1 || true)
    [[ -n $off ]] || return 0
    # xz stops at the end of its stream, so tail may die of SIGPIPE: only xz's status counts.
    if { tail -c +$((off + 1)) "$vmlinuz" || true; } | xz -dc --single-stream >"$out.tmp.$$" 2>/dev/null; then
        magic=$(head -c 4 "$out.tmp.$$" | od -An -tx1 | tr -d ' \n')
        if [[ $magic == 7f454c46 ]]; then
            mv -f "$out.tmp.$$" "$out"
            prune_others "$out" "$cache/vmlinux-$kver"-*
            kernel_image=$out
            msg "extracted the uncompressed kernel to $out (boots faster)"
            return 0
        fi
    fi
    rm -f -- "$out.tmp.$$"
}

initrd=
prepare_guest() {
    local busybox key root
    ensure_packages qemu-system-x86 linux-image-amd64 busybox-static kmod cpio xz-utils iproute2 can-utils
    command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 not found (package qemu-system-x86)"
    command -v modinfo >/dev/null || die "modinfo not found (package kmod)"
    command -v cpio >/dev/null || die "cpio not found"
    pick_kernel
    for root in "${module_roots[@]}"; do
        resolve_module "$root"
    done
    busybox=$(find_busybox)
    mkdir -p "$runs_dir"
    key=$({
        printf 'kernel %s %s\n' "$kver" "$(kernel_fingerprint)"
        cat "$here/init.sh"
        printf '%s\n' "${module_files[@]}"
        sha256sum <"$busybox"
        declare -f build_initramfs
    } | sha256sum | cut -c1-16)
    initrd=$cache/initramfs-$kver-$key.cpio.gz
    if [[ ! -s $initrd ]]; then
        local t0=$SECONDS
        msg "building the guest initramfs $initrd (${#module_files[@]} modules)"
        build_initramfs "$initrd" "$busybox"
        prune_others "$initrd" "$cache/initramfs-$kver"-*.cpio.gz
        msg "initramfs built in $((SECONDS - t0)) s"
    fi
    pick_kernel_image
}

# Prints the end of the guest's console and QEMU's own messages, for a failure report.
show_guest_log() {
    if [[ -s $rundir/console.log ]]; then
        msg "last lines of the guest console:"
        tail -n 40 "$rundir/console.log" | tr -d '\r' | sed 's/^/vcan:   | /' >&2
    fi
    if [[ -s $rundir/qemu.log ]]; then
        msg "QEMU said:"
        sed 's/^/vcan:   | /' "$rundir/qemu.log" >&2
    fi
}

# Boots the guest, runs the command in it and exits with its status (125: no status came back).
run_in_guest() {
    local qemu_rc rc reason security_model=passthrough append booted ran
    prepare_guest
    rundir=$(mktemp -d "$runs_dir/run.XXXXXX")
    [[ $rundir != *[[:space:]\"]* ]] ||
        die "the run directory $rundir has a space or quote in its path; the kernel command line cannot carry it"

    printf '%s\0' "$@" >"$rundir/argv"
    {
        env -0
        printf '%s\0' "MARCHA_VCAN_IFACE=$iface" MARCHA_VCAN_WHERE=guest "MARCHA_VCAN_KERNEL=$kver"
    } >"$rundir/env"
    printf '%s\n' "$PWD" >"$rundir/cwd"
    printf '%s\n' "$iface" >"$rundir/iface"
    umask >"$rundir/umask"
    cp "$here/guest-run.sh" "$rundir/guest-run.sh"
    : >"$rundir/out"
    : >"$rundir/err"
    : >"$rundir/console.log"

    # Without root, QEMU cannot chown files to the guest's root: ignore ownership then.
    [[ $(id -u) == 0 ]] || security_model=none
    append="console=ttyS0 quiet panic=-1 marcha_run=\"$rundir\" marcha_9p_cache=${MARCHA_VCAN_9P_CACHE:-loose} ${MARCHA_VCAN_APPEND:-}"
    local qemu_args=(
        -accel tcg -cpu max -smp "$smp" -m "$mem"
        -nodefaults -no-user-config -display none -monitor none -no-reboot
        -chardev "file,id=console,path=${rundir//,/,,}/console.log" -serial chardev:console
        -kernel "$kernel_image" -initrd "$initrd" -append "$append"
        -virtfs "local,path=/,mount_tag=host,security_model=$security_model,id=host0,multidevs=remap"
        -virtfs "local,path=${rundir//,/,,},mount_tag=run,security_model=$security_model,id=run0"
    )

    # The guest's tests keep a 250 Hz bus in real time (their binaries run under SCHED_FIFO
    # inside, run-each.sh); a busy host descheduling the emulated CPUs for 100-200 ms broke
    # them. A higher CPU weight for QEMU on the host (nice -10: ~10x a normal process's share)
    # keeps the guest fed while the host builds, without real-time priority that could lock
    # the host up. Where that is not allowed (not root), QEMU runs at the normal priority.
    local nice_prefix=()
    local priority="normal priority"
    local qemu_nice=${MARCHA_VCAN_NICE:--10}
    [[ $qemu_nice =~ ^-?[0-9]+$ ]] || usage_error "MARCHA_VCAN_NICE must be a niceness, not '$qemu_nice'"
    if nice -n "$qemu_nice" true 2>/dev/null; then
        nice_prefix=(nice -n "$qemu_nice")
        priority="nice $qemu_nice"
    fi
    msg "QEMU guest, kernel $kver (TCG, $smp CPUs, $mem MiB, $priority), interface $iface; timeout $timeout_s s"
    timeout -k 10 "$timeout_s" "${nice_prefix[@]}" qemu-system-x86_64 "${qemu_args[@]}" </dev/null >"$rundir/qemu.log" 2>&1 &
    qpid=$!
    tail -c +1 -s 0.2 --pid="$qpid" -f "$rundir/out" &
    tail_pids+=($!)
    tail -c +1 -s 0.2 --pid="$qpid" -f "$rundir/err" >&2 &
    tail_pids+=($!)
    if [[ ${MARCHA_VCAN_VERBOSE:-0} == 1 ]]; then
        tail -c +1 -s 0.2 --pid="$qpid" -f "$rundir/console.log" |
            sed -u -e 's/\r$//' -e 's/^/vcan: console| /' >&2 &
        tail_pids+=($!)
    fi
    set +e
    wait "$qpid"
    qemu_rc=$?
    set -e
    qpid=
    # The tails read what is left and stop by themselves once QEMU is gone.
    for pid in "${tail_pids[@]}"; do
        wait "$pid" 2>/dev/null || true
    done
    tail_pids=()

    if ((qemu_rc == 124 || qemu_rc == 137)); then
        msg "error: timed out after $timeout_s s; the guest was killed" \
            "($([[ -f $rundir/started ]] && echo "the command was running" || echo "the command had not started"))"
        show_guest_log
        keep_rundir=1
        msg "run directory kept: $rundir"
        exit 124
    fi
    if [[ -f $rundir/status ]]; then
        rc=$(<"$rundir/status")
        [[ $rc =~ ^[0-9]+$ ]] || die "unreadable exit status '$rc' in $rundir/status"
        booted=$(<"$rundir/started")
        ran=$(awk -v a="$booted" -v b="$(<"$rundir/finished")" 'BEGIN { printf "%.1f", b - a }')
        msg "command exited with status $rc (guest kernel $kver: booted in ${booted} s," \
            "command ran ${ran} s; $((SECONDS - start_s)) s in all)"
        exit "$rc"
    fi

    if [[ -s $rundir/error ]]; then
        reason=$(<"$rundir/error")
    elif reason=$(grep -a -m1 'marcha-vcan-init: error:' "$rundir/console.log" | tr -d '\r'); then
        reason=${reason#*error: }
    elif grep -aq 'Kernel panic' "$rundir/console.log"; then
        reason="kernel panic: $(grep -a -m1 'Kernel panic' "$rundir/console.log" | tr -d '\r')"
    elif [[ -f $rundir/started ]]; then
        reason="the guest stopped while the command was running (QEMU exit status $qemu_rc)"
    else
        reason="the guest stopped before running the command (QEMU exit status $qemu_rc)"
    fi
    msg "error: guest failure, no exit status from the command: $reason"
    show_guest_log
    keep_rundir=1
    msg "run directory kept: $rundir"
    exit 125
}

# ---------------------------------------------------------------------------------------------

lock_fd=
take_host_lock() {
    # Runs in host mode share the one host interface: one at a time.
    command -v flock >/dev/null || return 0
    exec {lock_fd}>"${TMPDIR:-/tmp}/marcha-vcan-$iface.lock"
    flock -w "$timeout_s" "$lock_fd" || die "waited $timeout_s s for another run using $iface on the host"
}
drop_host_lock() {
    [[ -z $lock_fd ]] || exec {lock_fd}>&-
    lock_fd=
}

if [[ $mode != guest ]]; then
    take_host_lock
    if host_setup; then
        ensure_packages can-utils
        run_on_host "$@"
    fi
    drop_host_lock
    [[ $mode == auto ]] || die "the host kernel cannot create $iface: $host_reason"
    msg "the host kernel ($(uname -r)) cannot create $iface ($host_reason); using a QEMU guest"
fi
run_in_guest "$@" # exits with the command's status
}
