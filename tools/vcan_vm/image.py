"""What the virtual machine boots: the Debian kernel as an uncompressed ``vmlinux`` and a
small initramfs (busybox, the modules the guest needs, :file:`init.sh`), both built once and
cached.

The guest kernel is the newest ``/boot/vmlinuz-*`` whose ``/lib/modules/<version>`` holds
``vcan`` — the installed ``linux-image-amd64``, not the kernel the host runs. Under QEMU's
software CPU, decompressing a bzImage costs seconds at every boot; the ELF ``vmlinux``
inside it (booted through its PVH entry point) is found as the kernel's own
``scripts/extract-vmlinux`` finds it: at each magic number of a compression format, try
to decompress, keep the first ELF.

Errors: :class:`ImageError` with what is missing and where it was looked for.
"""

from __future__ import annotations

import bz2
import contextlib
import gzip
import hashlib
import io
import lzma
import os
import re
import shutil
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: modules the guest loads, in order (their dependencies come first, from modules.dep):
#: the 9p shares and the overlay, SocketCAN and vcan, and the SJA1000 driver of QEMU's
#: emulated Kvaser PCI controllers (``--kvaser``: can0, can1 on one emulated bus)
MODULES = ("virtio_pci", "virtio-rng", "9pnet_virtio", "9p", "overlay",
           "can", "can-raw", "vcan", "can-dev", "sja1000", "kvaser_pci")
INIT_SCRIPT = Path(__file__).with_name("init.sh")
_BUSYBOX = ("/bin/busybox", "/usr/bin/busybox")


class ImageError(RuntimeError):
    """The kernel, its modules or busybox are missing or unusable (the message says which)."""


@dataclass(frozen=True, slots=True)
class Kernel:
    """A guest kernel: its version, compressed image and module directory."""

    version: str
    vmlinuz: Path
    modules: Path


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/snakectl-vm`` (``~/.cache/snakectl-vm`` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "snakectl-vm"


def _version_key(v: str) -> list[int | str]:
    return [int(x) if x.isdigit() else x for x in re.split(r"[.-]", v)]


def find_kernel(boot: Path = Path("/boot"), lib_modules: Path = Path("/lib/modules")) -> Kernel:
    """The newest installed kernel that has a ``vcan`` module.

    Raises:
        ImageError: no ``vmlinuz-*`` in ``boot`` with ``vcan`` under ``lib_modules``.
    """
    found = []
    for z in boot.glob("vmlinuz-*"):
        version = z.name.removeprefix("vmlinuz-")
        mods = lib_modules / version
        if any((mods / "kernel/drivers/net/can").glob("vcan.ko*")):
            found.append(Kernel(version, z, mods))
    if not found:
        raise ImageError(f"no kernel in {boot} with a vcan module under {lib_modules}/<version> "
                         "(Debian: apt-get install linux-image-amd64)")
    return max(found, key=lambda k: _version_key(k.version))


# magic number → decompressor, as scripts/extract-vmlinux tries them
_FORMATS: tuple[tuple[bytes, Callable[[bytes], bytes]], ...] = (
    (b"\xfd7zXZ\x00", lambda b: lzma.LZMADecompressor(lzma.FORMAT_XZ).decompress(b)),
    (b"\x1f\x8b\x08", lambda b: gzip.GzipFile(fileobj=io.BytesIO(b)).read()),
    (b"\x5d\x00\x00\x00", lambda b: lzma.LZMADecompressor(lzma.FORMAT_ALONE).decompress(b)),
    (b"BZh", lambda b: bz2.BZ2Decompressor().decompress(b)),
)


def extract_vmlinux(image: bytes) -> bytes:
    """The ELF kernel inside a compressed kernel image (bzImage).

    Raises:
        ImageError: no xz, gzip, lzma or bzip2 stream in ``image`` decompresses to an ELF
            (zstd and lz4 kernels need the kernel's own extract-vmlinux).
    """
    for magic, decompress in _FORMATS:
        start = image.find(magic)
        while start >= 0:
            try:
                out = decompress(image[start:])
            except (lzma.LZMAError, OSError, EOFError, ValueError):
                out = b""
            if out[:4] == b"\x7fELF":
                return out
            start = image.find(magic, start + 1)
    raise ImageError("no xz, gzip, lzma or bzip2 stream in the kernel image decompresses to "
                     "an ELF vmlinux")


def cached_vmlinux(kernel: Kernel, cache: Path) -> Path:
    """The kernel's ``vmlinux``, extracted once into ``cache``."""
    out = cache / f"vmlinux-{kernel.version}"
    if not out.exists():
        cache.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(extract_vmlinux(kernel.vmlinuz.read_bytes()))
        tmp.replace(out)
    return out


def module_files(kernel: Kernel, names: tuple[str, ...] = MODULES) -> list[str]:
    """Paths (relative to the module directory) of ``names`` and their dependencies, each
    after what it depends on; names built into the kernel are left out.

    Raises:
        ImageError: a name is neither a module nor built in.
    """
    deps: dict[str, list[str]] = {}
    for line in (kernel.modules / "modules.dep").read_text().splitlines():
        path, _, rest = line.partition(":")
        deps[path] = rest.split()
    by_name = {Path(p).name.split(".ko")[0]: p for p in deps}
    builtin_file = kernel.modules / "modules.builtin"
    builtin = {Path(p).name.split(".ko")[0] for p in builtin_file.read_text().split()} \
        if builtin_file.exists() else set()
    order: list[str] = []

    def add(path: str) -> None:
        for d in deps[path]:
            add(d)
        if path not in order:
            order.append(path)

    for name in names:
        if name in by_name:
            add(by_name[name])
        elif name.replace("-", "_") not in {b.replace("-", "_") for b in builtin}:
            raise ImageError(f"module {name!r}: not in {kernel.modules}/modules.dep and not "
                             "built into the kernel")
    return order


def find_busybox() -> Path:
    """A statically linked busybox (the initramfs has no libraries).

    Raises:
        ImageError: none found (Debian: apt-get install busybox-static).
    """
    for p in _BUSYBOX:
        if os.path.exists(p) and b"/ld-linux" not in Path(p).read_bytes()[:4096]:
            return Path(p)
    raise ImageError(f"no static busybox at {' or '.join(_BUSYBOX)} "
                     "(Debian: apt-get install busybox-static)")


class _Cpio:
    """A ``newc`` cpio archive, what the kernel unpacks as initramfs."""

    def __init__(self) -> None:
        self.buf = io.BytesIO()
        self.ino = 1

    def add(self, name: str, mode: int, data: bytes = b"") -> None:
        fields = (self.ino, mode, 0, 0, 1, 0, len(data), 0, 0, 0, 0, len(name) + 1, 0)
        self.ino += 1
        hdr = b"070701" + b"".join(b"%08X" % f for f in fields)
        self._pad(hdr + name.encode() + b"\0")
        self._pad(data)

    def _pad(self, b: bytes) -> None:
        self.buf.write(b)
        self.buf.write(b"\0" * (-self.buf.tell() % 4))

    def close(self) -> bytes:
        self.add("TRAILER!!!", 0)
        return self.buf.getvalue()


def build_initramfs(kernel: Kernel, busybox: Path) -> bytes:
    """The initramfs: busybox, :data:`MODULES` with their dependencies (in load order in
    ``/modules``), and :file:`init.sh` as ``/init``."""
    c = _Cpio()
    for d in ("bin", "dev", "proc", "sys", "lower", "rw", "newroot", "lib", "lib/modules"):
        c.add(d, stat.S_IFDIR | 0o755)
    c.add("bin/busybox", stat.S_IFREG | 0o755, busybox.read_bytes())
    c.add("bin/sh", stat.S_IFLNK | 0o777, b"busybox")
    c.add("init", stat.S_IFREG | 0o755, INIT_SCRIPT.read_bytes())
    files = module_files(kernel)
    for i, rel in enumerate(files):
        c.add(f"lib/modules/{i:02d}-{Path(rel).name}", stat.S_IFREG | 0o644,
              (kernel.modules / rel).read_bytes())
    return c.close()


def cached_initramfs(kernel: Kernel, cache: Path) -> Path:
    """The initramfs, rebuilt when the kernel, busybox or :file:`init.sh` change."""
    busybox = find_busybox()
    key = hashlib.sha256()
    for p in (INIT_SCRIPT, busybox, kernel.modules / "modules.dep"):
        key.update(p.read_bytes())
    key.update(repr(MODULES).encode())
    out = cache / f"initramfs-{kernel.version}-{key.hexdigest()[:12]}.cpio"
    if not out.exists():
        cache.mkdir(parents=True, exist_ok=True)
        for old in cache.glob(f"initramfs-{kernel.version}-*.cpio"):
            # another checkout's init.sh may be booting its own right now (the cache is per
            # user, not per checkout): only a day-old one is surely nobody's
            with contextlib.suppress(OSError):
                if time.time() - old.stat().st_mtime > 86400:
                    old.unlink()
        tmp = out.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(build_initramfs(kernel, busybox))
        tmp.replace(out)
    return out


def remove_cache(cache: Path) -> None:
    """Delete the cached images (they are rebuilt on the next run)."""
    shutil.rmtree(cache, ignore_errors=True)
