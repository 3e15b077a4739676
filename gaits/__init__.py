"""Gait kinematics of the snake robot — pure math over frozen parameters, time an argument.

- :mod:`gaits.robot` — the robot description (frozen, checked).
- :mod:`gaits.wavelength` — exact sine arc length and λ(A).
- :mod:`gaits.tip` — the Turn-in-Place standing wave and its contact schedule.
- :mod:`gaits.rectilinear` — the Rectilinear travelling lift wave along an arc.
- :mod:`gaits.curve` — the body-curve type both produce.
- :mod:`gaits.chain` — forward kinematics of the 13-link yaw/pitch chain.
- :mod:`gaits.fit` — fitting a body curve to the 12 joints.
- :mod:`gaits.table` — precomputed joint tables for the control loop.
- :mod:`gaits.engine` — gait commands → continuous joint targets, switching at cycle ends.
- :mod:`gaits.registry` — the gaits by name.
- :mod:`gaits.maps` — control-to-action maps: fit, evaluation and the saturated inverse.
- :mod:`gaits.strict_json` — bounded, never-raising JSON reading for the codecs.
- :mod:`gaits.errors` — the project's exception tree.

Nothing here reads a clock, a socket or a file.
"""
