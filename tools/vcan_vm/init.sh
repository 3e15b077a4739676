#!/bin/sh
# /init of the vcan VM (busybox sh, PID 1). The runner (tools/vcan_vm/runner.py) boots it
# with VCANVM_SHARE (the caller's directory) and VCANVM_RUN (the run directory) set from
# the kernel command line. It loads the modules, puts the host's root (9p, read-only) under
# an in-memory overlay, mounts the caller's directory and the run directory read-write at
# their host paths, creates vcan0 and vcan1, runs $VCANVM_RUN/cmd.sh in that root with its
# output on ttyS1 (boot messages stay on ttyS0), writes the exit code to $VCANVM_RUN/rc and
# powers off. A step that fails writes its name to $VCANVM_RUN/failed (when the run
# directory is mounted) and to the boot log, and powers off: the runner reports it.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev

fail() {
    echo "vcan-vm: FAILED: $*"
    [ -d /newroot/"$VCANVM_RUN" ] && echo "$*" > /newroot/"$VCANVM_RUN"/failed
    sync
    poweroff -f
}

echo "vcan-vm: init"
for m in /lib/modules/*.ko; do
    insmod "$m" || fail "insmod $m"
done
P9="trans=virtio,version=9p2000.L,msize=512000"
mount -t 9p -o "$P9,ro,cache=loose" hostroot /lower || fail "mount host root (9p)"
mount -t tmpfs -o size=70% tmpfs /rw || fail "mount tmpfs"
mkdir -p /rw/upper /rw/work
mount -t overlay -o lowerdir=/lower,upperdir=/rw/upper,workdir=/rw/work overlay /newroot \
    || fail "mount overlay"
R=/newroot
mount -t proc proc $R/proc && mount -t sysfs sys $R/sys && mount -t devtmpfs dev $R/dev \
    || fail "mount proc, sys, dev"
mkdir -p $R/dev/pts $R/dev/shm
mount -t devpts devpts $R/dev/pts
mount -t tmpfs tmpfs $R/dev/shm
mount -t tmpfs tmpfs $R/run
mount -t tmpfs tmpfs $R/tmp
mkdir -p "$R$VCANVM_RUN" "$R$VCANVM_SHARE"
mount -t 9p -o "$P9,cache=none" run "$R$VCANVM_RUN" || fail "mount run directory (9p)"
mount -t 9p -o "$P9,cache=loose" share "$R$VCANVM_SHARE" || fail "mount $VCANVM_SHARE (9p)"

ip link set lo up || fail "loopback up"
for i in vcan0 vcan1; do
    ip link add dev $i type vcan && ip link set $i up || fail "create $i"
done
hostname vcan-vm
echo "vcan-vm: ready at $(cut -d" " -f1 /proc/uptime) s"

stty -F /dev/ttyS1 raw -echo 2>/dev/null
if [ -e "$R$VCANVM_RUN/tty" ]; then  # the caller's output is a terminal: so is the command's
    chroot $R /bin/sh "$VCANVM_RUN/cmd.sh" </dev/null >/dev/ttyS1 2>&1
    rc=$?
else  # a pipe, as the caller's: no colours, no terminal line buffering
    set -o pipefail
    chroot $R /bin/sh "$VCANVM_RUN/cmd.sh" </dev/null 2>&1 | cat >/dev/ttyS1
    rc=$?
fi
echo $rc > "$R$VCANVM_RUN/rc"
sync
echo "vcan-vm: done at $(cut -d" " -f1 /proc/uptime) s"
poweroff -f
