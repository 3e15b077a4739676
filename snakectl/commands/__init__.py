"""Sub-commands of ``snakectl``; each module has ``register(subparsers)``."""
