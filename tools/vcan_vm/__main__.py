"""``python -m tools.vcan_vm [OPTIONS] -- CMD [ARG...]``: run CMD in the vcan VM."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.vcan_vm import image
from tools.vcan_vm.runner import SKIP, TIMEOUT, VM_FAILED, Options, run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tools.vcan_vm",
        description="Run a command in a QEMU virtual machine whose kernel has SocketCAN, with "
        "vcan0 and vcan1 up: the host's root read-only under an in-memory overlay, the "
        "current directory (or --share) read-write, the caller's environment and directory. "
        "The command's output is streamed; the exit code is the command's.",
        epilog=f"exit codes: the command's own; {SKIP} cannot run here (reason printed); "
        f"{VM_FAILED} the VM failed (boot log tail printed); {TIMEOUT} timeout; 128+N "
        "after signal N. Missing Debian packages (qemu-system-x86, linux-image-amd64, "
        "busybox-static, can-utils) are installed when running as root.")
    p.add_argument("--timeout", type=float, default=900.0, metavar="S",
                   help="kill the VM after S seconds in all (default: 900)")
    p.add_argument("--memory", type=int, default=2048, metavar="MIB",
                   help="guest memory in MiB; the overlay's writes live in it (default: 2048)")
    p.add_argument("--cpus", type=int, default=None, help="guest CPUs (default: up to 2)")
    p.add_argument("--accel", choices=("auto", "kvm", "tcg"), default="auto",
                   help="auto: KVM only where the CPU has vmx/svm and a boot under it works, "
                   "else QEMU's software CPU (TCG) (default: auto)")
    p.add_argument("--share", type=Path, default=None,
                   help="directory the guest may write, at the same path (default: current; "
                   "none with --systemd)")
    p.add_argument("--kvaser", type=int, default=0, metavar="N",
                   help="N emulated Kvaser PCI CAN controllers (SJA1000, the kernel's own "
                   "driver) on one emulated CAN bus: can0 ... (default: 0)")
    p.add_argument("--systemd", action="store_true",
                   help="boot systemd as PID 1 and run the command as its service: nothing of "
                   "the host writable but the run directory (at /vmrun), the guest's own /tmp")
    p.add_argument("--before", metavar="SHELL",
                   help="a host command run before the boot, in the current directory, with "
                   "VCANVM_RUN the run directory: what it writes there the guest reads at "
                   "$VCANVM_RUN (/vmrun with --systemd); its failure fails the run")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR",
                   help="copy the run directory into DIR when the run ends, however it ends "
                   "(the boot log and what the command left there: its logs)")
    p.add_argument("--cache", type=Path, default=image.default_cache_dir(),
                   help="where the extracted kernel and the initramfs are kept "
                   "(default: %(default)s)")
    p.add_argument("--no-install", action="store_true",
                   help="skip instead of installing missing packages")
    p.add_argument("--bzimage", action="store_true",
                   help="boot the packaged compressed kernel instead of the extracted vmlinux "
                   "(slower under TCG; for comparison)")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="say which kernel, accelerator and QEMU command line, and the time")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- CMD [ARG...]")
    args = p.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if args.systemd and args.share is not None:
        p.error("--share with --systemd: a systemd guest shares nothing read-write but its run "
                "directory (systemd empties /tmp and /var/tmp at boot)")
    share = None if args.systemd else (args.share or Path.cwd())
    if share is not None and share.resolve() == Path("/"):
        p.error("--share /: the host's root is already in the guest (read-only); share a "
                "directory below it")
    if args.timeout <= 0 or args.memory < 256 or (args.cpus is not None and args.cpus < 1) \
            or not 0 <= args.kvaser <= 4:
        p.error(f"--timeout {args.timeout:g} must be > 0, --memory {args.memory} >= 256, "
                f"--cpus {args.cpus} >= 1, --kvaser {args.kvaser} 0 to 4")
    opts = Options(timeout_s=args.timeout, memory_mib=args.memory, accel=args.accel,
                   cache=args.cache, share=share, install=not args.no_install,
                   verbose=args.verbose, kernel_format="bzimage" if args.bzimage else "vmlinux",
                   kvaser=args.kvaser, systemd=args.systemd,
                   before=args.before, keep=args.keep)
    if args.cpus is not None:
        opts.cpus = args.cpus
    return run(cmd, opts)


if __name__ == "__main__":
    sys.exit(main())
