"""Run one command in a QEMU virtual machine whose kernel has SocketCAN and ``vcan0``/``vcan1``.

The guest sees the host's root read-only (9p) under an in-memory overlay, and the caller's
directory and a run directory read-write at their host paths, so the command runs with the
project's own virtual environment and its files land where the caller expects them. The
command's environment, directory and arguments go to the guest in ``cmd.sh`` on the run
directory, and its exit code comes back in ``rc`` there. Its output arrives on the second
serial port, streamed to this process's standard output; the kernel's messages go to
``boot.log`` on the first, shown (its tail) only when the VM itself fails.

Exit codes of :func:`run` (and ``python -m tools.vcan_vm``): the command's own, or
:data:`SKIP` (cannot run here: the reason is printed), :data:`VM_FAILED` (the VM did not
boot or did not finish the command: the boot log's tail is printed), :data:`TIMEOUT`,
``128 + n`` after signal ``n``. The run directory is removed and QEMU is killed however the
run ends (``keep``: copied first, for its logs).

Two options make it the robot's computer rather than a bare kernel: ``kvaser`` puts that many
emulated Kvaser PCI controllers (the kernel's own SJA1000 driver: ``can0``, ``can1`` ...) on
one emulated CAN bus, and ``systemd`` boots systemd as PID 1 in the overlay root and runs the
command as a service of it (``vmcmd.service`` of ``vmcmd.target``, the boot's only goal), so
the command may install and start units. A systemd guest shares nothing read-write but the
run directory, at ``/vmrun`` (never under ``/tmp`` or ``/var/tmp``: systemd empties those at
boot), has its own tmpfs ``/tmp``, and boots with the host's timers, gettys, fstab and
``systemd-tmpfiles-setup`` (which walked the whole shared root for minutes under TCG) left
out (:file:`init.sh`). ``before`` is a host command run first, with ``VCANVM_RUN`` the run
directory, to put there what the guest needs from the host (the command sees ``VCANVM_RUN``
as the guest's path of that directory).
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from tools.vcan_vm import image

#: cannot run here (the reason is printed); the automake convention for a skipped test
SKIP = 77
#: the VM failed: QEMU did not start, the guest did not boot, or it stopped before the
#: command's exit code was written
VM_FAILED = 125
#: the command did not finish within the timeout (the convention of timeout(1))
TIMEOUT = 124
#: Debian packages that give the VM: QEMU, the kernel with CAN modules, a static busybox,
#: can-utils (candump in the guest)
PACKAGES = ("qemu-system-x86", "linux-image-amd64", "busybox-static", "can-utils")
QEMU = "qemu-system-x86_64"
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class Skip(Exception):
    """The VM cannot run on this machine; the message says why."""


@dataclass
class Options:
    """How to run: timeout (s, of the whole run), guest memory (MiB) and CPUs, the
    accelerator (``auto``, ``kvm``, ``tcg``), the cache of built images, the directory
    shared read-write (default: the current one), whether to install missing packages."""

    timeout_s: float = 900.0
    memory_mib: int = 2048
    cpus: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))
    accel: str = "auto"
    cache: Path = field(default_factory=image.default_cache_dir)
    #: shared read-write at its own path; None: nothing but the run directory (systemd)
    share: Path | None = field(default_factory=Path.cwd)
    install: bool = True
    verbose: bool = False
    #: ``vmlinux`` (extracted once: saves the guest decompressing itself under TCG) or
    #: ``bzimage`` (the packaged image as it is, for comparison)
    kernel_format: str = "vmlinux"
    qemu: str = QEMU
    #: wall time (s) from QEMU's start to the init's ready line before the VM counts as
    #: failed: generous under TCG on a loaded host; short under KVM, which on a nested host
    #: can hang unpacking the kernel (then the run is repeated on TCG)
    boot_timeout_s: float = 300.0
    kvm_boot_timeout_s: float = 30.0
    #: emulated Kvaser PCI controllers (SJA1000) on one emulated CAN bus: can0, can1 ...
    kvaser: int = 0
    #: boot systemd as PID 1 and run the command as its service (see the module doc)
    systemd: bool = False
    #: a shell command run on the host before the boot, in the caller's directory, with
    #: ``VCANVM_RUN`` the run directory: what it writes there the guest finds in its run
    #: directory (``$VCANVM_RUN`` in the guest too). Its failure fails the run, unbooted.
    before: str | None = None
    #: where the run directory is copied when the run ends, however it ends (its boot log
    #: and what the command left in it); None: nothing kept
    keep: Path | None = None


def kvm_usable() -> tuple[bool, str]:
    """Whether KVM can be tried: the CPU has ``vmx``/``svm`` and ``/dev/kvm`` opens."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False, "no /proc/cpuinfo"
    if not re.search(r"^flags\s*:.*\b(vmx|svm)\b", flags, re.M):
        return False, "the CPU has no vmx/svm flag (nested virtualisation off)"
    if not os.access("/dev/kvm", os.R_OK | os.W_OK):
        return False, "/dev/kvm missing or not accessible"
    return True, ""


def _missing_packages(qemu: str = QEMU) -> list[str]:
    """The :data:`PACKAGES` whose files are not here (checked by what the VM uses)."""
    missing = []
    if shutil.which(qemu) is None:
        missing.append("qemu-system-x86")
    try:
        image.find_kernel()
    except image.ImageError:
        missing.append("linux-image-amd64")
    try:
        image.find_busybox()
    except image.ImageError:
        missing.append("busybox-static")
    if shutil.which("candump") is None:
        missing.append("can-utils")
    return missing


def ensure_packages(install: bool, say: Callable[[str], None], qemu: str = QEMU) -> None:
    """Install the missing :data:`PACKAGES` with apt-get where this is Debian and root.

    Raises:
        Skip: a package is missing and cannot be installed here (the reason names it).
    """
    missing = _missing_packages(qemu)
    if not missing:
        return
    why = f"missing {', '.join(missing)}"
    if not install:
        raise Skip(f"{why} (installing disabled)")
    if shutil.which("apt-get") is None:
        raise Skip(f"{why}, and no apt-get to install them (Debian packages "
                   f"{' '.join(PACKAGES)})")
    if os.geteuid() != 0:
        raise Skip(f"{why}; as root: apt-get install {' '.join(missing)}")
    say(f"installing {' '.join(missing)} with apt-get (once; a minute or two) ...")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    cmd = ["apt-get", "install", "-y", "-q", "--no-install-recommends", *missing]
    r = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    if r.returncode != 0:  # the package lists may be stale: update once and retry
        subprocess.run(["apt-get", "update", "-q"], env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        r = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    still = _missing_packages(qemu)
    if r.returncode != 0 or still:
        tail = r.stdout.decode(errors="replace").strip().splitlines()[-3:]
        raise Skip(f"{why}; apt-get install failed (exit {r.returncode}): "
                   + " / ".join(tail))


def command_script(argv: Sequence[str], cwd: str, env: dict[str, str]) -> str:
    """The shell script the guest runs: the environment, the directory, the command.

    Variables whose names the shell cannot assign are left out.
    """
    lines = ["# written by tools.vcan_vm: the caller's environment, directory and command"]
    lines += [f"export {k}={shlex.quote(v)}" for k, v in sorted(env.items()) if _NAME.match(k)]
    lines.append(f"cd {shlex.quote(cwd)} || exit 126")
    lines.append("exec " + " ".join(shlex.quote(a) for a in argv))
    return "\n".join(lines) + "\n"


#: the kernel command line's part for a systemd guest: the boot's goal, no fstab, no
#: partition discovery, no colours in the boot log
SYSTEMD_CMDLINE = ("systemd.unit=vmcmd.target fstab=no systemd.gpt_auto=no "
                   "systemd.log_color=no systemd.show_status=auto")


def qemu_command(kernel: Path, initramfs: Path, run_dir: Path, share: Path | None,
                 accel: str, opts: Options) -> list[str]:
    """QEMU's command line: two serial ports, the 9p shares (the host's root, the run
    directory, the shared directory if any), ``opts.kvaser`` CAN controllers."""
    for p in (run_dir, share):
        if p is not None and re.search(r"[\s,\"]", str(p)):
            raise Skip(f"path {str(p)!r}: contains a space, comma or quote, which the "
                       "kernel command line and QEMU's options cannot carry")
    accel_opt = "kvm" if accel == "kvm" else "tcg,thread=multi"
    cmdline = (f"console=ttyS0 panic=-1 rdinit=/init loglevel=4 "
               f"VCANVM_RUN={run_dir} VCANVM_SHARE={share or ''} "
               f"VCANVM_SYSTEMD={int(opts.systemd)}")
    if opts.systemd:
        cmdline += " " + SYSTEMD_CMDLINE
    fs = "security_model=none,multidevs=remap"
    can: list[str] = []
    if opts.kvaser:
        can = ["-object", "can-bus,id=canbus0"]
        for _ in range(opts.kvaser):
            can += ["-device", "kvaser_pci,canbus=canbus0"]
    shared = [] if share is None else ["-virtfs", f"local,path={share},mount_tag=share,{fs}"]
    return [
        opts.qemu, "-nodefaults", "-no-user-config", "-no-reboot", "-display", "none",
        "-accel", accel_opt, "-cpu", "host" if accel == "kvm" else "max",
        "-m", str(opts.memory_mib), "-smp", str(opts.cpus),
        "-kernel", str(kernel), "-initrd", str(initramfs), "-append", cmdline,
        "-serial", f"file:{run_dir / 'boot.log'}",
        "-chardev", "stdio,id=out,signal=off", "-serial", "chardev:out",
        "-device", "virtio-rng-pci",
        "-virtfs", f"local,path=/,mount_tag=hostroot,readonly=on,{fs}",
        *shared,
        "-virtfs", f"local,path={run_dir},mount_tag=run,{fs}",
        *can,
    ]


def _is_tty(stream: BinaryIO) -> bool:
    try:
        return os.isatty(stream.fileno())
    except (AttributeError, OSError, ValueError):  # io.BytesIO and the like
        return False


def _die_with_parent() -> None:
    """In QEMU's process before exec: SIGKILL when the runner dies, even by SIGKILL."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def _pump(src: BinaryIO, dst: BinaryIO) -> None:
    while chunk := os.read(src.fileno(), 65536):
        dst.write(chunk)
        dst.flush()


READY = "vcan-vm: ready"


def _ready(run_dir: Path) -> bool:
    """The guest's init has said it is ready to run the command (in the boot log)."""
    try:
        return READY in (run_dir / "boot.log").read_text(errors="replace")
    except OSError:
        return False


def _wait_ready(proc: subprocess.Popen[bytes], run_dir: Path, deadline: float) -> bool:
    """Wait until the guest is ready or QEMU has ended (True) or ``deadline`` passes."""
    while time.monotonic() < deadline:
        try:
            proc.wait(timeout=0.25)
            return True
        except subprocess.TimeoutExpired:
            if _ready(run_dir):
                return False
    return proc.poll() is not None


def _boot_tail(run_dir: Path, lines: int = 30) -> str:
    try:
        text = (run_dir / "boot.log").read_text(errors="replace")
    except OSError:
        return "(no boot log)"
    return "\n".join(text.replace("\r", "").splitlines()[-lines:])


def _guest_marks(run_dir: Path) -> list[str]:
    """The init's own lines of the boot log ('ready at 2.9 s' ...: guest uptime)."""
    try:
        text = (run_dir / "boot.log").read_text(errors="replace")
    except OSError:
        return []
    return [x.strip().removeprefix("vcan-vm: ") for x in text.splitlines()
            if x.startswith("vcan-vm: ") and " at " in x]


def choose_accel(opts: Options) -> str:
    """``opts.accel``, or for ``auto``: KVM where :func:`kvm_usable` and no boot under it
    failed before (remembered in the cache), else TCG."""
    if opts.accel != "auto":
        return opts.accel
    ok, _ = kvm_usable()
    if ok and not (opts.cache / "kvm-failed").exists():
        return "kvm"
    return "tcg"


def prepare(opts: Options, say: Callable[[str], None]) -> tuple[Path, Path]:
    """The kernel and initramfs to boot, built or taken from the cache; packages installed
    where missing.

    Raises:
        Skip: the VM cannot run here (the message says why).
    """
    if sys.platform != "linux" or os.uname().machine != "x86_64":
        raise Skip(f"needs Linux on x86_64, this is {sys.platform} {os.uname().machine}")
    try:
        ensure_packages(opts.install, say, opts.qemu)
        kernel = image.find_kernel()
        t0 = time.monotonic()
        boot = kernel.vmlinuz if opts.kernel_format == "bzimage" \
            else image.cached_vmlinux(kernel, opts.cache)
        initramfs = image.cached_initramfs(kernel, opts.cache)
    except (image.ImageError, OSError) as exc:
        raise Skip(str(exc)) from None
    if opts.verbose:
        say(f"kernel {kernel.version} ({boot.name}), images in {opts.cache} "
            f"({time.monotonic() - t0:.2f} s)")
    return boot, initramfs


def run(argv: Sequence[str], opts: Options | None = None, out: BinaryIO | None = None,
        err: BinaryIO | None = None) -> int:
    """Run ``argv`` in the VM in the current directory with this environment; its exit
    code, or one of the runner's (see the module docstring)."""
    opts = opts or Options()
    out = out or sys.stdout.buffer
    err = err or sys.stderr.buffer

    def say(text: str) -> None:
        err.write(f"vcan-vm: {text}\n".encode())
        err.flush()

    if not argv:
        say("no command given (usage: python -m tools.vcan_vm -- CMD [ARG...])")
        return 2
    try:
        kernel, initramfs = prepare(opts, say)
    except Skip as exc:
        say(f"SKIP: {exc}")
        return SKIP
    accel = choose_accel(opts)
    rc = boot(argv, opts, kernel, initramfs, accel, out, say)
    if rc == VM_FAILED and accel == "kvm" and opts.accel == "auto":
        say("KVM did not run the guest; falling back to TCG (remembered in the cache)")
        opts.cache.mkdir(parents=True, exist_ok=True)
        (opts.cache / "kvm-failed").touch()
        rc = boot(argv, opts, kernel, initramfs, "tcg", out, say)
    return rc


def boot(argv: Sequence[str], opts: Options, kernel: Path, initramfs: Path, accel: str,
         out: BinaryIO, say: Callable[[str], None]) -> int:
    """One boot of the VM running ``argv``: its exit code, :data:`VM_FAILED`,
    :data:`TIMEOUT` or ``128 + signal``. QEMU is killed and the run directory removed
    however it ends."""
    run_dir = Path(tempfile.mkdtemp(prefix="snakectl-vm-"))
    proc: subprocess.Popen[bytes] | None = None
    caught: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        caught.append(signum)
        if proc is not None:
            proc.kill()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM,
                                                       signal.SIGHUP)}
    try:
        share = None if opts.share is None else opts.share.resolve()
        guest_run = "/vmrun" if opts.systemd else str(run_dir)  # init.sh's RUNDIR
        if opts.before:
            t_before = time.monotonic()
            r = subprocess.run(["sh", "-c", opts.before], stdin=subprocess.DEVNULL,
                               env=dict(os.environ, VCANVM_RUN=str(run_dir)))
            if r.returncode != 0:
                say(f"FAILED before the boot: {opts.before!r}: exit {r.returncode}")
                return r.returncode if 0 < r.returncode < 126 else VM_FAILED
            if opts.verbose:
                say(f"before the boot: {opts.before!r}: "
                    f"{time.monotonic() - t_before:.1f} s")
        env = dict(os.environ, VCANVM_RUN=guest_run)
        (run_dir / "cmd.sh").write_text(command_script(argv, os.getcwd(), env))
        if _is_tty(out):
            (run_dir / "tty").touch()
        cmd = qemu_command(kernel, initramfs, run_dir, share, accel, opts)
        if opts.verbose:
            say(f"{accel}: {shlex.join(cmd)}")
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, start_new_session=True,
                                preexec_fn=_die_with_parent)
        pump = threading.Thread(target=_pump, args=(proc.stdout, out), daemon=True)
        pump.start()
        boot_limit = opts.boot_timeout_s if accel == "tcg" else opts.kvm_boot_timeout_s
        ended = _wait_ready(proc, run_dir, t0 + min(boot_limit, opts.timeout_s))
        if not ended and not _ready(run_dir) and boot_limit < opts.timeout_s:
            proc.kill()
            proc.wait()
            pump.join(2.0)
            say(f"VM FAILED ({accel}): the guest was not ready within {boot_limit:g} s; "
                f"QEMU killed. Boot log tail:\n{_boot_tail(run_dir)}")
            return VM_FAILED
        try:
            proc.wait(timeout=max(0.0, t0 + opts.timeout_s - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            pump.join(2.0)
            say(f"TIMEOUT: the command did not finish within {opts.timeout_s:g} s; "
                f"QEMU killed. Boot log tail:\n{_boot_tail(run_dir)}")
            return TIMEOUT
        pump.join(5.0)
        elapsed = time.monotonic() - t0
        if caught:
            say(f"stopped by signal {caught[0]}; QEMU killed")
            return 128 + caught[0]
        assert proc.stderr is not None  # opened with stderr=PIPE
        qemu_err = proc.stderr.read().decode(errors="replace").strip()
        rc_file = run_dir / "rc"
        if rc_file.exists():
            rc = int(rc_file.read_text().strip() or VM_FAILED)
            if opts.verbose:
                say(f"exit {rc} after {elapsed:.1f} s in the VM ({accel}); guest: "
                    + "; ".join(_guest_marks(run_dir)))
            return rc
        failed = (run_dir / "failed").read_text().strip() if (run_dir / "failed").exists() \
            else ""
        say(f"VM FAILED ({accel}, QEMU exit {proc.returncode}, {elapsed:.1f} s)"
            + (f": {failed}" if failed else "")
            + (f"\nQEMU: {qemu_err}" if qemu_err else "")
            + f"\nboot log tail:\n{_boot_tail(run_dir)}")
        return VM_FAILED
    except Skip as exc:
        say(f"SKIP: {exc}")
        return SKIP
    except FileNotFoundError as exc:
        say(f"SKIP: cannot start QEMU: {exc}")
        return SKIP
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        for s, h in old.items():
            signal.signal(s, h)
        if opts.keep is not None:
            try:
                shutil.copytree(run_dir, opts.keep, dirs_exist_ok=True)
                say(f"run directory kept in {opts.keep}")
            except OSError as exc:
                say(f"could not keep the run directory in {opts.keep}: {exc}")
        shutil.rmtree(run_dir, ignore_errors=True)
