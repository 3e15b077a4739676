"""A small QEMU virtual machine with SocketCAN for the hardware-in-loop tests.

``python -m tools.vcan_vm -- CMD [ARG...]`` runs CMD in a guest whose kernel has ``can``,
``can_raw`` and ``vcan``, with ``vcan0`` and ``vcan1`` up, the host's files visible and the
current directory writable (:mod:`tools.vcan_vm.runner`); ``make test-vcan`` runs the
socketcan tests that way. :mod:`tools.vcan_vm.image` builds and caches what it boots.
"""
