#!/bin/sh
# /init of the vcan VM (busybox sh, PID 1). The runner (tools/vcan_vm/runner.py) boots it
# with VCANVM_SHARE (the caller's directory) and VCANVM_RUN (the run directory) set from
# the kernel command line. It loads the modules, puts the host's root (9p, read-only) under
# an in-memory overlay, mounts the caller's directory and the run directory read-write at
# their host paths, creates vcan0 and vcan1, runs $VCANVM_RUN/cmd.sh in that root with its
# output on ttyS1 (boot messages stay on ttyS0), writes the exit code to $VCANVM_RUN/rc and
# powers off. A step that fails writes its name to $VCANVM_RUN/failed (when the run
# directory is mounted) and to the boot log, and powers off: the runner reports it.
# With VCANVM_SYSTEMD=1 it boots systemd in that root instead (systemd_guest below): the run
# directory is at /vmrun, nothing else of the host is writable, /tmp is the guest's own.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev

RUNDIR="$VCANVM_RUN"
[ "$VCANVM_SYSTEMD" = 1 ] && RUNDIR=/vmrun  # never at a host /tmp path: systemd empties /tmp
fail() {
    echo "vcan-vm: FAILED: $*"
    [ -d /newroot/"$RUNDIR" ] && echo "$*" > /newroot/"$RUNDIR"/failed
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
# /run as systemd itself mounts it (root's, 0755): tmpfs's default 1777 let any user write
# there, which a unit's sandbox probe took for a hole in ProtectSystem=strict
mount -t tmpfs -o mode=0755,nosuid,nodev tmpfs $R/run
mount -t tmpfs -o mode=1777 tmpfs $R/tmp || fail "mount tmpfs /tmp"
mkdir -p "$R$RUNDIR"
mount -t 9p -o "$P9,cache=none" run "$R$RUNDIR" || fail "mount run directory (9p)"
if [ -n "$VCANVM_SHARE" ]; then
    mkdir -p "$R$VCANVM_SHARE"
    mount -t 9p -o "$P9,cache=loose" share "$R$VCANVM_SHARE" || fail "mount $VCANVM_SHARE (9p)"
fi

ip link set lo up || fail "loopback up"
for i in vcan0 vcan1; do
    ip link add dev $i type vcan && ip link set $i up || fail "create $i"
done
hostname vcan-vm
echo "vcan-vm: ready at $(cut -d" " -f1 /proc/uptime) s"
stty -F /dev/ttyS1 raw -echo 2>/dev/null

# systemd as PID 1: the command runs as vmcmd.service, the boot's only goal (vmcmd.target:
# basic.target and the command, none of the host's multi-user services), and the guest powers
# off when it ends. Left out (masked in the overlay's /etc): systemd-tmpfiles-setup and -clean
# (they empty /tmp and walked the whole shared root for minutes under TCG), the timers, the
# gettys, time sync, first-boot questions.
systemd_guest() {
    S=$R/etc/systemd/system
    # a container's mark in the host's root (Docker's) would make systemd a container's
    # init, which ignores the kernel command line and skips udev: gone from the overlay only
    rm -f $R/.dockerenv $R/run/.containerenv
    for u in systemd-tmpfiles-setup.service systemd-tmpfiles-clean.service \
            systemd-tmpfiles-clean.timer timers.target systemd-timesyncd.service \
            serial-getty@ttyS0.service serial-getty@ttyS1.service getty@tty1.service \
            console-getty.service systemd-firstboot.service; do
        ln -sf /dev/null "$S/$u"
    done
    printf '%s\n' "[Unit]" "Description=tools.vcan_vm: the command's boot" \
        "Requires=basic.target" "Wants=vmcmd.service" "After=basic.target" \
        "AllowIsolate=yes" > "$S/vmcmd.target"
    printf '%s\n' "[Unit]" "Description=tools.vcan_vm: the command" "After=basic.target" \
        "[Service]" "Type=oneshot" "TimeoutStartSec=infinity" "StandardInput=null" \
        "ExecStart=/bin/sh /etc/vcan-vm-cmd.sh" \
        "ExecStopPost=/bin/systemctl poweroff --force --force" > "$S/vmcmd.service"
    printf '%s\n' "#!/bin/sh" \
        'echo "vcan-vm: command at $(cut -d" " -f1 /proc/uptime) s" > /dev/ttyS0' \
        "if [ -e $RUNDIR/tty ]; then" \
        "    /bin/sh $RUNDIR/cmd.sh </dev/null >/dev/ttyS1 2>&1; rc=\$?" \
        "else" \
        "    { /bin/sh $RUNDIR/cmd.sh </dev/null 2>&1; echo \$? > $RUNDIR/rc.tmp; } | cat >/dev/ttyS1" \
        "    rc=\$(cat $RUNDIR/rc.tmp)" \
        "fi" \
        "echo \$rc > $RUNDIR/rc; sync" \
        'echo "vcan-vm: done at $(cut -d" " -f1 /proc/uptime) s" > /dev/ttyS0' \
        > "$R/etc/vcan-vm-cmd.sh"
    [ -x $R/lib/systemd/systemd ] || fail "no /lib/systemd/systemd in the host's root"
    exec switch_root $R /lib/systemd/systemd
}
[ "$VCANVM_SYSTEMD" = 1 ] && systemd_guest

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
