#!/bin/busybox sh
# shellcheck shell=dash
# /init of the vcan guest's initramfs (busybox sh, PID 1): loads the CAN and 9p modules,
# mounts the host's / over 9p, chroots into it and hands over to guest-run.sh.
#
# The host passes the per-run directory as the kernel parameter `marcha_run=` (the kernel puts
# it in our environment). Every failure powers the guest off: the host then finds no status
# file and reports the error lines printed here on the serial console, never a hang or a
# silent skip.
/bin/busybox --install -s /bin
export PATH=/bin

say() { echo "marcha-vcan-init: $*"; }
die() {
    echo "marcha-vcan-init: error: $*"
    sync
    poweroff -f
    sleep 60
}

mkdir -p /proc /sys /dev /host
mount -t proc proc /proc || die "cannot mount /proc"
mount -t sysfs sysfs /sys || die "cannot mount /sys"
mount -t devtmpfs devtmpfs /dev || die "cannot mount /dev"
exec </dev/console >/dev/console 2>&1
hostname marcha-vcan-guest

# Dependency order, written by run.sh from `modinfo -F depends`.
while read -r module; do
    insmod "/modules/$module" || die "insmod $module failed"
done </modules/order

# The host's / with the guest's page cache (every uncached 9p round trip costs dearly under
# TCG); the run directory, which the host reads while the guest writes, uncached on top.
mount -t 9p -o "trans=virtio,version=9p2000.L,msize=512000,cache=${marcha_9p_cache:-loose}" host /host ||
    die "cannot mount the host's file system (9p tag 'host')"
[ -n "$marcha_run" ] || die "no marcha_run= on the kernel command line"
[ -d "/host$marcha_run" ] || die "run directory $marcha_run not found on the host's file system"
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,cache=none run "/host$marcha_run" ||
    die "cannot mount the run directory (9p tag 'run')"
[ -f "/host$marcha_run/guest-run.sh" ] || die "no guest-run.sh in the run directory $marcha_run"

mkdir -p /dev/pts /dev/shm
mount -o bind /dev /host/dev || die "cannot bind /dev into the chroot"
mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts /host/dev/pts || die "cannot mount /dev/pts"
mount -t tmpfs -o mode=1777 tmpfs /host/dev/shm || die "cannot mount /dev/shm"
mount -t proc proc /host/proc || die "cannot mount /proc in the chroot"
mount -t sysfs sysfs /host/sys || die "cannot mount /sys in the chroot"

say "kernel $(uname -r) up after $(cut -d' ' -f1 /proc/uptime) s; entering the host's /"
chroot /host /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin /bin/bash \
    "$marcha_run/guest-run.sh" "$marcha_run"
say "guest-run.sh exited with status $?; powering off"
sync
poweroff -f
sleep 60
